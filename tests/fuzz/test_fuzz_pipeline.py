"""Whole-pipeline cases on a generated hammer scene: inputs no schema can refuse but the run must (depth
in the wrong unit, the wrong object named, an upside-down camera pose), and one full run against a
hostile API model (it echoes the key, prints terminal escapes, answers grasp selection with HTML)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fuzzkit import (
    FAKE_KEY,
    _kind,
    _valid_text,
    cli_outcome,
    completion,
    run_cli,
    send,
    snapshot,
    tally,
    write_violations,
)
from PIL import Image

TASK = "hand me the hammer, I want to hit a nail"


@pytest.fixture(scope="module")
def hammer_dir(tmp_path_factory):
    from llm_handover.datasets import make_scene
    from llm_handover.io import save_scene

    d = tmp_path_factory.mktemp("fuzz_pipeline") / "hammer"
    save_scene(make_scene("hammer", instance=2, pose=1, seed=11).scene, d)
    return d


def _variant(src, dst, change):
    import shutil

    shutil.copytree(src, dst)
    change(dst)
    return dst


def _depth_times(k):
    def f(d):
        a = np.asarray(Image.open(d / "depth.png")).astype(np.uint32) * k
        Image.fromarray(np.clip(a, 0, 65535).astype(np.uint16)).save(d / "depth.png")
    return f


def _inverted(d):
    a = np.asarray(Image.open(d / "depth.png")).astype(np.int64)
    v = a > 0
    Image.fromarray(np.where(v, a.max() + a[v].min() - a, 0).astype(np.uint16)).save(d / "depth.png")


def _checkerboard(d):
    a = np.asarray(Image.open(d / "depth.png"))
    yy, xx = np.mgrid[: a.shape[0], : a.shape[1]]
    Image.fromarray(np.where((yy // 16 + xx // 16) % 2 == 0, 500, 1000).astype(np.uint16)).save(d / "depth.png")


def _upside_down(d):
    m = np.asarray(json.loads((d / "camera_pose.json").read_text())["cam2world"])
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # world rotated 180 deg about x: world z points into the table
    (d / "camera_pose.json").write_text(json.dumps({"cam2world": (flip @ m).tolist()}))


@pytest.mark.parametrize("name,change,extra,rc,words", [
    ("depth_x10", _depth_times(10), [], 1, "size check"),
    ("wrong_object", None, ["--object", "mug"], 1, "size check"),
    ("upside_down_pose", _upside_down, [], 2, "camera-pose check"),
    ("inverted_depth", _inverted, [], 1, "size check"),
    ("checkerboard_depth", _checkerboard, [], 1, "size check"),
])
def test_implausible_scenes_are_refused(hammer_dir, tmp_path, name, change, extra, rc, words):
    scene = _variant(hammer_dir, tmp_path / "scene", change) if change else hammer_dir
    before = snapshot(tmp_path)
    res = run_cli(["run", "--scene", str(scene), "--task", TASK, "--out", str(tmp_path / "out"), *extra], timeout_s=240)
    outcome = cli_outcome(res)
    bad = write_violations(before, snapshot(tmp_path), ("out",))
    tally("input:pipeline", bad[0].split(":")[0] if bad else outcome)
    assert not bad
    assert res["rc"] == rc and words in res["stderr"], res["stderr"][-500:]
    assert outcome == {1: "runtime_error", 2: "input_error"}[rc]


def test_a_full_run_against_a_hostile_model(hammer_dir, tmp_path, fake_openai):
    """Task reasoning gets an HTML page (the offline fallback answers; the import race this once hit is
    gone); grasp selection a valid answer that echoes the API key and terminal escapes (redacted,
    stripped); part reasoning answers for the wrong query with the key in them (its own offline fallback)."""
    def behave(h, body):
        k = _kind(body)
        if k == "task_reasoning":
            return send(h, 200, b"<html><body>502 Bad Gateway</body></html>", "text/html")
        if k == "grasp_selection":
            return send(h, 200, completion(_valid_text(body, reasoning=f"keep clear \x1b[2J\x1b]0;x\x07 {FAKE_KEY}",
                                                       index=0)))
        return send(h, 200, completion(json.dumps({"unexpected": FAKE_KEY})))

    fake_openai.behave = behave
    before = snapshot(tmp_path)
    scene_before = snapshot(hammer_dir)
    out = tmp_path / "out"
    res = run_cli(["run", "--scene", str(hammer_dir), "--task", "\x1b[31m" + TASK + "\x07", "--reasoner", "openai:fake",
                   "--llm-timeout", "2", "--deadline", "200", "--out", str(out), "--json"],
                  env={"LLM_HANDOVER_ALLOW_MODEL_REQUESTS": "1"}, timeout_s=300)
    outcome = cli_outcome(res)
    texts = [res["stdout"], res["stderr"]] + [p.read_text(errors="replace") for p in out.glob("*.json*")]
    leaked = any(FAKE_KEY in t for t in texts)
    bad = write_violations(before, snapshot(tmp_path), ("out",))
    tally("fault:pipeline_run", "leak" if leaked else ("fallback" if outcome == "ok" else outcome))
    assert outcome == "ok", res["stderr"][-800:]
    assert not leaked and not bad and snapshot(hammer_dir) == scene_before
    d = json.loads(res["stdout"])
    assert d["reasoning"]["fallback"] and "offline fallback" in d["reasoning"]["fallback"]
    assert d["grasp"]["fallback"] is None and d["grasp"]["index"] == 0
    assert "\x1b" not in d["task"] and "\x07" not in d["task"]
    assert json.loads((out / "result.json").read_text())["reasoning"]["fallback"] == d["reasoning"]["fallback"]
    assert d["object_check"]["known_class"] and 0.15 < d["object_check"]["size_m"] < 0.6
