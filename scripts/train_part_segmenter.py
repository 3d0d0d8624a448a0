"""Train the learned part segmenter + shape classifier (torch CPU) and export it for the numpy forward pass.

    python3 scripts/build_part_training_set.py --out /work/data19/train --instances 220 --views 3 --seed 1 --split train
    python3 scripts/build_part_training_set.py --out /work/data19/val --instances 20 --views 3 --seed 101 --split heldout
    python3 scripts/train_part_segmenter.py --train /work/data19/train --val /work/data19/val \
        --arch pointnet,edge --budget-min 30 --out src/llm_handover/data/part_net.npz

Each architecture trains for at most ``--budget-min`` minutes (one torch thread: on this shared 2-core
machine two threads spin-wait and run 5-10x slower), is scored on the validation shards (held-out
shape families and seed: point accuracy, mean part IoU, class accuracy), exported to
``<work-dir>/part_net_<arch>.npz``; the best by validation part IoU is copied to ``--out``. A JSON report with
the histories goes to ``<work-dir>/part_net_report.json``.
"""

from __future__ import annotations

import argparse
import glob
import json
import logging
import os
import shutil
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True, help="folder of training shards")
    ap.add_argument("--val", required=True, help="folder of validation shards (held-out families)")
    ap.add_argument("--arch", default="pointnet,edge")
    ap.add_argument("--max-shards", type=int, default=0, help="use only the first N training shards (0: all)")
    ap.add_argument("--points", type=int, default=0, help="points per object (default 256; with --init: its own)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--budget-min", type=float, default=30.0, help="training minutes per architecture")
    ap.add_argument("--max-epochs", type=int, default=60)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--weight-power", type=float, default=0.5,
                    help="part loss weight = the part's share of the view to this negative power (0.5: 1/sqrt, 1: 1/share)")
    ap.add_argument("--init", default="", help="fine-tune this exported .npz (its architecture and points; batch norms frozen)")
    ap.add_argument("--out", default="src/llm_handover/data/part_net.npz")
    ap.add_argument("--work-dir", default="/tmp/part_net_runs", help="per-architecture exports and the JSON report")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    log = logging.getLogger("train_part_segmenter")
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))

    import numpy as np  # noqa: F401
    import torch

    from llm_handover.datasets.training import load_shards
    from llm_handover.perception import part_net_train as T

    t0 = time.time()
    shards = sorted(glob.glob(os.path.join(args.train, "shard_*.npz")))
    if args.max_shards:
        shards = shards[: args.max_shards]
    td = load_shards(shards)
    n_inst = len({(int(c), int(i)) for c, i in zip(td["cls"], td["instance"])})
    tr = T.ViewSet.from_shards(td)
    va = T.ViewSet.from_shards(load_shards(sorted(glob.glob(os.path.join(args.val, "shard_*.npz")))))
    log.info("loaded %d training views (%d instances, %d shards) and %d validation views in %.0f s",
                 len(tr), n_inst, len(shards), len(va), time.time() - t0)
    os.makedirs(args.work_dir, exist_ok=True)
    stem = os.path.join(args.work_dir, "part_net")
    report = {"train_views": len(tr), "train_instances": n_inst, "train_shards": len(shards), "val_views": len(va), "train_dir": args.train, "val_dir": args.val,
              "torch": torch.__version__, "threads": args.threads, "runs": []}
    best = None
    init = None
    args.points = args.points or (0 if args.init else 256)
    if args.init:
        from llm_handover.perception.part_net import load_part_net

        init = load_part_net(args.init)
        args.arch, args.points = init.arch, args.points or init.n_points
    for arch in [a for a in args.arch.split(",") if a]:
        model, hist = T.train(tr, va, arch, n_points=args.points, batch=args.batch, budget_s=args.budget_min * 60,
                              max_epochs=args.max_epochs, lr=args.lr, seed=args.seed, threads=args.threads, init=init,
                              weight_power=args.weight_power)
        hist.update(T.evaluate(model, va, args.points))
        model.eval()
        cfg = {"points": args.points, "seed": args.seed, "train_views": len(tr), "epochs": hist["n_epochs"],
               "train_seconds": hist["train_seconds"], "weight_power": args.weight_power,
               "val": {k: hist[k] for k in ("val_point_acc", "val_part_iou", "val_small_part_iou", "val_class_acc")}}
        if init is not None:
            cfg["fine_tuned_from"] = {k: init.config.get(k) for k in ("epochs", "train_views", "seed", "weight_power")}
        path = f"{stem}_{arch}.npz"
        model.export(cfg).to_npz(path)
        hist["path"] = path
        report["runs"].append(hist)
        log.info("%s: %s", arch, {k: hist[k] for k in ("val_point_acc", "val_part_iou", "val_small_part_iou", "val_class_acc", "train_seconds")})
        if best is None or hist["val_part_iou"] > best["val_part_iou"]:
            best = hist
    shutil.copyfile(best["path"], args.out)
    report["chosen"] = best["arch"]
    report["total_seconds"] = round(time.time() - t0, 1)
    with open(f"{stem}_report.json", "w") as f:
        json.dump(report, f, indent=1)
    print(json.dumps({r["arch"]: {k: r[k] for k in ("val_point_acc", "val_part_iou", "val_small_part_iou", "val_class_acc", "n_epochs", "train_seconds")}
                      for r in report["runs"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
