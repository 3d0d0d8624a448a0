"""Render the learned part segmenter's training / validation shards (see llm_handover.datasets.training).

    python3 scripts/build_part_training_set.py --out /work/data19/train --instances 220 --views 3 --seed 1 --split train
    python3 scripts/build_part_training_set.py --out /work/data19/val --instances 20 --views 3 --seed 101 --split heldout

    python3 scripts/build_part_training_set.py --real-scans ../shared/ext --out /work/data19s11/scans --instances 40 --views 3 --seed 7

    python3 scripts/build_part_training_set.py --scenes --out /tmp/heldout_202 --instances 3 --seed 202 --split heldout

``--scenes`` writes evaluation scene folders (the generator's layout, for ``eval parts`` / ``eval handover``)
instead of training shards. Shards are written outside the repository; docs/perception.md gives the recipe and its measured time.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from llm_handover.datasets.training import build_training_set


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--instances", type=int, default=220, help="instances per class")
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--split", default="train", choices=["train", "heldout", "all"])
    ap.add_argument("--classes", default="", help="comma-separated classes (default: all 12)")
    ap.add_argument("--families", default="", help="comma-separated family names: only these (default: all of the split)")
    ap.add_argument("--workers", type=int, default=max(1, min(2, os.cpu_count() or 1)))
    ap.add_argument("--real-scans", default="", help="the shared ext folder: render the labelled real scans "
                    "(real_scans.json + training_scans.json), --instances size-jittered copies x --views each, one shard per scan")
    ap.add_argument("--scenes", action="store_true", help="write scene folders (3 poses each) instead of shards")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    classes = [c.replace("_", " ") for c in args.classes.split(",") if c] or None
    if args.real_scans:
        from llm_handover.datasets.training import build_scan_shards

        summary = build_scan_shards(args.real_scans, args.out, copies=args.instances, views=args.views, seed=args.seed,
                                    workers=args.workers)
        with open(os.path.join(args.out, "summary.json"), "w") as f:
            json.dump(summary, f, indent=1)
        print(json.dumps(summary))
        return 0
    if args.scenes:
        from llm_handover.datasets.training import generate_family_scenes

        dirs = generate_family_scenes(args.out, args.split, args.instances, 3, args.seed, classes)
        print(json.dumps({"scenes": len(dirs), "out": args.out, "split": args.split, "seed": args.seed}))
        return 0
    families = [f for f in args.families.split(",") if f] or None
    summary = build_training_set(args.out, args.instances, args.views, args.seed, args.split, classes, args.workers,
                                 families=families)
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
