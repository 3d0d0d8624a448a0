"""Wall time of ``llm-handover --help`` / ``--version`` against bare interpreter start-up, and the import
profile of ``--help``; optionally side by side with another checkout's ``src`` (e.g. the code before a
change). Prints medians of interleaved runs and the machine load.

    python benchmarks/cli_startup.py [--runs 15] [--other-src /path/to/other/src]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _time(cmd: list[str], src: Path | None) -> float:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def _import_profile(src: Path, top: int) -> tuple[float, int, list[str]]:
    """(seconds spent importing for the command -- top-level imports other than the interpreter's own
    start-up (site, encodings) --, how many modules, the largest top-level imports)."""
    code = "from llm_handover.cli.main import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", code], env=dict(os.environ, PYTHONPATH=str(src)),
                       capture_output=True, text=True, check=True)
    rows = []
    for line in r.stderr.splitlines():
        if line.startswith("import time:") and "|" in line and "cumulative" not in line:
            self_us, cum_us, raw = line.split(":", 1)[1].split("|")
            rows.append((int(cum_us), raw[1:], raw.strip()))
    startup = {"site", "encodings", "_frozen_importlib_external", "zipimport", "codecs", "io", "abc"}
    ours = [(c, n) for c, raw, n in rows if not raw.startswith(" ") and n not in startup]
    total_s = sum(c for c, _ in ours) / 1e6
    top_rows = [f"{c / 1e3:8.1f} ms  {n}" for c, n in sorted(ours, reverse=True)[:top]]
    n_modules = sum(1 for _ in rows)
    return total_s, n_modules, top_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=15, help="interleaved runs per variant (default 15)")
    ap.add_argument("--other-src", type=Path, default=None, help="a second src folder to time side by side")
    ap.add_argument("--top", type=int, default=8, help="largest imports to list (default 8)")
    args = ap.parse_args()
    variants = {"this": SRC}
    if args.other_src:
        variants["other"] = args.other_src
    cmds = {"python -c pass": ([sys.executable, "-c", "pass"], None)}
    for v, src in variants.items():
        cmds[f"{v}: --help"] = ([sys.executable, "-m", "llm_handover.cli.main", "--help"], src)
        cmds[f"{v}: --version"] = ([sys.executable, "-m", "llm_handover.cli.main", "--version"], src)
    times: dict[str, list[float]] = {k: [] for k in cmds}
    print(f"load before: {os.getloadavg()}")
    for _ in range(args.runs):
        for k, (cmd, src) in cmds.items():
            times[k].append(_time(cmd, src))
    print(f"load after:  {os.getloadavg()}")
    print(f"{'command':<22} {'median s':>9} {'min s':>7}")
    for k, ts in times.items():
        print(f"{k:<22} {statistics.median(ts):9.3f} {min(ts):7.3f}")
    for v, src in variants.items():
        total, n_mod, rows = _import_profile(src, args.top)
        print(f"\n{v}: `--help` imports {n_mod} modules; {total * 1e3:.0f} ms beyond the interpreter's start-up; "
              "largest top-level imports:")
        print("\n".join(rows))


if __name__ == "__main__":
    main()
