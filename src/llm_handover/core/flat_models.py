"""Fitted scikit-learn tree classifiers as flat numpy arrays: walked without scikit-learn, saved to and
loaded from ``.npz`` so that a process need not fit them (or import scikit-learn) at first use.

Two kinds, each answering exactly what the fitted estimator's ``predict_proba`` answers (tested bit for
bit): :class:`FlatForest` (a random/extra-trees forest classifier: the grounding's size/shape baseline)
and :class:`FlatBoosting` (a binary ``HistGradientBoostingClassifier`` on numeric features: the learned
region merge, the boosted half of the grasp hold model). The package ships each model beside the training samples it was fitted on, with the
SHA-256 of those samples' file in the ``.npz``; :func:`load_matching` returns the model only when that
hash matches, so samples refitted without re-flattening fall back to fitting (``scripts/flatten_models.py``
rebuilds both).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from llm_handover.errors import InputError

log = logging.getLogger(__name__)



def _leaves(X: np.ndarray, roots: np.ndarray, feature: np.ndarray, threshold: np.ndarray, left: np.ndarray,
            right: np.ndarray, missing_left: np.ndarray | None = None) -> np.ndarray:
    """The leaf each sample of ``X`` reaches in each tree, ``(trees, samples)``: all trees walked at once,
    left where the feature is ``<=`` the threshold (a NaN goes where ``missing_left`` says, when given)."""
    nodes = np.repeat(roots[:, None], len(X), axis=1)
    cols = np.broadcast_to(np.arange(len(X)), nodes.shape)
    while True:
        inner = left[nodes] >= 0
        if not inner.any():
            return nodes
        at = nodes[inner]
        x = X[cols[inner], feature[at]]
        go_left = x <= threshold[at] if missing_left is None else np.where(np.isnan(x), missing_left[at], x <= threshold[at])
        nodes[inner] = np.where(go_left, left[at], right[at])

class FlatForest:
    """A fitted scikit-learn forest classifier's trees as flat arrays, walked for all trees at once.

    ``predict_proba`` returns exactly what the forest's own ``predict_proba`` returns (tested bit for bit):
    the same float32 cast of the features, the same ``<=`` test against each node's threshold, each leaf's
    class fractions normalised as the tree does, summed in tree order and divided by the number of trees.
    It exists because the forest's own call dispatches every tree through joblib (~0.5 ms per tree here,
    150 ms for 300 trees), which is most of the grounding's time on a cluttered table."""

    kind = "forest"

    def __init__(self, roots: np.ndarray, feature: np.ndarray, threshold: np.ndarray, left: np.ndarray,
                 right: np.ndarray, proba: np.ndarray, classes: np.ndarray):
        self.roots, self.feature, self.threshold = roots.astype(np.intp), feature.astype(np.intp), threshold
        self.left, self.right, self.proba, self.classes_ = left.astype(np.intp), right.astype(np.intp), proba, classes

    @classmethod
    def from_sklearn(cls, clf: Any) -> FlatForest:
        trees = [e.tree_ for e in clf.estimators_]
        offsets = np.cumsum([0] + [t.node_count for t in trees])[:-1]
        left = np.concatenate([np.where(t.children_left >= 0, t.children_left + o, -1) for t, o in zip(trees, offsets)])
        right = np.concatenate([np.where(t.children_right >= 0, t.children_right + o, -1) for t, o in zip(trees, offsets)])
        n_classes = len(clf.classes_)
        rows = []
        for t in trees:  # DecisionTreeClassifier.predict_proba: the leaf's values over their sum
            v = np.array(t.value[:, 0, :n_classes], dtype=np.float64)
            norm = v.sum(axis=1)[:, np.newaxis]
            norm[norm == 0.0] = 1.0
            rows.append(v / norm)
        return cls(offsets, np.concatenate([t.feature for t in trees]), np.concatenate([t.threshold for t in trees]),
                   left, right, np.concatenate(rows), clf.classes_)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=np.float32).astype(np.float64)  # the trees compare float32 features
        n = len(self.roots)
        leaf_p = self.proba[_leaves(X, self.roots, self.feature, self.threshold, self.left, self.right)]  # (trees, samples, classes)
        total = np.cumsum(leaf_p, axis=0)[-1]  # sequential, in tree order, as the forest adds them
        return total / n

    def arrays(self) -> dict[str, np.ndarray]:
        """What :meth:`from_arrays` needs (inner nodes' thresholds and features, leaves' class fractions)."""
        leaf = self.left < 0
        idx = np.cumsum(leaf) - 1  # a leaf's row in the compact class fractions
        return {"roots": self.roots.astype(np.int32), "feature": np.where(leaf, -1, self.feature).astype(np.int16),
                "threshold": np.where(leaf, 0.0, self.threshold), "left": self.left.astype(np.int32),
                "right": self.right.astype(np.int32), "leaf_proba": self.proba[leaf], "leaf_row": np.where(leaf, idx, -1).astype(np.int32),
                "classes": np.asarray(self.classes_)}

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray]) -> FlatForest:
        proba = np.zeros((len(a["left"]), a["leaf_proba"].shape[1]))
        leaf = a["leaf_row"] >= 0
        proba[leaf] = a["leaf_proba"][a["leaf_row"][leaf]]
        return cls(a["roots"], a["feature"], a["threshold"], a["left"], a["right"], proba, a["classes"])


class FlatBoosting:
    """A fitted binary ``HistGradientBoostingClassifier`` (numeric features, one tree per iteration) as
    flat arrays: the baseline plus every tree's leaf value, summed in iteration order in float64, then the
    logistic function -- what the estimator's ``predict_proba`` computes (tested bit for bit), without its
    OpenMP threads (which wait for each other on a busy machine)."""

    kind = "boosting"

    def __init__(self, roots: np.ndarray, feature: np.ndarray, threshold: np.ndarray, missing_left: np.ndarray,
                 left: np.ndarray, right: np.ndarray, value: np.ndarray, baseline: float, classes: np.ndarray):
        self.roots, self.feature, self.threshold = roots.astype(np.intp), feature.astype(np.intp), threshold
        self.missing_left, self.left, self.right = missing_left.astype(bool), left.astype(np.intp), right.astype(np.intp)
        self.value, self.baseline, self.classes_ = value, float(baseline), classes

    @classmethod
    def from_sklearn(cls, clf: Any) -> FlatBoosting:
        if clf.n_trees_per_iteration_ != 1 or len(clf.classes_) != 2:
            raise InputError("FlatBoosting flattens a binary HistGradientBoostingClassifier only")
        trees = [it[0].nodes for it in clf._predictors]
        if any(t["is_categorical"].any() for t in trees):
            raise InputError("FlatBoosting flattens numeric features only (the model has categorical splits)")
        offsets = np.cumsum([0] + [len(t) for t in trees])[:-1]
        leaf = np.concatenate([t["is_leaf"].astype(bool) for t in trees])
        left = np.concatenate([t["left"].astype(np.int64) + o for t, o in zip(trees, offsets)])
        right = np.concatenate([t["right"].astype(np.int64) + o for t, o in zip(trees, offsets)])
        return cls(offsets, np.concatenate([t["feature_idx"] for t in trees]),
                   np.concatenate([t["num_threshold"] for t in trees]),
                   np.concatenate([t["missing_go_to_left"] for t in trees]),
                   np.where(leaf, -1, left), np.where(leaf, -1, right), np.concatenate([t["value"] for t in trees]),
                   float(np.asarray(clf._baseline_prediction).ravel()[0]), clf.classes_)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        from scipy.special import expit

        X = np.asarray(X, dtype=np.float64)
        nodes = _leaves(X, self.roots, self.feature, self.threshold, self.left, self.right, self.missing_left)
        raw = np.full(len(X), self.baseline)
        for v in self.value[nodes]:  # iteration order, as the estimator adds its trees
            raw += v
        p = expit(raw)
        return np.column_stack([1.0 - p, p])

    def arrays(self) -> dict[str, np.ndarray]:
        return {"roots": self.roots.astype(np.int32), "feature": self.feature.astype(np.int16), "threshold": self.threshold,
                "missing_left": self.missing_left.astype(np.uint8), "left": self.left.astype(np.int32),
                "right": self.right.astype(np.int32), "value": self.value, "baseline": np.array(self.baseline),
                "classes": np.asarray(self.classes_)}

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray]) -> FlatBoosting:
        return cls(a["roots"], a["feature"], a["threshold"], a["missing_left"], a["left"], a["right"], a["value"],
                   float(a["baseline"]), a["classes"])


_KINDS = {c.kind: c for c in (FlatForest, FlatBoosting)}


def flatten(clf: Any) -> FlatForest | FlatBoosting:
    """The flat form of a fitted forest classifier or binary hist-gradient-boosting classifier."""
    if hasattr(clf, "estimators_"):
        return FlatForest.from_sklearn(clf)
    if hasattr(clf, "_predictors"):
        return FlatBoosting.from_sklearn(clf)
    raise InputError(f"cannot flatten a {type(clf).__name__}; give a fitted forest or hist-gb classifier")


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def save_flat(path: str | Path, model: FlatForest | FlatBoosting, source_text: str, **meta: Any) -> Path:
    """Write ``model`` to ``path`` (compressed ``.npz``) with the SHA-256 of the samples it was fitted on."""
    import sklearn

    info = {"kind": model.kind, "source_sha256": sha256_text(source_text), "sklearn": sklearn.__version__, **meta}
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(info)), **model.arrays())
    Path(path).write_bytes(buf.getvalue())
    return Path(path)


def load_flat(data: bytes) -> tuple[FlatForest | FlatBoosting, dict[str, Any]]:
    """A model written by :func:`save_flat` (its bytes) and its metadata."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    info = json.loads(str(a.pop("meta")))
    if info.get("kind") not in _KINDS:
        raise InputError(f"flat model kind {info.get('kind')!r} is unknown; rebuild it with scripts/flatten_models.py")
    return _KINDS[info["kind"]].from_arrays(a), info


def load_matching(package_file: str, source_text: str, package: str = "llm_handover.perception"
                  ) -> tuple[FlatForest | FlatBoosting, dict[str, Any]] | None:
    """The packaged flat model ``package_file`` (in ``package``) when it was fitted on exactly
    ``source_text``; None when it is absent or stale (the caller then fits)."""
    from importlib import resources

    res = resources.files(package).joinpath(package_file)
    if not res.is_file():
        return None
    model, info = load_flat(res.read_bytes())
    if info.get("source_sha256") != sha256_text(source_text):
        log.warning("%s was fitted on other samples than the packaged ones; fitting at first use instead "
                    "(python3 scripts/flatten_models.py rebuilds it)", package_file)
        return None
    return model, info


__all__ = ["FlatBoosting", "FlatForest", "flatten", "load_flat", "load_matching", "save_flat", "sha256_text"]
