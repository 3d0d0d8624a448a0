"""The learned part segmenter's network, as a numpy forward pass (no torch at run time).

A compact point network in the table frame of the object (:func:`canonical_frame`): ``points`` object
points sampled from its 3 mm voxel subsample, per point 12 input features (metric and size-normalised
coordinates, normal, viewing direction). Two architectures share this format
(``llm_handover.perception.part_net_train`` trains them with torch and exports the parameters here):

* ``pointnet``: shared per-point MLP 12-64-128, global max-pooled 256 feature; a class head on the
  global feature (shape recognition) and a part head on [64, 128, 256 global, class one-hot] -> 128-64-3.
* ``edge``: the same with one static EdgeConv layer in front (k = 10 nearest neighbours in metric xyz; edge
  feature [x_i, x_j - x_i (coordinates and normal)] -> 32, max over the neighbours), so the per-point
  features see their neighbourhood (DGCNN, Wang et al. 2019, one layer, graph fixed).

Part slots are the catalogue order of the class (:data:`llm_handover.core.catalog.CLASS_PARTS`, at most 3);
unused slots of 2-part classes are masked. Batch normalisation is folded into the linear layers at export,
so the forward pass is matrix products, ReLU and a max. Parameters: ``data/part_net.npz`` (float32).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from llm_handover.core.catalog import CLASS_PARTS, CLASSES
from llm_handover.errors import InputError

log = logging.getLogger(__name__)

N_FEATURES = 12
MAX_PARTS = 3
COORD_SCALE_M = 0.1  # metric coordinates in decimetres
SUPPORT_PERCENTILE = 1.0  # the object's support height: this percentile of its points' heights above the plane
DEFAULT_WEIGHTS = Path(__file__).resolve().parent.parent / "data" / "part_net.npz"


# ------------------------------------------------------------------------------------------------ features
def support_height(points_cam: np.ndarray, table_normal_cam: np.ndarray, table_offset: float) -> float:
    """Height (m) of the object's support above the fitted table plane: the :data:`SUPPORT_PERCENTILE`
    percentile of its points' heights, never below 0. Computed on all of the object's points (not the
    network's sample) so that it does not move with the sample."""
    up = np.asarray(table_normal_cam, np.float64)
    up = up / np.linalg.norm(up)
    return max(float(np.percentile(np.asarray(points_cam, np.float64) @ up + float(table_offset), SUPPORT_PERCENTILE)), 0.0)


def canonical_frame(points_cam: np.ndarray, table_normal_cam: np.ndarray, table_offset: float,
                    support_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(R, origin)``: rows of R are the object's table-frame axes in the camera frame — x the dominant
    in-plane axis of the points (sign: positive third moment), y the in-plane normal (sign likewise), z the
    table normal (up) — and origin the points' in-plane centroid on the object's support: the fitted plane
    raised to the lowest points' height (their 1st percentile, never below the plane). A real object often
    stands on something above the plane the table fit found (a box, a tray: the real captures' objects
    start 7 cm above it), which made a mug look 16 cm tall. ``support_m``: that height, given (see
    :func:`support_height`; default: from these points)."""
    p = np.asarray(points_cam, np.float64)
    up = np.asarray(table_normal_cam, np.float64)
    up = up / np.linalg.norm(up)
    c = p.mean(0)
    if support_m is None:
        support_m = support_height(p, up, table_offset)
    c_on = c - (c @ up + float(table_offset) - support_m) * up
    q = p - c_on
    q_in = q - np.outer(q @ up, up)
    cov = q_in.T @ q_in
    _, v = np.linalg.eigh(cov)
    e1 = v[:, 2]
    e1 = e1 - (e1 @ up) * up
    e1 /= max(np.linalg.norm(e1), 1e-12)
    if np.mean((q_in @ e1) ** 3) < 0:
        e1 = -e1
    e2 = np.cross(up, e1)
    if np.mean((q_in @ e2) ** 3) < 0:
        e2 = -e2
    return np.stack([e1, e2, up]), c_on


def to_canonical(points_cam, normals_cam, table_normal_cam, table_offset, frame=None, support_m=None):
    """Points (metres), normals and the unit viewing direction (object toward camera) in the object's table
    frame (``frame`` = ``(R, origin)`` of :func:`canonical_frame`; default: the frame of these points, with
    the support height ``support_m``)."""
    Rm, o = frame if frame is not None else canonical_frame(points_cam, table_normal_cam, table_offset, support_m)
    P = (np.asarray(points_cam, np.float64) - o) @ Rm.T
    N = np.asarray(normals_cam, np.float64) @ Rm.T
    view = -(np.asarray(points_cam, np.float64).mean(0)) @ Rm.T
    view /= max(np.linalg.norm(view), 1e-12)
    return P, N, view


def half_extent(P: np.ndarray) -> np.ndarray:
    """The object's half extent in its table frame (x, y: largest |coordinate|; z: height), >= 1 mm."""
    return np.maximum(np.array([np.abs(P[:, 0]).max(), np.abs(P[:, 1]).max(), P[:, 2].max()]), 1e-3)


def features_from_canonical(P: np.ndarray, N: np.ndarray, view: np.ndarray, ext: np.ndarray | None = None) -> np.ndarray:
    """(n, 12) float32: xyz / 0.1 m, normal, viewing direction, xyz / the object's half extent (z / height);
    ``ext`` defaults to the half extent of ``P`` itself."""
    ext = half_extent(P) if ext is None else ext
    F = np.empty((len(P), N_FEATURES), np.float32)
    F[:, 0:3] = P / COORD_SCALE_M
    F[:, 3:6] = N
    F[:, 6:9] = view
    F[:, 9:12] = P / ext
    return F


def sample_indices(points_cam: np.ndarray, n: int, rng: np.random.Generator, voxel_m: float = 0.003) -> np.ndarray:
    """``n`` indices of the points: one per 3 mm voxel, a random subset of them (with repeats when fewer)."""
    from llm_handover.perception.cloud import voxel_downsample

    rep, _ = voxel_downsample(points_cam, voxel_m)
    if len(rep) >= n:
        return np.sort(rng.choice(rep, n, replace=False))
    return np.concatenate([rep, rng.choice(rep, n - len(rep), replace=True)])


def class_onehot(object_class: str) -> np.ndarray:
    v = np.zeros(len(CLASSES), np.float32)
    v[CLASSES.index(object_class)] = 1.0
    return v


def slot_mask(object_class: str) -> np.ndarray:
    """(3,) bool: the part slots the class uses."""
    m = np.zeros(MAX_PARTS, bool)
    m[: len(CLASS_PARTS[object_class])] = True
    return m


# ------------------------------------------------------------------------------------------------ network
@dataclass(frozen=True)
class PartNet:
    """Exported parameters (BN folded): ``layers`` name -> (W (out, in), b (out,)); ``config`` the
    architecture (``arch``, ``points``, ``k``) and the training recipe."""

    layers: dict[str, tuple[np.ndarray, np.ndarray]]
    config: dict

    @property
    def arch(self) -> str:
        return str(self.config["arch"])

    @property
    def n_points(self) -> int:
        return int(self.config["points"])

    def _mlp(self, x: np.ndarray, names: list[str], last_linear: bool = False) -> np.ndarray:
        for i, n in enumerate(names):
            W, b = self.layers[n]
            x = x @ W.T + b
            if not (last_linear and i == len(names) - 1):
                np.maximum(x, 0, out=x)
        return x

    def class_logits(self, F: np.ndarray) -> np.ndarray:
        """The shape head's (12,) class logits for one object's (n, 12) features, without the part head
        (what :func:`classify_object` needs; the same numbers as :meth:`forward`'s)."""
        _, _, _, cls_logits = self._trunk(F)
        return cls_logits

    def _trunk(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The per-point features f1, f2, the global feature and the class logits."""
        x = np.asarray(F, np.float32)
        if self.arch == "edge":
            from scipy.spatial import cKDTree

            k = int(self.config["k"])
            xyz = x[:, :3]
            _, nb = cKDTree(xyz).query(xyz, k=min(k, len(xyz)))
            nb = nb.reshape(len(xyz), -1)
            diff = x[nb, :6] - x[:, None, :6]
            e = np.concatenate([np.broadcast_to(x[:, None, :], (len(x), nb.shape[1], x.shape[1])), diff], axis=2)
            W, b = self.layers["edge"]
            h = e @ W.T + b
            np.maximum(h, 0, out=h)
            x = np.concatenate([x, h.max(axis=1)], axis=1)
        f1 = self._mlp(x, ["p1"])
        f2 = self._mlp(f1, ["p2"])
        g = self._mlp(f2, ["g"]).max(axis=0)
        cls_logits = self._mlp(g[None], ["c1", "c2"], last_linear=True)[0]
        return f1, f2, g, cls_logits

    def forward(self, F: np.ndarray, onehot: np.ndarray | None, F_dense: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(part_logits (n, 3), class_logits (12,))`` for one object's (n, 12) features; with
        ``onehot`` None the part head is conditioned on the predicted class. ``F_dense`` (m, 12) (pointnet
        only): the part head runs on these points instead, with the global feature of ``F``."""
        f1, f2, g, cls_logits = self._trunk(F)
        if onehot is None:
            onehot = np.zeros(len(CLASSES), np.float32)
            onehot[int(np.argmax(cls_logits))] = 1.0
        if F_dense is not None:
            if self.arch == "edge":
                raise InputError("dense part labels need the pointnet architecture (edge features depend on the sample)")
            f1 = self._mlp(np.asarray(F_dense, np.float32), ["p1"])
            f2 = self._mlp(f1, ["p2"])
        Wg, _ = self.layers["s1g"]  # the per-object half of the part head's first layer
        W1, b1 = self.layers["s1"]
        h = np.concatenate([f1, f2], axis=1) @ W1.T + (b1 + Wg @ np.concatenate([g, onehot]).astype(np.float32))
        np.maximum(h, 0, out=h)
        part_logits = self._mlp(h, ["s2", "s3"], last_linear=True)
        return part_logits, cls_logits

    def to_npz(self, path: str | Path) -> None:
        arrays = {}
        for n, (W, b) in self.layers.items():
            arrays[f"{n}.W"] = np.asarray(W, np.float32)
            arrays[f"{n}.b"] = np.asarray(b, np.float32)
        arrays["config"] = np.array(json.dumps(self.config))
        np.savez_compressed(path, **arrays)


def load_part_net(path: str | Path | None = None) -> PartNet:
    """Load exported parameters (default: the shipped ``data/part_net.npz``)."""
    p = Path(path) if path else DEFAULT_WEIGHTS
    if not p.is_file():
        raise InputError(f"part network parameters not found at {p}; train them with "
                         "`python3 scripts/train_part_segmenter.py` (docs/perception.md)")
    return _load_cached(str(p.resolve()), p.stat().st_mtime)


@lru_cache(maxsize=4)
def _load_cached(path: str, _mtime: float) -> PartNet:
    z = np.load(path, allow_pickle=False)
    cfg = json.loads(str(z["config"]))
    names = sorted({k.rsplit(".", 1)[0] for k in z.files if k != "config"})
    return PartNet({n: (z[f"{n}.W"], z[f"{n}.b"]) for n in names}, cfg)


# ------------------------------------------------------------------------------------------------ inference
@dataclass(frozen=True)
class PartPrediction:
    """Per input point: ``labels`` (slot index into the class's parts) and ``confidence`` (softmax max);
    ``class_probs`` (12,) from the shape head; ``sample`` the indices the network saw."""

    labels: np.ndarray
    confidence: np.ndarray
    class_probs: np.ndarray
    sample: np.ndarray


def _softmax(z: np.ndarray, axis: int = -1) -> np.ndarray:
    z = z - z.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def predict_parts(net: PartNet, points_cam: np.ndarray, normals_cam: np.ndarray, table_normal_cam: np.ndarray,
                  table_offset: float, object_class: str | None, seed: int = 0, dense: int = 0) -> PartPrediction:
    """Run the network on one object's points (camera frame); labels go to every point from its nearest
    labelled point. ``object_class`` None: the part head is conditioned on the predicted class.
    ``dense`` > 0 (pointnet): the part head labels up to that many 3 mm voxel points (the global feature
    still comes from the ``net.n_points`` sample), so part boundaries follow finer points."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points_cam, np.float64)
    nrm = np.asarray(normals_cam, np.float64)
    if len(pts) < 10:
        raise InputError(f"the learned part segmenter needs at least 10 object points, got {len(pts)}")
    rng = np.random.default_rng(seed)
    idx = sample_indices(pts, net.n_points, rng)
    frame = canonical_frame(pts[idx], table_normal_cam, table_offset, support_height(pts, table_normal_cam, table_offset))
    P, N, view = to_canonical(pts[idx], nrm[idx], table_normal_cam, table_offset, frame)
    ext = half_extent(P)
    F = features_from_canonical(P, N, view, ext)
    onehot = class_onehot(object_class) if object_class else None
    F_dense = None
    if dense > 0 and net.arch != "edge":
        from llm_handover.perception.cloud import voxel_downsample

        rep, _ = voxel_downsample(pts, 0.003)
        if len(rep) > dense:
            rep = np.sort(rng.choice(rep, dense, replace=False))
        idx = np.unique(np.concatenate([idx, rep]))
        Pd, Nd, _ = to_canonical(pts[idx], nrm[idx], table_normal_cam, table_offset, frame)
        F_dense = features_from_canonical(Pd, Nd, view, ext)
    logits, cls_logits = net.forward(F, onehot, F_dense)
    cls_probs = _softmax(cls_logits)
    cls_name = object_class or CLASSES[int(np.argmax(cls_probs))]
    logits = np.where(slot_mask(cls_name)[None, :], logits, -1e9)
    prob = _softmax(logits, axis=1)
    _, nn = cKDTree(pts[idx]).query(pts, k=1)
    lab = prob.argmax(1)[nn]
    conf = prob.max(1)[nn]
    return PartPrediction(lab.astype(np.int64), conf.astype(np.float32), cls_probs.astype(np.float32), idx)


def classify_object(points_cam: np.ndarray, normals_cam: np.ndarray, table_normal_cam: np.ndarray, table_offset: float,
                    net: PartNet | None = None, seed: int = 0) -> tuple[str, float, dict[str, float]]:
    """Shape recognition of one object cluster (camera frame, the supporting table plane with its normal
    toward the camera): ``(class, confidence, {class: probability})`` over the 12 catalogue classes."""
    net = net or load_part_net()
    pts = np.asarray(points_cam, np.float64)
    if len(pts) < 10:
        raise InputError(f"classify_object needs at least 10 points, got {len(pts)}")
    idx = sample_indices(pts, net.n_points, np.random.default_rng(seed))
    P, N, view = to_canonical(pts[idx], np.asarray(normals_cam)[idx], table_normal_cam, table_offset,
                              support_m=support_height(pts, table_normal_cam, table_offset))
    probs = _softmax(net.class_logits(features_from_canonical(P, N, view)))
    k = int(np.argmax(probs))
    return CLASSES[k], float(probs[k]), {c: float(p) for c, p in zip(CLASSES, probs)}


__all__ = ["DEFAULT_WEIGHTS", "PartNet", "PartPrediction", "canonical_frame", "classify_object",
           "features_from_canonical", "load_part_net", "predict_parts", "sample_indices", "support_height", "to_canonical"]
