"""Samples of the learned region merge (``perception/merge_pairs.json``, ``InstanceConfig.merge = "learned"``).

For every scene of the given sets (cluttered sets with ``instances.png``; single-object sets, whose
object mask is the one instance): the over-segmentation the learned merge starts from (depth steps and
colour edges at ``learned_colour_edge``, half resolution), every pair of segments that meet
(``perception.instances._segment_pairs``), all their :data:`~llm_handover.perception.instances.PAIR_FEATURES`,
and the label: 1 when both segments' majority ground-truth instance is the same, else 0. The output keeps
the columns of ``--features`` and names the ``--learner``; the merge fits that learner on them once per
process. Use sets of seeds that no evaluation uses (generated for training only).

    PYTHONPATH=src python3 benchmarks/fit_merge_model.py DIR [DIR ...] [--single-limit N] [--cache F.npz]
        [--from-cache F.npz ...] [--features all|base|a,b,...] [--learner extra-trees|hist-gb] [--out FILE|-]

The packaged samples (12666 pairs from 645 of the 668 scenes read, the 12 base features and the
boundary net's two, the net's cut at 0.8, hist-gb):

    llm-handover dataset generate --clutter --scenes 80 --seed 2000 --out data/c2000    # 120 of 3000, 6000; 150 of 6100
    llm-handover dataset generate --instances 5 --poses 3 --seed 1000 --out data/s1000
    llm-handover dataset generate --instances 3 --poses 3 --seed 6300 --out data/s6300
    PYTHONPATH=src python3 benchmarks/fit_merge_model.py data/c2000 data/c3000 data/c6000 data/c6100 data/s1000 \
        --single-limit 90 --boundary-cut 0.8 --cache data/cut08_a.npz --out -
    PYTHONPATH=src python3 benchmarks/fit_merge_model.py data/s6300 --single-limit 108 --boundary-cut 0.8 \
        --cache data/cut08_b.npz --out -
    PYTHONPATH=src python3 benchmarks/fit_merge_model.py --from-cache data/cut08_a.npz data/cut08_b.npz \
        --features base+net --learner hist-gb --boundary-cut 0.8
    python3 scripts/flatten_models.py

(extraction about 9 min for the first call, 1 min for the second, the fit and its cross-validation
13-16 s, at load 8-13 on 2 cores shared with other jobs.) Prints the sample counts, 5-fold cross-validation grouped by scene (accuracy, log loss and
Brier score of the out-of-fold probabilities) and the run time; ``--out -`` only cross-validates.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np

from llm_handover.datasets.clutter import read_instance_image
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.boundary_net import boundary_map, load_boundary_net
from llm_handover.perception.instances import (
    MERGE_LEARNERS,
    NET_FEATURES,
    PAIR_FEATURES,
    InstanceConfig,
    _segment_clouds,
    _segment_pairs,
    _segments,
    make_merge_learner,
    pair_features,
)
from llm_handover.perception.object_segmentation import DepthSegmenter


def scene_samples(d: Path, cfg: InstanceConfig) -> tuple[list, list]:
    sc = load_scene(d)
    gt = read_instance_image(d)
    if gt is None:
        gt = sc.object_mask.data.astype(np.int32)
    cl = DepthSegmenter().clusters(sc.frame)
    boundary = boundary_map(sc.frame, cl, load_boundary_net(cfg.boundary_net))
    seg, n = _segments(sc.frame, cl, InstanceConfig(colour_edge=cfg.learned_colour_edge, boundary_cut=cfg.boundary_cut),
                       boundary)
    if n < 2:
        return [], []
    st = cl.stride
    g = gt[::st, ::st][: seg.shape[0], : seg.shape[1]]
    major = {}
    for k in range(1, n + 1):
        ids, cnt = np.unique(g[seg == k], return_counts=True)
        major[k] = int(ids[np.argmax(cnt)])
    direct, pairs = _segment_pairs(sc.frame, cl, seg, cfg)
    feats = pair_features(sc.frame, cl, seg, n, pairs, direct, _segment_clouds(sc.frame, cl, seg), boundary=boundary)
    X = [feats[p].tolist() for p in sorted(feats)]
    y = [int(major[a] == major[b]) for a, b in sorted(feats)]
    return X, y


BASE_FEATURES = PAIR_FEATURES[:12]  # the features before the border geometry


def extract(roots: list[Path], single_limit: int, boundary_cut: float = 0.0,
            boundary_net: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Every pair's full :data:`PAIR_FEATURES` row, label and scene index (for grouped CV), of the
    over-segmentation with the boundary net's cut at ``boundary_cut`` (0: none)."""
    cfg = InstanceConfig(merge="learned", boundary_cut=boundary_cut, boundary_net=boundary_net)
    X, y, groups, sources = [], [], [], []
    for root in roots:
        dirs = dataset_scene_dirs(root)
        if not (dirs and (dirs[0] / "instances.png").exists()):
            dirs = dirs[:single_limit]
        for d in dirs:
            xs, ys = scene_samples(d, cfg)
            groups += [len(sources) * 100000 + dirs.index(d)] * len(ys)
            X += xs
            y += ys
        idx = json.loads((root / "index.json").read_text()) if (root / "index.json").exists() else {}
        sources.append({"set": root.name, "seed": idx.get("seed"), "scenes": len(dirs)})
        print(f"{root}: {len(dirs)} scenes, {len(X)} pairs so far", flush=True)
    return np.asarray(X, float), np.asarray(y, int), np.asarray(groups, np.int64), sources


def grouped_cv(X: np.ndarray, y: np.ndarray, groups: np.ndarray, learner: str) -> dict:
    """5-fold cross-validation grouped by scene (no scene's pairs on both sides): accuracy, log loss
    and Brier score of the out-of-fold probabilities."""
    from sklearn.metrics import brier_score_loss, log_loss
    from sklearn.model_selection import StratifiedGroupKFold

    oof = np.zeros(len(y))
    for tr, te in StratifiedGroupKFold(n_splits=5, shuffle=True, random_state=0).split(X, y, groups):
        clf = make_merge_learner(learner).fit(X[tr], y[tr])
        oof[te] = clf.predict_proba(X[te])[:, list(clf.classes_).index(1)]
    return {"accuracy": round(float(((oof >= 0.5) == y).mean()), 4),
            "log_loss": round(float(log_loss(y, np.clip(oof, 1e-6, 1 - 1e-6))), 4),
            "brier": round(float(brier_score_loss(y, oof)), 4)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", nargs="*", type=Path)
    ap.add_argument("--single-limit", type=int, default=60, help="at most this many scenes of a single-object set")
    ap.add_argument("--cache", type=Path, help="write every pair's full feature rows of DATA here (.npz)")
    ap.add_argument("--from-cache", type=Path, nargs="*", default=[], help="add the pairs of these --cache files")
    ap.add_argument("--features", default="all",
                    help="'all', 'base' (the first 12), 'base+net' (and the boundary net's two) or a comma-separated list")
    ap.add_argument("--boundary-cut", type=float, default=0.0,
                    help="the over-segmentation also cuts where the boundary net's probability exceeds this "
                         "(0: no cut); written to the samples file, which the merge then uses")
    ap.add_argument("--boundary-net", default=None, help="the boundary net's weights (default: the packaged ones)")
    ap.add_argument("--learner", default="extra-trees", choices=MERGE_LEARNERS)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "src/llm_handover/perception/merge_pairs.json")
    a = ap.parse_args()
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())
    t0 = time.perf_counter()
    X, y, groups, sources = np.zeros((0, len(PAIR_FEATURES))), np.zeros(0, int), np.zeros(0, np.int64), []
    if a.data:
        X, y, groups, sources = extract(a.data, a.single_limit, a.boundary_cut, a.boundary_net)
        if a.cache:
            np.savez_compressed(a.cache, X=X, y=y, groups=groups, sources=json.dumps(sources),
                                boundary_cut=a.boundary_cut, boundary_net=str(a.boundary_net or ""))
    for i, f in enumerate(a.from_cache, start=1):
        z = np.load(f)
        if (float(z["boundary_cut"]) if "boundary_cut" in z else 0.0) != a.boundary_cut:
            raise SystemExit(f"{f} was extracted with another --boundary-cut than {a.boundary_cut}")
        if (str(z["boundary_net"]) if "boundary_net" in z else "") != str(a.boundary_net or ""):
            raise SystemExit(f"{f} was extracted with another --boundary-net than {a.boundary_net or 'the packaged one'}")
        X, y = np.vstack([X, z["X"]]), np.concatenate([y, z["y"]])
        groups = np.concatenate([groups, z["groups"] + 10**7 * i])
        sources += json.loads(str(z["sources"]))
    t_extract = time.perf_counter() - t0
    names = ({"all": list(PAIR_FEATURES), "base": list(BASE_FEATURES), "base+net": list(BASE_FEATURES) + list(NET_FEATURES)}
             .get(a.features) or a.features.split(","))
    Xs = X[:, [PAIR_FEATURES.index(f) for f in names]]
    if a.out.name == "-" and len(set(y.tolist())) < 2:  # one-object scenes alone: nothing to cross-validate
        print(f"{len(y)} pairs, all of one label; cached only")
        return
    if a.out.name == "-":  # cross-validation only
        print(f"{len(y)} pairs, {a.features}, {a.learner}: {grouped_cv(Xs, y, groups, a.learner)}")
        return
    cv = grouped_cv(Xs, y, groups, a.learner)
    a.out.write_text(json.dumps({"features": names, "learner": a.learner, "X": Xs.round(4).tolist(),
                                 "y": y.tolist(), "sources": sources, "colour_edge": InstanceConfig().learned_colour_edge,
                                 "boundary_cut": a.boundary_cut,
                                 **({"boundary_net": str(Path(a.boundary_net).resolve())} if a.boundary_net else {}),
                                 "cv_grouped_by_scene": cv}, separators=(",", ":")))
    print(f"{len(y)} pairs ({int(y.sum())} same object) of {len(set(groups.tolist()))} scenes; features {a.features} "
          f"({len(names)}), {a.learner}; 5-fold CV grouped by scene {cv}; majority-class "
          f"{max(np.mean(y), 1 - np.mean(y)):.3f}; extraction {t_extract:.0f} s, total "
          f"{time.perf_counter() - t0:.0f} s; wrote {a.out} ({a.out.stat().st_size / 1e6:.2f} MB)")
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())


if __name__ == "__main__":
    main()
