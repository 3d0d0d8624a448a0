"""Handover success rate on freshly generated data sets: does a gain on the test set carry over?

The test set (``dataset generate``, seed 0) and the dev set (seed 7) have been looked at case by case;
a change that helps them may not help new scenes. This script generates one data set per given seed
(the hardware table's classes, the generator's defaults), runs ``eval handover`` on each in pipeline
mode (and GT mode with ``--gt``), constraints on, and prints one row per seed plus their mean -- the
number to compare variants on before the test set is run.

    python3 benchmarks/bench_handover_fresh.py --seeds 11,13,21 --out /tmp/fresh [--gt] [--parts-backend geometric,learned]

Data sets already in ``--out/seed_S`` (with ``index.json``) are reused. Each seed takes about a
minute to generate and two to evaluate on a 2-core machine (GT mode: four more).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="11,13", help="comma-separated data-set seeds (not 0 or 7)")
    ap.add_argument("--out", required=True, help="folder for the data sets and the reports")
    ap.add_argument("--gt", action="store_true", help="also run GT mode (ground-truth inputs)")
    ap.add_argument("--per-task", type=int, default=5)
    ap.add_argument("--parts-backend", default="", help="comma list of part backends for pipeline mode (default: the pipeline's)")
    args = ap.parse_args(argv)

    from llm_handover.datasets.generator import generate_dataset
    from llm_handover.evaluation import handover as H

    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    if any(s in (0, 7) for s in seeds):
        print("seeds 0 and 7 are the test and dev sets; give fresh ones", file=sys.stderr)
        return 2
    out = Path(args.out)
    classes = sorted({p.object for p in H.hardware_pairs()})
    backends = [b for b in args.parts_backend.split(",") if b] or [None]
    modes = [f"pipeline:{b}" if b else "pipeline" for b in backends] + (["gt"] if args.gt else [])
    rows = []
    for seed in seeds:
        data = out / f"seed_{seed}"
        if not (data / "index.json").exists():
            t = time.perf_counter()
            generate_dataset(data, classes=classes, seed=seed)
            print(f"seed {seed}: generated {data} in {time.perf_counter() - t:.0f} s", flush=True)
        row = {"seed": seed}
        for mode in modes:
            t = time.perf_counter()
            m, _, backend = mode.partition(":")
            rep = H.evaluate(mode=m, per_task=args.per_task, data=data, constraints=(True,), parts_backend=backend or None)
            (out / f"seed_{seed}_{mode.replace(':', '_')}.json").write_text(json.dumps(rep, indent=1, default=str))
            n = rep["n_handovers"]["constraints"]
            hsr = rep["overall_hsr"]["constraints"]
            row[mode] = (hsr, round(hsr * n), n, rep["failure_breakdown"]["constraints"])
            print(f"seed {seed} {mode}: HSR {100 * hsr:.1f} % ({round(hsr * n)}/{n}) in {time.perf_counter() - t:.0f} s; "
                  f"failures {rep['failure_breakdown']['constraints']}", flush=True)
        rows.append(row)
    print(f"\nload {tuple(round(x, 2) for x in os.getloadavg())}; constraints on, {args.per_task} handovers per pair")
    print("| seed | " + " | ".join(modes) + " |")
    print("|---|" + "---|" * len(modes))
    for row in rows:
        print(f"| {row['seed']} | " + " | ".join(f"{100 * row[m][0]:.1f} % ({row[m][1]}/{row[m][2]})" for m in modes) + " |")
    for m in modes:
        mean = sum(r[m][0] for r in rows) / len(rows)
        print(f"mean {m}: {100 * mean:.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
