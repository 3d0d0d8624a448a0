"""Leave-one-mesh-out fine-tuning and scoring of the learned part segmenter on the labelled real scans.

    # training views of the labelled scans (real_scans.json + training_scans.json), one shard per scan
    python3 scripts/build_part_training_set.py --real-scans ../shared/ext --out /work/data19s11/scans --instances 40 --views 3 --seed 7
    # the evaluation renders (generator camera, colour, GT part masks) of the 12 evaluation scans
    llm-handover dataset generate --real-scans ../shared/ext --out /work/data19s11/real_eval --seed 1911
    # k folds: fine-tune the shipped model once per fold without that fold's scans, score each scan with its fold's model
    python3 scripts/eval_parts_leave_one_mesh_out.py --gen /work/data19/train --scans /work/data19s11/scans \\
        --real /work/data19s11/real_eval --out /work/data19s11/lomo --folds 6 --epochs 2 \\
        --init /work/data19/runs_pointnet/part_net.npz --compare shipped=src/llm_handover/data/part_net.npz
    # the same recipe on every scan (the model to ship if the folds say fine-tuning helps), or with
    # --gen-only the control on generated shards only (what ships: --gen-shards 6 --epochs 3)
    python3 scripts/eval_parts_leave_one_mesh_out.py ... --final src/llm_handover/data/part_net.npz [--gen-only]

Fold recipe (fixed, seeded): the 12 evaluation scans (``real_scans.json``) are permuted with ``--seed`` and
dealt round-robin into ``--folds`` folds, so each scan is in exactly one held-out fold. A fold's model
starts from ``--init`` (the base model trained on generated shapes only; default: the shipped one) and is fine-tuned
for ``--epochs`` epochs (batch norms frozen, cosine learning rate from ``--lr``) on the first
``--gen-shards`` generated training shards plus the scan shards of every scan *not* in the fold (the
training-only scans of ``training_scans.json`` are in every fold's training set: they are other meshes).
Each scan's evaluation scenes are then scored by ``eval parts`` machinery with its fold's model
(``learned``) and ``geometric`` side by side, part reasoning on; the tables pool all scans.
``--train-only`` / ``--score-only`` split the two phases; ``--only`` restricts to some folds (run two
processes on a 2-core machine).
"""

from __future__ import annotations

import argparse
import glob
import json
import logging
import os
import sys
import time
from pathlib import Path


def fold_assignment(scans: list[str], k: int, seed: int) -> list[list[str]]:
    import numpy as np

    order = [scans[i] for i in np.random.default_rng(seed).permutation(len(scans))]
    return [sorted(order[i::k]) for i in range(k)]


def load_views(gen_dir: str, gen_shards: int, scan_dir: str):
    from llm_handover.datasets.training import load_shards
    from llm_handover.perception import part_net_train as T

    gen = T.ViewSet.from_shards(load_shards(sorted(glob.glob(os.path.join(gen_dir, "shard_*.npz")))[:gen_shards]))
    scans = T.ViewSet.from_shards(load_shards(sorted(glob.glob(os.path.join(scan_dir, "scan_*.npz")))))
    return gen, scans


def train_fold(gen, scans, held_out: list[str], args, val=None):
    import numpy as np

    from llm_handover.perception import part_net as PN
    from llm_handover.perception import part_net_train as T

    keep = ~np.isin(scans.family.astype(str), held_out)
    tr = T.ViewSet.concat([gen, scans.subset(keep)])
    init = PN.load_part_net(args.init or None)
    model, hist = T.train(tr, val, init.arch, n_points=init.n_points, batch=32, budget_s=1e9, max_epochs=args.epochs,
                          lr=args.lr, seed=args.seed, threads=1, init=init)
    model.eval()
    cfg = dict(init.config, fine_tune={"epochs": args.epochs, "lr": args.lr, "seed": args.seed, "gen_shards": args.gen_shards,
                                       "scan_views": int(keep.sum()), "gen_views": len(gen), "held_out": held_out,
                                       "seconds": hist["train_seconds"]})
    return model.export(cfg), hist


def scan_dataset(real_dir: Path, scan: str, tmp: Path) -> Path:
    """A dataset folder (symlinks + index.json) of one scan's evaluation scenes."""
    from llm_handover.io.scene import dataset_scene_dirs

    d = tmp / scan
    d.mkdir(parents=True, exist_ok=True)
    rels = []
    for s in dataset_scene_dirs(real_dir):
        if s.name.rsplit("_p", 1)[0] == scan:
            if not (d / s.name).exists():
                os.symlink(s.resolve(), d / s.name)
            rels.append(s.name)
    (d / "index.json").write_text(json.dumps({"scenes": rels}))
    return d


def _scores(res: dict, rename: dict[str, str]) -> dict[str, list]:
    from llm_handover.evaluation.metrics_parts import PartScore, SceneScore

    out = {}
    for v, ss in res["scenes"].items():
        name = v.replace(*next(iter(rename.items()))) if rename else v
        out[name] = [SceneScore(s["scene"], s["object_class"], tuple(PartScore(**p) for p in s["parts"]), tuple(s["spurious"]),
                                tuple(s["notes"])) for s in ss]
    return out


def score(args, folds: list[list[str]]) -> dict:
    """Each scan's scenes: ``geometric`` and ``learned`` (its fold's model), each with part reasoning, plus
    every ``--compare name=weights`` model (fold-independent, e.g. the shipped one) as ``name``."""
    from llm_handover.evaluation.metrics_parts import aggregate
    from llm_handover.evaluation.parts import evaluate_parts
    from llm_handover.evaluation.parts_reasoning import ReasoningPostStep

    out = Path(args.out)
    extra = [c.split("=", 1) for c in args.compare.split(",") if c]
    pooled: dict[str, list] = {}
    per_scan: dict[str, dict] = {}
    for fi, fold in enumerate(folds):
        for scan in fold:
            d = scan_dataset(Path(args.real), scan, out / "tmp")
            runs = [(("geometric", "learned"), str(out / f"fold_{fi}.npz"), {})]
            runs += [(("learned",), w, {"learned": name}) for name, w in extra]
            for backends, weights, rename in runs:
                res = evaluate_parts(d, None, backends=backends, post_steps={"reasoning": ReasoningPostStep(None)},
                                     backend_cfg={"learned": {"weights": weights}})
                for v, ss in _scores(res, rename).items():
                    pooled.setdefault(v, []).extend(ss)
                    per_scan.setdefault(scan, {})[v] = [r.to_dict() for r in aggregate(ss)][-1]
            logging.info("%s (fold %d): %s", scan, fi, {v: r["detection_rate"] for v, r in per_scan[scan].items()})
    tables = {v: [r.to_dict() for r in aggregate(ss)] for v, ss in pooled.items()}
    per_part = {v: {} for v in pooled}
    for v, ss in pooled.items():
        for s in ss:
            for p in s.parts:
                per_part[v].setdefault(f"{s.scene.rsplit('_p', 1)[0]}:{p.part}", []).append((p.detected, p.iou))
        per_part[v] = {k: {"dr": round(sum(d for d, _ in x) / len(x), 3), "iou": round(sum(i for _, i in x) / len(x), 3), "n": len(x)}
                       for k, x in sorted(per_part[v].items())}
    return {"folds": folds, "tables": tables, "per_scan": per_scan, "per_part": per_part}


def markdown(result: dict, with_reasoning: bool = True) -> str:
    """Per-class DR / F1 / IoU, one column per variant (those with part reasoning, or those without)."""
    vs = [v for v in result["tables"] if v.endswith("+reasoning") == with_reasoning]
    lines = ["| class | GT parts | " + " | ".join(f"{v} DR / F1 / IoU" for v in vs) + " |", "|---|---|" + "---|" * len(vs)]
    rows = {v: {r["group"]: r for r in result["tables"][v]} for v in vs}
    for g in rows[vs[0]]:
        cells = [f"{rows[v][g]['detection_rate'] * 100:.1f} % / {rows[v][g]['f1']:.3f} / {rows[v][g]['iou']:.3f}" for v in vs]
        lines.append(f"| {g} | {rows[vs[0]][g]['n_parts']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gen", required=True, help="generated training shards (scripts/build_part_training_set.py)")
    ap.add_argument("--gen-shards", type=int, default=3)
    ap.add_argument("--scans", required=True, help="scan shards (build_part_training_set.py --real-scans)")
    ap.add_argument("--real", default="", help="evaluation renders of the scans (dataset generate --real-scans)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--init", default="", help="exported model to fine-tune (default: the shipped one)")
    ap.add_argument("--folds", type=int, default=6)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compare", default="", help="comma list of name=weights.npz scored beside the fold models")
    ap.add_argument("--only", default="", help="comma list of fold indices to train")
    ap.add_argument("--train-only", action="store_true")
    ap.add_argument("--score-only", action="store_true")
    ap.add_argument("--final", default="", help="instead: fine-tune on every scan and write the model here")
    ap.add_argument("--gen-only", action="store_true", help="with --final: the control, fine-tuned on the generated shards only")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from llm_handover.datasets.real_scans import load_label_specs

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    folds = fold_assignment(sorted(load_label_specs()), args.folds, args.seed)
    if args.final or not args.score_only:
        t0 = time.time()
        gen, scans = load_views(args.gen, args.gen_shards, args.scans)
        logging.info("loaded %d generated and %d scan views in %.0f s", len(gen), len(scans), time.time() - t0)
        if args.final:
            net, hist = train_fold(gen, scans, sorted(set(scans.family.astype(str))) if args.gen_only else [], args)
            net.to_npz(args.final)
            (out / f"{Path(args.final).stem}_history.json").write_text(json.dumps(hist, indent=1))
            print(json.dumps({"final": args.final, "seconds": hist["train_seconds"]}))
            return 0
        only = [int(x) for x in args.only.split(",") if x] or list(range(len(folds)))
        for fi in only:
            net, hist = train_fold(gen, scans, folds[fi], args)
            net.to_npz(out / f"fold_{fi}.npz")
            (out / f"fold_{fi}_history.json").write_text(json.dumps(hist, indent=1))
            logging.info("fold %d %s: %.0f s", fi, folds[fi], hist["train_seconds"])
    if args.train_only:
        return 0
    res = score(args, folds)
    md = markdown(res) + "\nwithout part reasoning:\n\n" + markdown(res, False)
    (out / "lomo.json").write_text(json.dumps(res, indent=1))
    (out / "lomo.md").write_text(f"folds (seed {args.seed}): {res['folds']}\n\n" + md)
    sys.stdout.write(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
