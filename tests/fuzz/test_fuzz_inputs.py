"""The input corpus (tests/fuzz/corpus.py) through the library and the CLI: every case ends in its
expected outcome -- a typed error with a one-line message (exit 2 for input errors), or a valid result --
and never in a traceback, a hang, an overwritten file or a write outside ``--out``."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fuzz_corpus import cli_cases, png_with_header, scene_cases, write_base_scene
from fuzzkit import (
    VARIANT,
    bounded,
    classify_exception,
    cli_outcome,
    fresh_case,
    run_cli,
    snapshot,
    tally,
    write_violations,
)

REPO = Path(__file__).resolve().parents[2]
EXPECT = {"input": {"input_error"}, "ok": {"ok"}, "any": {"ok", "input_error"}, "runtime": {"runtime_error"}}


def _report(failures: list[str], n: int) -> None:
    assert not failures, f"{len(failures)} of {n} cases failed:\n" + "\n".join(failures[:40])


def test_scene_corpus_through_load_scene(tmp_path):
    """Every malformed scene through ``load_scene`` (the library entry point)."""
    from llm_handover.io import load_scene

    cases = scene_cases(VARIANT)
    assert len(cases) >= 150
    failures = []
    for i, case in enumerate(cases):
        d = fresh_case(tmp_path, i)
        if case.mutate:
            case.mutate(d / "scene")
        before = snapshot(d)
        status, val = bounded(lambda: load_scene(d / "scene"))
        outcome = "hang" if status == "hang" else ("ok" if status == "ok" else classify_exception(val))
        bad = write_violations(before, snapshot(d), ())
        if bad:
            outcome = bad[0].split(":")[0]
        if status == "error" and outcome == "input_error" and "\n" in str(val):
            outcome = "traceback"  # a message must be one line
        tally("input:library", outcome)
        if outcome not in EXPECT[case.expect]:
            failures.append(f"{case.id}: expected {case.expect}, got {outcome}: {str(val)[:200] if status == 'error' else ''}")
    _report(failures, len(cases))


def test_scene_corpus_through_the_cli(tmp_path):
    """The cases that must be refused, through ``llm-handover run --scene`` (in process): exit 2, one
    ``error:`` line on stderr, the scene untouched, nothing written (not even ``--out``)."""
    cases = [c for c in scene_cases(VARIANT) if c.expect == "input"]
    failures = []
    for i, case in enumerate(cases):
        d = fresh_case(tmp_path, i)
        case.mutate(d / "scene")
        before = snapshot(d)
        res = run_cli(["run", "--scene", str(d / "scene"), "--task", "hand me the hammer, I want to hit a nail",
                       "--out", str(d / "out")])
        outcome = cli_outcome(res)
        bad = write_violations(before, snapshot(d), ())
        if bad:
            outcome = bad[0].split(":")[0]
        tally("input:cli", outcome)
        if outcome != "input_error":
            failures.append(f"{case.id}: expected input_error, got {outcome}: rc={res['rc']} {res['stderr'][-300:]!r}")
    _report(failures, len(cases))


def test_command_line_corpus(tmp_path, monkeypatch):
    """Hostile arguments, output paths and names through the CLI (in process), from an empty working
    directory that must stay empty (``--out ''`` once wrote a run into it)."""
    from llm_handover.core.text import printable

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    cases = cli_cases(VARIANT)
    assert len(cases) >= 60
    failures = []
    for i, case in enumerate(cases):
        d = fresh_case(tmp_path / "cases", i)
        argv = case.argv(d / "scene", d / "out")
        before = snapshot(d)
        res = run_cli(argv, env=case.env)
        outcome = cli_outcome(res)
        # nothing but --out (and a reason verb's nothing) may be written
        bad = write_violations(before, snapshot(d), ("out",) if case.expect == "ok" else ())
        if bad:
            outcome = bad[0].split(":")[0]
        if outcome == "ok" and printable(res["stdout"], keep_newlines=True) != res["stdout"]:
            outcome = "wrong_outcome"  # control characters or escapes reached the terminal
        tally("input:cli", outcome)
        if outcome not in EXPECT[case.expect]:
            failures.append(f"{case.id}: expected {case.expect}, got {outcome}: rc={res['rc']} {res['stderr'][-300:]!r} {bad[:3]}")
        if any(cwd.iterdir()):
            failures.append(f"{case.id}: wrote into the working directory: {sorted(p.name for p in cwd.iterdir())}")
            tally("input:cli", "write_outside")
            for p in cwd.iterdir():
                p.unlink() if p.is_file() else None
    _report(failures, len(cases))


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "llm_handover.cli.main", *args]


def test_representative_cases_as_real_processes(tmp_path):
    """A few cases as real ``llm-handover`` processes, started together: a FIFO in place of color.png
    (no hang), a PNG bomb, invalid UTF-8 bytes on the command line, a negative seed, --out = the scene,
    a part name that walks out of --out; and two runs that claim one --run-dir at once."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    fifo = write_base_scene(tmp_path / "fifo")
    (fifo / "color.png").unlink()
    os.mkfifo(fifo / "color.png")
    bomb = write_base_scene(tmp_path / "bomb")
    (bomb / "depth.png").write_bytes(png_with_header(60000, 60000, 16, 0))
    plain = write_base_scene(tmp_path / "plain")
    shared = tmp_path / "shared_run"
    jobs = {
        "fifo_color": (_cli("run", "--scene", str(fifo), "--task", "hand me the hammer", "--out", str(tmp_path / "o1")), {2}),
        "png_bomb": (_cli("run", "--scene", str(bomb), "--task", "hand me the hammer", "--out", str(tmp_path / "o2")), {2}),
        "utf8_task": ([*_cli("reason", "--object", "knife", "--task"), b"cut \xff\xfe bread \x1b[2J"], {0}),
        "seed_negative": (_cli("run", "--scene", str(plain), "--task", "hand me the hammer", "--seed", "-1",
                               "--out", str(tmp_path / "o3")), {2}),
        "out_is_scene": (_cli("perceive", "--scene", str(plain), "--object", "hammer", "--out", str(plain)), {2}),
        "part_traversal": (_cli("perceive", "--scene", str(plain), "--object", "hammer", "--parts", "handle,../../x",
                                "--out", str(tmp_path / "o4")), {2}),
        "shared_a": (_cli("reason", "--object", "knife", "--task", "cut bread", "--run-dir", str(shared)), {0, 2}),
        "shared_b": (_cli("reason", "--object", "knife", "--task", "cut bread", "--run-dir", str(shared)), {0, 2}),
    }
    before = snapshot(tmp_path)
    procs = {k: subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for k, (argv, _) in jobs.items()}
    t0 = time.monotonic()
    results = {}
    for k, p in procs.items():
        try:
            out, err = p.communicate(timeout=max(1.0, 150 - (time.monotonic() - t0)))
            results[k] = (p.returncode, out.decode("utf-8", "replace"), err.decode("utf-8", "replace"))
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            results[k] = (None, "", "")
    failures = []
    for k, (rc, out, err) in results.items():
        res = {"status": "hang" if rc is None else "ok", "rc": rc, "stdout": out, "stderr": err}
        outcome = cli_outcome(res)
        tally("input:subprocess", outcome)
        if rc not in jobs[k][1] or outcome in ("traceback", "hang"):
            failures.append(f"{k}: rc={rc} outcome={outcome} {err[-300:]!r}")
    from llm_handover.core.text import printable

    assert printable(results["utf8_task"][1], keep_newlines=True) == results["utf8_task"][1]
    # one of the two runs got the folder; the other was refused, or found it written and was refused
    assert sorted(results[k][0] for k in ("shared_a", "shared_b")) == [0, 2], results
    after = snapshot(tmp_path)
    allowed = ("o1", "o2", "o3", "o4", "shared_run")
    bad = write_violations(before, after, allowed)
    assert not bad, bad
    assert not (tmp_path / "x").exists() and not (tmp_path.parent / "x").exists()
    _report(failures, len(jobs))


def test_two_default_run_folders_in_the_same_second_differ(tmp_path, monkeypatch):
    from llm_handover.cli.run import default_run_dir
    from llm_handover.io.outputs import prepare_output_dir

    monkeypatch.chdir(tmp_path)
    a = prepare_output_dir(default_run_dir(), on_taken="new")
    b = prepare_output_dir(default_run_dir(), on_taken="new")
    assert a.path != b.path and b.redirected_from is not None and "in use" in b.reason
    with pytest.raises(Exception, match="in use by another run"):
        prepare_output_dir(a.path)  # a named folder another claim holds is refused
    a.release()
    b.release()
    tally("input:library", "ok")
