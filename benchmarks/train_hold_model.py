"""Fit the grasp hold model (``llm_handover.grasping.hold``) on simulated pick-carry-hold trials.

    # 1. trials: every diverse candidate of the pipeline on each case, executed in the simulated cell
    python3 benchmarks/train_hold_model.py collect --data DS_SEED11 --per-task 8 --trials t11.json
    # 2. fit on some trial files, validate on others, write the model
    python3 benchmarks/train_hold_model.py fit --trials t11.json --trials t13.json --validate dev.json \
        --out src/llm_handover/grasping/hold_model.json
    # 3. the boosted half of the shipped estimate, on replay_selection.py collect pickles (docs/grasping.md)
    python3 benchmarks/train_hold_model.py fit-boost --trials train_3203.pkl ... --validate dev.pkl \
        --out src/llm_handover/grasping/hold_boost.npz

``collect`` runs the whole pipeline (offline default, without a hold model: the candidates do not
depend on it, only the choice among them) on the hardware table's cases of a data set
(``dataset generate --seed S``; never the test set, seed 0), computes every candidate's
:func:`hold_features` on the perceived cloud and executes each candidate in the simulated cell with the
evaluation's handover planning (``eval handover`` in pipeline mode), whether or not it lies on the
human part. A trial's label is *held*: the object stayed in the hand through lift, carry and the 2 s
hold (success, or a failure for clearance or orientation); *dropped*: ``grasp_slip_drop``; trials
whose motion failed (nothing was lifted) are left out.

``fit`` standardises the features and fits an L2 logistic regression, its strength chosen by 5-fold
cross-validation grouped by case; prints the cross-validated and the validation AUC and log-loss next
to the generator's score alone (the baseline), and writes the model JSON. The regularisation is the
strongest whose cross-validated log-loss is within 0.002 of the best.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def collect(data: Path, per_task: int, out: Path, seed: int = 0) -> int:
    import llm_handover.evaluation.handover as H
    from llm_handover.errors import HandoverError
    from llm_handover.grasping.hold import FEATURES, hold_features
    from llm_handover.io.scene import load_scene
    from llm_handover.pipeline import PipelineConfig, run_pipeline
    from llm_handover.simulation import PandaKinematics, SimulationConfig, as_sim_object, simulate_handover

    cfg = SimulationConfig()
    rows: list[dict] = []
    with PandaKinematics(cfg) as kin:
        for case in H.build_cases(H.hardware_pairs(), per_task, data, seed):
            pair, t0 = case.pair, time.perf_counter()
            scene = load_scene(data / case.scene_id)
            try:
                r = run_pipeline(scene, H.task_text(pair), pair.object,
                                 PipelineConfig(seed=seed, write_artifacts=False, hold_model=""))
            except HandoverError as e:
                print(f"{case.scene_id}: {type(e).__name__}: {e}", file=sys.stderr)
                continue
            ob = r.object_segmentation
            F = hold_features(r.candidates, ob.points_cam, getattr(ob, "normals_cam", None), ob.table)
            sim_obj = as_sim_object(data / case.scene_id)
            gt_humans, gt_robots = H.gt_parts(pair)
            judged, extra = H._region_kwargs(sim_obj, pair.object, gt_humans[0])
            cam2world = np.asarray(scene.frame.cam2world)
            centers = {n: np.asarray(g.center) for n, g in r.geometries.items() if n != "object" and g.frame == "world"}
            human = r.human_part or r.reasoning.human_grasp_part
            if not any(h in centers for h in human.split("+")):
                centers[human] = np.asarray(r.geometries["object"].center)
            up = r.up_axis_world
            for i, g in enumerate(r.candidates):
                gw = g.transformed(cam2world, "world")
                ch = H._plan_for(gw, None, centers, human, r.reasoning.robot_grasp_part, pair.object, True, cfg, kin,
                                 up_world=None if up is None else np.asarray(up, float))
                res = simulate_handover(sim_obj, gw, ch.plan, judged, config=cfg, robot_part=gt_robots[0],
                                        **H._sim_checks(pair.object, gt_humans[0]), **extra)
                rows.append({"scene_id": case.scene_id, "task": pair.task, "object": pair.object, "index": i,
                             "features": [round(float(v), 6) for v in F[i]], "success": bool(res.success),
                             "cause": res.failure_cause, "held_s": round(float(res.held_s), 3)})
            print(f"{case.scene_id} / {pair.task}: {len(r.candidates)} trials, {time.perf_counter() - t0:.1f} s",
                  flush=True)
            out.write_text(json.dumps({"features": list(FEATURES), "data": str(data), "rows": rows}))
    return len(rows)


def _pairs(Z: np.ndarray, y: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Feature differences held - dropped between candidates of the same case."""
    out = []
    for g in np.unique(groups):
        m = groups == g
        h, d = Z[m & y], Z[m & ~y]
        if len(h) and len(d):
            out.append((h[:, None, :] - d[None, :, :]).reshape(-1, Z.shape[1]))
    return np.vstack(out) if out else np.zeros((0, Z.shape[1]))


def _fit(Z: np.ndarray, y: np.ndarray, groups: np.ndarray, C: float, objective: str) -> tuple[np.ndarray, float]:
    """(coefficients, intercept) on standardised features. ``pointwise``: logistic regression of held on
    the features. ``pairwise``: the direction from a logistic regression on within-case differences
    (what the selector needs: which of one object's candidates holds), then its scale and intercept
    from a one-dimensional logistic fit of held on that score, so the output stays a probability."""
    from sklearn.linear_model import LogisticRegression

    if objective == "pointwise":
        m = LogisticRegression(C=C, max_iter=2000).fit(Z, y)
        return m.coef_[0], float(m.intercept_[0])
    D = _pairs(Z, y, groups)
    w = LogisticRegression(C=C, fit_intercept=False, max_iter=2000).fit(
        np.vstack([D, -D]), np.r_[np.ones(len(D)), np.zeros(len(D))]).coef_[0]
    cal = LogisticRegression(C=1e4, max_iter=2000).fit((Z @ w)[:, None], y)
    return w * float(cal.coef_[0, 0]), float(cal.intercept_[0])


def within_case_auc(p: np.ndarray, y: np.ndarray, groups: np.ndarray) -> float:
    """Share of (held, dropped) candidate pairs of the same case that ``p`` orders right."""
    n = c = 0.0
    for g in np.unique(groups):
        m = groups == g
        h, d = p[m & y], p[m & ~y]
        if len(h) and len(d):
            diff = h[:, None] - d[None, :]
            n += diff.size
            c += float((diff > 0).sum() + 0.5 * (diff == 0).sum())
    return c / n if n else float("nan")


def _trial_rows(path: Path) -> list[dict]:
    """One dict per trial (``features``, ``object``, ``cause``, ``group``) of a trial file: this script's
    ``collect`` JSON, or a ``benchmarks/replay_selection.py collect`` pickle (its executed candidates;
    those judged on the human part before execution are not trials)."""
    from llm_handover.grasping.hold import FEATURES

    if Path(path).suffix == ".pkl":
        import pickle

        rows = []
        for c in pickle.loads(Path(path).read_bytes())["cases"]:
            if c.get("upstream"):
                continue
            for i, o in enumerate(c["outcomes"]):
                if o["held_s"] is None:
                    continue
                rows.append({"features": list(c["hold_features"][i]), "object": c["object"], "cause": o["cause"],
                             "group": f"{path}:{c['scene_id']}:{c['task']}"})
        return rows
    d = json.loads(Path(path).read_text())
    if list(d["features"]) != list(FEATURES):
        raise SystemExit(f"{path}: its features {d['features']} are not this version's {list(FEATURES)}; collect again")
    return [dict(r, group=f"{path}:{r['scene_id']}") for r in d["rows"]]


def load_trials(paths: list[Path], by_class: bool = False, slopes: bool = False
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(features, held labels, scene groups) of the trials whose motion existed; ``by_class``: one
    indicator column per object class appended; ``slopes``: also every feature times each class's
    indicator (:func:`model_features` names them)."""
    from llm_handover.core.catalog import CLASSES

    X, y, groups = [], [], []
    for p in paths:
        for r in _trial_rows(p):
            if r["cause"] == "motion_failure":
                continue
            f = list(r["features"])
            oh = [1.0 if r["object"] == c else 0.0 for c in CLASSES]
            X.append(f + (oh if by_class or slopes else []) + ([v * o for o in oh for v in f] if slopes else []))
            y.append(r["cause"] != "grasp_slip_drop")
            groups.append(r["group"])
    return np.asarray(X, float), np.asarray(y, bool), np.asarray(groups)


def model_features(by_class: bool, slopes: bool = False) -> list[str]:
    """The fitted model's feature names: :data:`FEATURES`, plus ``class:<name>`` per class, plus
    ``class:<name>*<feature>`` per class and feature."""
    from llm_handover.core.catalog import CLASSES
    from llm_handover.grasping.hold import CLASS_FEATURE_PREFIX, FEATURES, INTERACTION_SEPARATOR

    return (list(FEATURES) + ([CLASS_FEATURE_PREFIX + c for c in CLASSES] if by_class or slopes else [])
            + ([f"{CLASS_FEATURE_PREFIX}{c}{INTERACTION_SEPARATOR}{f}" for c in CLASSES for f in FEATURES]
               if slopes else []))


def fit(trials: list[Path], validate: list[Path], out: Path | None, cs: tuple[float, ...] = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0),
        objective: str = "pointwise", by_class: bool = False, slopes: bool = False) -> dict:
    from sklearn.metrics import log_loss, roc_auc_score
    from sklearn.model_selection import GroupKFold

    from llm_handover.grasping.hold import FEATURES, HoldModel

    names = model_features(by_class, slopes)
    X, y, groups = load_trials(trials, by_class, slopes)
    print(f"training trials: {len(y)} ({int((~y).sum())} dropped) from {len(set(groups))} cases")
    mean, scale = X.mean(0), X.std(0)
    scale[scale < 1e-9] = 1.0
    Z = (X - mean) / scale
    cv = GroupKFold(n_splits=5)
    scores = []
    for C in cs:
        p = np.zeros(len(y))
        for tr, te in cv.split(Z, y, groups):
            coef, icpt = _fit(Z[tr], y[tr], groups[tr], C, objective)
            p[te] = 1.0 / (1.0 + np.exp(-(Z[te] @ coef + icpt)))
        auc, ll = roc_auc_score(y, p), log_loss(y, p)
        print(f"  C={C:<5} cross-validated AUC {auc:.3f}, within-case {within_case_auc(p, y, groups):.3f}, "
              f"log-loss {ll:.3f}")
        scores.append((C, auc, ll))
    # the strongest regularisation within 0.002 of the best log-loss (collinear lever features otherwise
    # trade large opposite coefficients for nothing)
    low = min(s[2] for s in scores)
    best = next(s for s in scores if s[2] <= low + 0.002)
    print(f"  chosen C={best[0]}")
    score_col = FEATURES.index("score")
    print(f"  baseline (generator score alone): AUC {roc_auc_score(y, X[:, score_col]):.3f}")
    C = best[0]
    coef, icpt = _fit(Z, y, groups, C, objective)
    info = {"objective": objective, "C": C, "cv_auc": round(best[1], 4), "cv_log_loss": round(best[2], 4), "n_trials": int(len(y)),
            "n_dropped": int((~y).sum()), "trials": [Path(t).name for t in trials]}
    if validate:
        Xv, yv, gv = load_trials(validate, by_class, slopes)
        pv = 1.0 / (1.0 + np.exp(-(((Xv - mean) / scale) @ coef + icpt)))
        info.update(validation_auc=round(float(roc_auc_score(yv, pv)), 4),
                    validation_log_loss=round(float(log_loss(yv, pv)), 4),
                    validation_score_auc=round(float(roc_auc_score(yv, Xv[:, score_col])), 4),
                    validation_within_case_auc=round(within_case_auc(pv, yv, gv), 4),
                    validation_score_within_case_auc=round(within_case_auc(Xv[:, score_col], yv, gv), 4),
                    validation=[Path(t).name for t in validate], n_validation=int(len(yv)))
        print(f"validation: {len(yv)} trials ({int((~yv).sum())} dropped): AUC {info['validation_auc']:.3f}, "
              f"log-loss {info['validation_log_loss']:.3f}, within-case {info['validation_within_case_auc']:.3f}; "
              f"generator score alone AUC {info['validation_score_auc']:.3f}, "
              f"within-case {info['validation_score_within_case_auc']:.3f}")
    info["by_class"] = by_class or slopes
    info["class_slopes"] = slopes
    model = HoldModel(tuple(names), mean, scale, coef, icpt, info)
    print("coefficients (per standard deviation):")
    for f, c in sorted(zip(names, coef), key=lambda t: -abs(t[1]))[:30]:
        print(f"  {f:18s} {c:+.3f}")
    if out is not None:
        out.write_text(json.dumps(model.to_dict(), indent=1) + "\n")
        print(f"wrote {out}")
    return info


#: the boosted model's learner (fixed: chosen once on the cross-validation below, not tuned on an HSR set)
BOOST_PARAMS = {"max_iter": 300, "learning_rate": 0.05, "max_leaf_nodes": 15, "min_samples_leaf": 40,
                "l2_regularization": 1.0, "random_state": 0}


def fit_boost(trials: list[Path], validate: list[Path], out: Path | None) -> dict:
    """Gradient-boosted trees on the features and the class indicator (``grasping.hold.BoostedHoldModel``):
    5-fold grouped cross-validation, the validation files' AUC / log-loss / within-case AUC next to the
    shipped logistic model's and the two's mean (the pipeline's ``"shipped"`` estimate), and the flat model
    written to ``out`` (``.npz``)."""
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.metrics import log_loss, roc_auc_score
    from sklearn.model_selection import GroupKFold

    from llm_handover.core.flat_models import flatten, save_flat
    from llm_handover.grasping.hold import BoostedHoldModel, HoldModel

    X, y, groups = load_trials(trials, by_class=True)
    print(f"training trials: {len(y)} ({int((~y).sum())} dropped) from {len(set(groups))} cases")
    p = np.zeros(len(y))
    for tr, te in GroupKFold(n_splits=5).split(X, y, groups):
        p[te] = HistGradientBoostingClassifier(**BOOST_PARAMS).fit(X[tr], y[tr]).predict_proba(X[te])[:, 1]
    info = {"learner": "HistGradientBoostingClassifier", "params": BOOST_PARAMS, "cv_auc": round(float(roc_auc_score(y, p)), 4),
            "cv_log_loss": round(float(log_loss(y, p)), 4), "cv_within_case_auc": round(within_case_auc(p, y, groups), 4),
            "n_trials": int(len(y)), "n_dropped": int((~y).sum()), "trials": [Path(t).name for t in trials]}
    print(f"  cross-validated AUC {info['cv_auc']:.3f}, within-case {info['cv_within_case_auc']:.3f}, "
          f"log-loss {info['cv_log_loss']:.3f}")
    t0 = time.perf_counter()
    clf = HistGradientBoostingClassifier(**BOOST_PARAMS).fit(X, y)
    info["fit_s"] = round(time.perf_counter() - t0, 1)
    flat = flatten(clf)
    boosted = BoostedHoldModel(flat, info)
    if validate:
        rows = [r for v in validate for r in _trial_rows(v) if r["cause"] != "motion_failure"]
        yv = np.array([r["cause"] != "grasp_slip_drop" for r in rows])
        gv = np.array([r["group"] for r in rows])
        logistic = HoldModel.load()
        pb = np.array([boosted.predict(np.asarray([r["features"]]), r["object"])[0] for r in rows])
        pl = np.array([logistic.predict(np.asarray([r["features"]]), r["object"])[0] for r in rows])
        for name, pv in (("boosted", pb), ("shipped logistic", pl), ("mean of the two", 0.5 * (pb + pl))):
            info[f"validation_{name.replace(' ', '_')}"] = {
                "auc": round(float(roc_auc_score(yv, pv)), 4), "log_loss": round(float(log_loss(yv, pv)), 4),
                "within_case_auc": round(within_case_auc(pv, yv, gv), 4)}
            print(f"validation ({len(yv)} trials, {int((~yv).sum())} dropped), {name}: AUC "
                  f"{roc_auc_score(yv, pv):.3f}, log-loss {log_loss(yv, pv):.3f}, within-case {within_case_auc(pv, yv, gv):.3f}")
        info["validation"] = [Path(v).name for v in validate]
    if out is not None:
        save_flat(out, flat, json.dumps(info["trials"]), **{k: v for k, v in info.items() if k != "trials"},
                  trials=info["trials"])
        print(f"wrote {out}")
    return info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="simulate every candidate of the pipeline on a data set's cases")
    c.add_argument("--data", type=Path, required=True)
    c.add_argument("--per-task", type=int, default=5)
    c.add_argument("--trials", type=Path, required=True, help="output JSON")
    f = sub.add_parser("fit", help="fit the logistic hold model on trial files")
    f.add_argument("--trials", type=Path, action="append", required=True)
    f.add_argument("--validate", type=Path, action="append", default=[])
    f.add_argument("--out", type=Path, default=None, help="model JSON to write")
    f.add_argument("--objective", choices=("pointwise", "pairwise"), default="pointwise",
                   help="pointwise: held vs dropped over all trials; pairwise: within each case, then calibrated")
    f.add_argument("--by-class", action="store_true",
                   help="add one indicator per object class (the pipeline knows the object's name from the task)")
    f.add_argument("--class-slopes", action="store_true",
                   help="also every feature per object class (class:<name>*<feature>; implies --by-class)")
    f.add_argument("--c", type=float, action="append", default=None,
                   help="regularisation strength(s) to try (default 0.01 ... 3; the strongest within 0.002 of the "
                        "best cross-validated log-loss is kept)")
    b = sub.add_parser("fit-boost", help="fit the boosted hold model (the shipped estimate's other half) on trial files")
    b.add_argument("--trials", type=Path, action="append", required=True)
    b.add_argument("--validate", type=Path, action="append", default=[])
    b.add_argument("--out", type=Path, default=None, help="flat model .npz to write")
    a = ap.parse_args(argv)
    if a.cmd == "fit-boost":
        fit_boost(a.trials, a.validate, a.out)
    elif a.cmd == "collect":
        n = collect(a.data, a.per_task, a.trials)
        print(f"{n} trials -> {a.trials}")
    else:
        fit(a.trials, a.validate, a.out, cs=tuple(a.c) if a.c else (0.01, 0.03, 0.1, 0.3, 1.0, 3.0),
            objective=a.objective, by_class=a.by_class, slopes=a.class_slopes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
