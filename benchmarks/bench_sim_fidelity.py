"""Numerical convergence of the simulated handover: the same handovers at several solver settings, side by side.

Usage:
    python3 benchmarks/bench_sim_fidelity.py --data DATASET [--mode pipeline|gt] [--per-task 5]
        [--setting "solver_iterations=50" --setting "solver_iterations=200" ...]

Every setting is a ``;``-separated list of ``SimulationConfig`` overrides (as ``eval handover --sim``).
The last setting is the reference (default: a 4x finer time step with 200 solver iterations). For each
setting the script prints the HSR, the median wall time of one simulated handover, and on how many
handovers the outcome (success or the failure cause) agrees with the reference, then every handover
whose outcome differs between settings. A setting is converged when it agrees with finer ones; the
default of ``SimulationConfig`` should be the cheapest converged setting (docs/simulation.md).

Pipeline mode is the clean comparison: its grasps come from the image, so only the physics changes.
In gt mode the ground-truth grasp is chosen on the object where it settles in the simulated cell, so
a setting can also move the grasp. The machine is shared: read the timings with the printed load.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

DEFAULT_SETTINGS = (
    "solver_iterations=50",
    "solver_iterations=100",
    "solver_iterations=200",
    "solver_iterations=400",
    "time_step=0.0010416666666666667;solver_iterations=200",
)


def outcome(rec: dict) -> str:
    return "ok" if rec["success"] else str(rec["cause"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None, help="dataset folder (default: generated in memory)")
    ap.add_argument("--mode", default="pipeline", choices=("pipeline", "gt"))
    ap.add_argument("--per-task", type=int, default=5, help="handovers per object-task pair (15 pairs)")
    ap.add_argument("--setting", action="append", default=None,
                    help="';'-separated SimulationConfig overrides; repeat; the last one is the reference")
    args = ap.parse_args()

    from llm_handover.evaluation.handover import evaluate
    from llm_handover.simulation import SimulationConfig
    from llm_handover.simulation.config import overrides_from_strings

    settings = args.setting or list(DEFAULT_SETTINGS)
    reports = []
    for s in settings:
        cfg = SimulationConfig().with_overrides(overrides_from_strings([x for x in s.split(";") if x]))
        load = os.getloadavg()[0]
        rep = evaluate(mode=args.mode, per_task=args.per_task, data=args.data, constraints=(True,), sim_config=cfg)
        outcomes = {(r["scene_id"], r["task"]): outcome(r) for r in rep["records"]}
        reports.append((s, rep, outcomes, load))
        print(f"done: {s}  HSR {rep['overall_hsr']['constraints']:.1%}  sim median {rep['sim_wall_s_median']:.2f} s",
              flush=True)
    ref = reports[-1][2]
    print(f"\n{args.mode} mode, {len(ref)} handovers; reference = {settings[-1]}\n")
    print("| setting | HSR | agrees with reference | sim wall median (s) | load at start |")
    print("|---|---|---|---|---|")
    for s, rep, out, load in reports:
        agree = sum(out.get(k) == v for k, v in ref.items())
        print(f"| `{s}` | {rep['overall_hsr']['constraints']:.1%} | {agree}/{len(ref)} | "
              f"{rep['sim_wall_s_median']:.2f} | {load:.2f} |")
    differ = [k for k in ref if len({out.get(k) for _, _, out, _ in reports}) > 1]
    if differ:
        print("\nhandovers whose outcome depends on the setting:\n")
        print("| scene | task | " + " | ".join(f"`{s}`" for s in settings) + " |")
        print("|---|---|" + "---|" * len(settings))
        for k in differ:
            print(f"| {k[0]} | {k[1]} | " + " | ".join(out.get(k, "-") for _, _, out, _ in reports) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
