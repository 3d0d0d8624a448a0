"""Grounding the target: which object on the table the task's noun names.

:func:`locate_target` is the one call the pipeline makes. It segments every instance on the table
(:mod:`llm_handover.perception.instances`; with ``GroundingConfig.instance_merge = "learned"`` and more
than one instance, the learned region merge decides which segments are one object). The candidates are
every instance and every connected set of up to three touching instances; with one instance the
single-object segmenter's result is returned unchanged. Each candidate is scored by
:func:`classify_cloud` (``GroundingConfig.classifier``):

* the **named baseline** ``size-shape-trees``: an extra-trees classifier (scikit-learn, 300 trees,
  fitted once per process) over five size/shape features of the perceived cloud in the table frame
  (log length, log width, log height above the table, mean / top height, footprint fill), trained on
  perceived clouds of generated scenes -- the depth segmenter's on single-object scenes and the
  grounding candidates of cluttered ones, with a 13th class :data:`NONE_CLASS` for candidates that are
  not one object (``perception/class_priors.json``, rebuilt by ``benchmarks/fit_class_priors.py`` on
  seeds 1000 / 2000 / 3000, which no evaluation uses);
* ``part-net``: #19's learned shape head (:func:`llm_handover.perception.part_net.classify_object`);
* ``trees*part-net``: the normalised product of both;
* ``shape-net-trees`` (the default): extra trees on the five size/shape features and the shape head's 12
  posteriors, fitted on the candidates of the segmentations grounding scores (the learned merge at its
  default and finer thresholds) on training seeds (``perception/class_priors_net.json``,
  ``benchmarks/fit_class_priors.py --grounding-levels --net``): the trees learn where the head sees what
  no size feature does (a spraying bottle's trigger) and where it is sure of a piece of another object.
  A lone object on the table is still judged by the baseline and the head (``lone_object_check``).

For a class outside the 12 (``--object whisk``): no prior; among the single instances of
at least ``min_rel_area`` of the largest one's area (fragments are not objects), the one least like any
known class (score 1 - its best known-class posterior), reported as ``unknown-class``.

The target is the candidate with the highest posterior of the named class. Errors:
:class:`~llm_handover.errors.ObjectNotFoundError` when no candidate reaches ``min_posterior``;
:class:`~llm_handover.errors.AmbiguousTargetError` when the runner-up (a different object) reaches
``ambiguity_ratio`` of the best -- both name the candidates and say to point with ``--target-pixel``.
``target_pixel`` (row, col) picks the instance under it and skips the classification. A referring
phrase (:class:`~llm_handover.core.referring.ReferringPhrase`, read from the task: "the mug on the left")
chooses among the objects that look like the named class, by image side, camera distance, size or colour.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field, replace
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

from llm_handover.core.catalog import CLASSES, plausible_size_m
from llm_handover.core.flat_models import FlatForest, load_matching
from llm_handover.core.geometry import largest_extent_m
from llm_handover.core.referring import chromaticity, colour_distance, colour_share
from llm_handover.core.types import RGBDFrame, TablePlane
from llm_handover.errors import AmbiguousTargetError, ConfigError, InputError, ObjectNotFoundError

log = logging.getLogger(__name__)

FEATURE_NAMES = ("log_length", "log_width", "log_height", "height_profile", "footprint_fill",
                 "chroma_r", "chroma_g", "brightness")
BASELINE = "size-shape-trees"
LEARNED = "part-net"
PRODUCT = "trees*part-net"
#: extra trees on the baseline's size/shape features and the learned shape head's 12 class posteriors:
#: the trees learn when to trust the net (a spraying bottle's trigger, which no size feature sees) and
#: when not (a piece of another object the net is sure of)
NET_TREES = "shape-net-trees"
#: the learned shape head's posteriors as classifier features (the samples' last 12 columns)
NET_FEATURES = tuple(f"net_{c}" for c in CLASSES)
#: the baseline's label for a cloud that is not one object (two merged, a piece of one): its posterior is
#: not any class's, so the 12 posteriors sum to less than one
NONE_CLASS = "none"
#: the classifiers :func:`classify_cloud` offers (``GroundingConfig.classifier``)
CLASSIFIERS = (BASELINE, LEARNED, PRODUCT, NET_TREES)


@dataclass(frozen=True)
class GroundingConfig:
    min_posterior: float = 0.2  # below this, no candidate is the named object (an error, not a guess)
    ambiguity_ratio: float = 0.85  # a different object this close to the best -> ambiguous
    pick_radius_px: float = 12.0  # --target-pixel: nearest instance within this many pixels
    min_rel_area: float = 0.2  # a class outside the 12: candidates with >= this share of the largest's area
    classifier: str = NET_TREES  # one of CLASSIFIERS
    priors_path: str | None = None  # the trees' samples (JSON as class_priors.json); None: the packaged ones
    # a referring phrase ("the mug on the left") chooses among the objects whose posterior of the named
    # class reaches this share of the best's (and ``min_posterior``)
    referring_ratio: float = 0.5
    # the instance segmentation's step 2 (perception.instances.InstanceConfig.merge): "rules" or "learned"
    # (applied when the rules find more than one instance: a single object keeps its result and its time).
    # On the dev sets "learned" was right or correctly ambiguous in 57 / 50 of 60 scenes, "rules" 55 / 47
    # (seeds 8181 / 5100, docs/clutter.md), with fewer silent wrong choices
    instance_merge: str = "learned"
    merge_model: str | None = None  # the learned merge's samples (perception.instances.InstanceConfig.merge_model)
    # when no instance of the learned merge looks like the named (known) class, grounding looks again in
    # finer segmentations of the same frame: the learned merge stopped at each of these thresholds in turn
    # (a value above 1: the over-segmentation, nothing merged), the first that finds the object wins -- a
    # thin tool the merge joined to what it touches is found among the pieces. () : no second look
    finer_merge_thresholds: tuple[float, ...] = (0.8, 0.9, 0.97, 1.01)
    # ... where a piece is taken only if the named class is its most likely one with at least this posterior
    # (pieces of other objects look like many things)
    finer_min_posterior: float = 0.8
    # a candidate is the named object only if the named class is its most likely class (False: any
    # candidate whose posterior of it reaches ``min_posterior``). Asked for a class absent from the dev
    # tables' scenes, False took an object in 14.5 % of the requests, True in 7.2 %, for 2 of 90 present
    # targets fewer found (docs/clutter.md)
    named_top_class: bool = True
    # a candidate whose largest extent is outside the named class's size range (core.catalog.plausible_size_m,
    # the pipeline's size check) is not the object: a 3 cm piece is no toothbrush
    size_check: bool = True
    # one object on the table that neither classifier gives the named known class ``min_posterior``, and
    # no finer segmentation finds it: ObjectNotFoundError (False: the paper's assumption, the one object
    # is the one asked for). Both classifiers rejected the true class of 2 of 720 single-object scenes
    # (two spoons; HSR sets 2503-2617, docs/clutter.md)
    lone_object_check: bool = True

    def __post_init__(self) -> None:
        if self.classifier not in CLASSIFIERS:
            raise ConfigError(f"grounding classifier {self.classifier!r} is unknown; use one of {list(CLASSIFIERS)}")
        if self.instance_merge not in ("rules", "learned"):
            raise ConfigError(f"grounding instance_merge {self.instance_merge!r} is unknown; use 'rules' or 'learned'")
        if any(not 0.0 < t for t in self.finer_merge_thresholds):
            raise ConfigError(f"grounding finer_merge_thresholds must be positive, got {self.finer_merge_thresholds!r}")
        if not 0.0 <= self.finer_min_posterior <= 1.0:
            raise ConfigError(f"grounding finer_min_posterior must be in [0, 1], got {self.finer_min_posterior!r}")
        if not 0.0 < self.referring_ratio <= 1.0:
            raise ConfigError(f"grounding referring_ratio must be in (0, 1], got {self.referring_ratio!r}; e.g. 0.5")


@dataclass(frozen=True)
class Grounding:
    """How the target was chosen. ``method``: ``single-instance`` | ``classifier:<name>`` |
    ``unknown-class`` | ``target-pixel`` | ``referring:<name>`` (a referring phrase chose among several
    of the class); ``confidence``: the chosen candidate's posterior of the named class (1.0 for a single
    instance or a pointed pixel); ``margin``: to the next other object's posterior (with a referring
    phrase: the relative gap of the quantity it compares); ``candidates``: per candidate its instance
    ids, pixel area, features, top classes and the named class's posterior."""

    method: str
    object_name: str
    chosen: tuple[int, ...]
    confidence: float
    margin: float
    n_instances: int
    candidates: tuple[dict[str, Any], ...] = field(default_factory=tuple)
    reason: str = ""
    referring: dict[str, str] | None = None  # the task's referring phrase (ReferringPhrase.to_dict), if any

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "referring": self.referring, "object": self.object_name, "chosen_instances": list(self.chosen),
                "confidence": round(float(self.confidence), 4), "margin": round(float(self.margin), 4),
                "n_instances": self.n_instances, "reason": self.reason,
                "candidates": list(self.candidates)}


# ------------------------------------------------------------------------------------------------ features
def cloud_features(points_cam: np.ndarray, table: TablePlane, colors: np.ndarray | None = None) -> np.ndarray:
    """The :data:`FEATURE_NAMES` of an object cloud (camera frame) on ``table``: five of size and shape,
    three of colour from ``colors`` ((N, 3) in [0, 1]; median chromaticity r, g and median brightness;
    NaN without colours, which the classifier then ignores)."""
    P = np.asarray(points_cam, float)
    if len(P) < 10:
        raise InputError(f"an object cloud needs at least 10 points for its shape features, got {len(P)}")
    n = np.asarray(table.normal, float)
    h = table.signed_distance(P)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    uv = np.column_stack([P @ a, P @ b])
    uv -= uv.mean(axis=0)
    _, _, vt = np.linalg.svd(uv - uv.mean(0), full_matrices=False)
    q = uv @ vt.T
    lo, hi = np.percentile(q, [1, 99], axis=0)
    length, width = max(hi[0] - lo[0], 0.004), max(hi[1] - lo[1], 0.004)
    top = max(float(np.percentile(h, 98)), 0.002)
    profile = float(np.clip(np.mean(np.clip(h, 0, None)) / top, 0, 1))
    cell = 0.005
    ij = np.floor(q / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    n_occ = len(np.unique(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]))  # occupied 5 mm cells
    fill = float(np.clip(n_occ * cell * cell / (length * width), 0, 1.5))
    col = [np.nan, np.nan, np.nan]
    if colors is not None and len(colors) == len(P):
        col = [float(v) for v in np.median(chromaticity(colors), axis=0)]
    return np.array([np.log(length), np.log(width), np.log(top), profile, fill, *col])


#: the packaged samples of each trees classifier (``benchmarks/fit_class_priors.py``; ``--net`` for
#: :data:`NET_TREES`, whose file also holds the shape head's posteriors)
PRIORS_FILES = {BASELINE: "class_priors.json", NET_TREES: "class_priors_net.json"}


@lru_cache(maxsize=8)
def load_priors(path: str | None = None, kind: str = BASELINE) -> dict[str, Any]:
    """The fitted class priors of the trees classifier ``kind`` (its package file, :data:`PRIORS_FILES`,
    unless ``path``)."""
    if path is None:
        text = resources.files("llm_handover.perception").joinpath(PRIORS_FILES[kind]).read_text()
    else:
        from pathlib import Path

        text = Path(path).read_text()
    d = json.loads(text)
    d["samples"] = {c: np.asarray(v, float) for c, v in d["samples"].items()}
    d["scale"] = np.asarray(d["scale"], float)
    return d


#: the features the baseline classifies by (size and shape only: the colour features are recorded for
#: the report, but the generator's palettes would not carry over to real objects)
CLASSIFY_FEATURES = FEATURE_NAMES[:5]


#: the baseline's fitted trees, flattened (scripts/flatten_models.py), beside class_priors.json
PRIORS_FOREST_FILE = "class_priors_forest.npz"


def _columns(pri: dict[str, Any], kind: str) -> list[int]:
    """The samples' columns a classifier reads: the size/shape features, and for :data:`NET_TREES` also
    the shape head's posteriors (which the samples file must hold)."""
    names = list(pri.get("features", FEATURE_NAMES))
    cols = [names.index(f) for f in CLASSIFY_FEATURES]
    if kind == NET_TREES:
        missing = [f for f in NET_FEATURES if f not in names]
        if missing:
            raise ConfigError(f"the grounding samples hold no learned shape-head features ({missing[0]}, ...); "
                              f"{NET_TREES} needs samples from benchmarks/fit_class_priors.py --net")
        cols += [names.index(f) for f in NET_FEATURES]
    return cols


@lru_cache(maxsize=8)
def _trees(path: str | None = None, kind: str = BASELINE) -> Any:
    """The baseline's extra-trees classifier (or with ``kind`` :data:`NET_TREES` the one that also reads
    the shape head's posteriors), fitted once per process on the packaged samples (~0.5 s)."""
    from sklearn.ensemble import ExtraTreesClassifier

    pri = load_priors(path, kind)
    cols = _columns(pri, kind)
    X, y = [], []
    for c in sorted(pri["samples"]):
        S = pri["samples"][c]
        if len(S):
            X.append(S[:, cols])
            y += [c] * len(S)
    clf = ExtraTreesClassifier(n_estimators=300, random_state=0, n_jobs=1)
    clf.fit(np.vstack(X), np.array(y))
    return clf


#: the packaged flat forest of each trees classifier
FOREST_FILES = {BASELINE: PRIORS_FOREST_FILE, NET_TREES: "class_priors_net_forest.npz"}


@lru_cache(maxsize=8)
def _flat_trees(path: str | None = None, kind: str = BASELINE) -> FlatForest:
    """A trees classifier (``kind``: :data:`BASELINE` or :data:`NET_TREES`) as arrays: the packaged forest
    file when it was fitted on the packaged samples, else fitted now (``_trees``)."""
    if path is None:
        text = resources.files("llm_handover.perception").joinpath(PRIORS_FILES[kind]).read_text()
        hit = load_matching(FOREST_FILES[kind], text)
        if hit is not None:
            return hit[0]
    return FlatForest.from_sklearn(_trees(path, kind))


def preload(config: GroundingConfig | None = None) -> None:
    """Fit, once per process, the classifiers that grounding with ``config`` uses on a cluttered table:
    the baseline's trees and, with ``instance_merge = "learned"``, the region-merge classifier. Both are
    fitted at their first use (a few seconds with scikit-learn's import); a service calls this in its
    warm-up so that its first cluttered request does not pay it."""
    config = config or GroundingConfig()
    if config.classifier in (BASELINE, PRODUCT, NET_TREES):
        _flat_trees(config.priors_path)
    if config.classifier == NET_TREES:
        _flat_trees(config.priors_path, NET_TREES)
    if config.instance_merge == "learned":
        from llm_handover.perception.instances import PAIR_FEATURES, merge_probabilities

        merge_probabilities(np.zeros((1, len(PAIR_FEATURES))))


def _trees_posterior(f: np.ndarray, priors_path: str | None, net: dict[str, float] | None = None
                     ) -> dict[str, float]:
    """The baseline's posteriors from the features ``f``; with the shape head's ``net`` posteriors, those
    of :data:`NET_TREES`."""
    clf = _flat_trees(priors_path, BASELINE if net is None else NET_TREES)
    x = f[: len(CLASSIFY_FEATURES)]
    if net is not None:
        x = np.concatenate([x, [net[c] for c in CLASSES]])
    p = clf.predict_proba(x[None, :])[0]
    post = {c: 0.0 for c in CLASSES}
    post.update({str(c): float(v) for c, v in zip(clf.classes_, p) if str(c) != NONE_CLASS})
    return post  # the 12 sum to 1 minus the NONE_CLASS posterior (samples fitted with --none)


def _net_posterior(points_cam: np.ndarray, table: TablePlane) -> dict[str, float] | None:
    """#19's learned shape head on the cloud (normals as the pipeline estimates them); None when no
    parameters ship (the caller falls back to the baseline and says so)."""
    from llm_handover.perception.cloud import estimate_normals
    from llm_handover.perception.part_net import classify_object, load_part_net

    try:
        net = load_part_net()
    except InputError as e:
        log.warning("grounding: the learned shape head is unavailable (%s); using %s", e, BASELINE)
        return None
    P = np.asarray(points_cam, float)
    _, _, probs = classify_object(P, estimate_normals(P), table.normal, table.offset, net=net)
    return {c: float(probs.get(c, 0.0)) for c in CLASSES}


def classify_cloud(points_cam: np.ndarray, table: TablePlane, config: GroundingConfig = GroundingConfig(),
                   priors_path: str | None = None, colors: np.ndarray | None = None,
                   ) -> tuple[dict[str, float], np.ndarray, str]:
    """Class posteriors of an object cloud over the 12 classes, its features and the classifier's name,
    by ``config.classifier``: the named baseline :data:`BASELINE` (extra-trees on the size/shape
    features, module docstring), :data:`LEARNED` (#19's shape head,
    :func:`llm_handover.perception.part_net.classify_object`) or :data:`PRODUCT` (the normalised product
    of both posteriors, each floored at 1e-3 so that neither vetoes a class alone, times the baseline's
    share that is not :data:`NONE_CLASS`). The baseline's posteriors of the 12 sum to 1 minus its
    :data:`NONE_CLASS` posterior (a cloud that is not one object)."""
    f = cloud_features(points_cam, table, colors)
    priors_path = priors_path or config.priors_path
    if config.classifier == BASELINE:
        return _trees_posterior(f, priors_path), f, BASELINE
    net = _net_posterior(points_cam, table)
    if net is None:
        return _trees_posterior(f, priors_path), f, BASELINE
    if config.classifier == LEARNED:
        return net, f, LEARNED
    if config.classifier == NET_TREES:
        return _trees_posterior(f, priors_path, net), f, NET_TREES
    trees = _trees_posterior(f, priors_path)
    one = sum(trees.values())  # 1 - the baseline's "none" posterior: how much it looks like one object
    prod = {c: max(trees[c], 1e-3) * max(net[c], 1e-3) for c in CLASSES}
    z = sum(prod.values())
    return {c: one * v / z for c, v in prod.items()}, f, PRODUCT


# ------------------------------------------------------------------------------------------------ grounding
def _candidates(seg: Any, max_size: int = 3) -> list[tuple[int, ...]]:
    """Every instance, and every connected set of up to ``max_size`` instances that touch (adjacent in
    the image and within 2 cm in 3D): a tool the colour or depth edges cut into pieces."""
    from scipy import ndimage
    from scipy.spatial import cKDTree

    insts = list(seg.instances)
    grown = {i.id: ndimage.binary_dilation(i.mask.data, iterations=6) for i in insts}
    trees = {i.id: cKDTree(i.points_cam[:: max(len(i.points_cam) // 2000, 1)]) for i in insts}
    adj: dict[int, set[int]] = {i.id: set() for i in insts}
    for x in range(len(insts)):
        for y in range(x + 1, len(insts)):
            a, b = insts[x], insts[y]
            if not (grown[a.id] & b.mask.data).any():
                continue
            d = trees[a.id].query(b.points_cam[:: max(len(b.points_cam) // 1000, 1)], k=1)[0].min()
            if d <= 0.02:
                adj[a.id].add(b.id)
                adj[b.id].add(a.id)
    found: set[tuple[int, ...]] = {(i.id,) for i in insts}
    frontier = set(found)
    for _ in range(max_size - 1):
        nxt = set()
        for cand in frontier:
            for k in set().union(*(adj[c] for c in cand)) - set(cand):
                nxt.add(tuple(sorted((*cand, k))))
        found |= nxt
        frontier = nxt
    return sorted(found, key=lambda c: (len(c), c))


@dataclass
class _Cand:
    ids: tuple[int, ...]
    half: np.ndarray  # half-resolution mask (the segments)
    points: np.ndarray
    pixels: np.ndarray


def _instance_candidates(seg: Any, known: bool, config: GroundingConfig) -> list[_Cand]:
    by_id = {i.id: i for i in seg.instances}
    cands = _candidates(seg)
    if not known:
        # no shape prior: objects, not fragments -- single instances of at least ``min_rel_area`` of the
        # largest (the single-object segmenter's rule for its candidates)
        largest = max(i.area for i in seg.instances)
        cands = [c for c in cands if len(c) == 1 and by_id[c[0]].area >= config.min_rel_area * largest]
    out = []
    for cand in cands:
        half = np.logical_or.reduce([by_id[k].half_mask for k in cand])
        out.append(_Cand(tuple(cand), half, np.vstack([by_id[k].points_cam for k in cand]),
                         np.vstack([by_id[k].pixels for k in cand])))
    return out


def _measure(cand: _Cand, kind: str, value: str, colour_image: np.ndarray) -> float:
    """The candidate's quantity a referring phrase compares, signed so that the largest is the one meant:
    image column (right), camera distance (farther), bounding-box volume (bigger), share of pixels of a colour."""

    if kind == "side":
        q = float(cand.pixels[:, 1].mean())
    elif kind == "distance":
        q = float(np.median(np.linalg.norm(cand.points, axis=1)))
    elif kind == "size":
        P = cand.points - cand.points.mean(axis=0)
        _, _, vt = np.linalg.svd(P[:: max(len(P) // 3000, 1)], full_matrices=False)
        lo, hi = np.percentile(P @ vt.T, [2, 98], axis=0)
        q = float(np.prod(np.maximum(hi - lo, 0.004)))
    else:  # the share of its pixels of that colour; the median colour's closeness breaks ties
        rgb = colour_image[cand.pixels[:, 0], cand.pixels[:, 1]] / 255.0
        return colour_share(rgb, value) - 1e-3 * float(colour_distance(np.median(rgb, axis=0), value)[0])
    return -q if value in ("left", "nearer", "smaller") else q


def _resolve_referring(rows: list[dict], cands: list[_Cand], referring: Any, config: GroundingConfig,
                       colour_image: np.ndarray) -> tuple[dict, dict, float, str] | None:
    """Among the distinct objects that name the class (best first, no shared segments; posterior >=
    ``referring_ratio`` of the best and >= ``min_posterior``), the one the phrase picks, the runner-up
    by the phrase, the relative gap of the compared quantity (the margin) and how it chose; None when fewer than two such objects (the phrase has nothing to
    choose between)."""
    floor = max(config.min_posterior, config.referring_ratio * rows[0]["score"])
    chosen: list[dict] = []
    for r in rows:
        if r["score"] < floor:
            break
        h = cands[r["_k"]].half
        if all((h & cands[c["_k"]].half).sum() <= 0.2 * min(h.sum(), cands[c["_k"]].half.sum()) for c in chosen):
            chosen.append(r)
    if len(chosen) < 2:
        return None
    q = [_measure(cands[r["_k"]], referring.kind, referring.value, colour_image) for r in chosen]
    order = np.argsort(q)[::-1]
    best, rival = chosen[order[0]], chosen[order[1]]
    gap = (q[order[0]] - q[order[1]]) / max(abs(q[order[0]]), abs(q[order[1]]), 1e-9)
    how = (f"the {referring.text or referring.value} of {len(chosen)} objects that look like it "
           f"({referring.kind} {referring.value}; posteriors " + ", ".join(f"{r['score']:.2f}" for r in chosen) + ")")
    return best, rival, gap, how


def ground_target(seg: Any, frame: RGBDFrame, object_name: str, target_pixel: tuple[int, int] | None = None,
                  config: GroundingConfig = GroundingConfig(), referring: Any = None) -> Grounding:
    """Choose the candidate that ``object_name`` names among ``seg``'s instances of ``frame``. ``referring`` (a :class:`~llm_handover.core.referring.ReferringPhrase`: "the mug on the left")
    chooses among several objects that look like the named class."""
    n = len(seg.instances)
    if n == 0:
        raise ObjectNotFoundError(f"no object on the table to be the {object_name!r}")
    if target_pixel is not None:
        r, c = int(target_pixel[0]), int(target_pixel[1])
        inst = seg.at_pixel(r, c, config.pick_radius_px)
        if inst is None:
            raise ObjectNotFoundError(
                f"--target-pixel {c},{r} (u,v) is on no object: no instance within {config.pick_radius_px:.0f} px "
                f"of it among {n}; point at the {object_name} itself")
        return Grounding("target-pixel", object_name, (inst.id,), 1.0, 1.0, n,
                         reason=f"the instance under pixel u={c}, v={r} ({inst.area} px)")
    known = object_name in CLASSES
    if n == 1:
        return Grounding("single-instance", object_name, (seg.instances[0].id,), 1.0, 1.0, 1,
                         reason="the only object on the table")
    colour_image = np.asarray(frame.color, float)
    cands = _instance_candidates(seg, known, config)
    rows = []
    lo, hi, _ = plausible_size_m(object_name)
    for k, cand in enumerate(cands):
        if len(cand.points) < 10:
            continue
        px = cand.pixels
        post, f, clf = classify_cloud(cand.points, seg.table, config, colors=colour_image[px[:, 0], px[:, 1]] / 255.0)
        top = sorted(post.items(), key=lambda kv: -kv[1])[:3]
        score = post.get(object_name, 0.0) if known else 1.0 - top[0][1]
        eligible = not known or not config.named_top_class or score >= top[0][1]
        size = largest_extent_m(cand.points, max_points=4000)
        rows.append({"instances": list(cand.ids), "pixels": int(len(px)), "pixel_uv": _inner_pixel_uv(px),
                     "size_m": round(size, 4),
                     "plausible_size": bool(not known or not config.size_check or lo <= size <= hi),
                     "features": {k2: round(float(v), 3) for k2, v in zip(FEATURE_NAMES, f)},
                     "top_classes": [[c, round(p, 3)] for c, p in top], "score": round(float(score), 4),
                     "classifier": clf, "eligible": bool(eligible), "_k": k})
    if not rows:
        raise ObjectNotFoundError(f"no instance on the table has enough depth to be recognised as the {object_name!r}")
    # a candidate too small or too large to be the named class (the pipeline's size check) comes last
    rows.sort(key=lambda r: (not r["plausible_size"], -r["score"], -r["pixels"]))
    best = rows[0]
    # the runner-up that is a different object: no instance in common with the best
    rival = next((r for r in rows if r is not best and r["plausible_size"]
                  and not set(r["instances"]) & set(best["instances"])), None)
    referred = None if referring is None else _resolve_referring(rows, cands, referring, config, colour_image)
    if referred is not None:
        best, rival, referred_gap, referred_how = referred
    for r in rows:
        r.pop("_k")
    margin = best["score"] - (rival["score"] if rival else 0.0)
    method = f"classifier:{best['classifier']}" if known else "unknown-class"
    name = lambda r: "instance(s) " + "+".join(map(str, r["instances"]))
    desc = "; ".join(f"{name(r)}: {r['score']:.2f} "
                     f"(looks like {r['top_classes'][0][0]} {r['top_classes'][0][1]:.2f})" for r in rows[:4])
    if known and best["score"] < config.min_posterior:
        raise ObjectNotFoundError(
            f"no object on the table looks like a {object_name} (best posterior {best['score']:.2f} < "
            f"{config.min_posterior:.2f} among {n} instances: {desc}); is it in view? point at it with "
            "--target-pixel u,v")
    if known and not best["plausible_size"]:
        sizes = ", ".join(f"{r['size_m']:.3f} m" for r in rows[:4])
        raise ObjectNotFoundError(
            f"no object on the table has the size of a {object_name} ({lo:.2g}-{hi:.2g} m across; the "
            f"candidates: {sizes}); is it in view? point at it with --target-pixel u,v")
    if known and not best["eligible"]:
        raise ObjectNotFoundError(
            f"no object on the table looks more like a {object_name} than like another class (the best, "
            f"{name(best)}, has posterior {best['score']:.2f} but looks more like {best['top_classes'][0][0]} "
            f"{best['top_classes'][0][1]:.2f}; {n} instances: {desc}); is it in view? point at it with "
            "--target-pixel u,v")
    if referred is not None:
        return Grounding(f"referring:{best['classifier'] if known else 'unknown-class'}", object_name,
                         tuple(best["instances"]), float(best["score"]), float(referred_gap), n,
                         candidates=tuple(rows), reason=referred_how, referring=referring.to_dict())
    if rival is not None and rival["score"] >= config.ambiguity_ratio * best["score"]:
        raise AmbiguousTargetError(
            f"two objects are about equally likely to be the {object_name}: {name(best)} ({best['score']:.2f}) "
            f"and {name(rival)} ({rival['score']:.2f}); point at the one you mean with "
            "--target-pixel u,v", candidates=rows)
    how = (f"the {object_name} by its size and shape ({best['classifier']}: posterior {best['score']:.2f}, "
           f"next other object {0.0 if rival is None else rival['score']:.2f})" if known else
           f"{object_name!r} is not one of the 12 known classes: the object least like any of them "
           f"(unlike-known score {best['score']:.2f}, next {0.0 if rival is None else rival['score']:.2f})")
    return Grounding(method, object_name, tuple(best["instances"]), float(best["score"]), float(margin), n,
                     candidates=tuple(rows), reason=how, referring=None if referring is None else referring.to_dict())


def _covers(objseg: Any, inst: Any) -> bool:
    """At least half of the instance's pixels lie in the segmentation's mask."""
    return bool((objseg.mask.data & inst.mask.data).sum() >= 0.5 * max(inst.area, 1))


def locate_target(frame: RGBDFrame, object_name: str, backend: str = "depth", scene: Any = None,
                  target_pixel: tuple[int, int] | None = None, config: GroundingConfig = GroundingConfig(),
                  referring: Any = None, **seg_cfg: Any):
    """The pipeline's stage 2 on a table with any number of objects: ``(ObjectSegmentation, Grounding)``.

    Other backends than ``depth`` (``gt``, ``langsam``) segment the named object themselves and are
    returned as they are. With the depth backend and one instance (and no ``target_pixel``) the result
    is the single-object segmenter's, unchanged; else the grounded candidate's mask, with the other
    instances' points (4 mm voxels) added to ``scene_points_cam`` for the grasp collision checks."""
    from llm_handover.perception import object_segmentation as OS
    from llm_handover.perception.instances import segment_instances

    if backend != "depth":
        objseg = OS.segment_object(frame, object_name=object_name, backend=backend, scene=scene, **seg_cfg)
        return objseg, Grounding(f"segmenter:{backend}", object_name, (), 1.0, 1.0, 1,
                                 reason=f"the {backend} segmenter's mask of the named object")
    seg_impl = OS.make_object_segmenter("depth", **seg_cfg)
    seg = segment_instances(frame, segmenter=seg_impl, full_resolution=False)
    if config.instance_merge == "learned" and len(seg) > 1:  # several objects: the learned merge decides
        seg = segment_instances(frame, segmenter=seg_impl, full_resolution=False, clusters=seg.clusters,
                                merge="learned", merge_model=config.merge_model)
    single = len(seg) <= 1 and target_pixel is None
    if single:
        objseg = OS.segment_object(frame, object_name=object_name, backend="depth", scene=scene, **seg_cfg)
        g = Grounding("single-instance", object_name, tuple(i.id for i in seg.instances), 1.0, 1.0,
                      len(seg), reason="one object on the table: the single-object segmenter's choice")
        return _single_or_finer(frame, seg_impl, seg, objseg, g, config, referring)
    old = None if target_pixel is not None else OS.segment_object(frame, object_name=object_name, backend="depth",
                                                                    scene=scene, **seg_cfg)
    try:
        try:
            g = ground_target(seg, frame, object_name, target_pixel, config, referring=referring)
        except ObjectNotFoundError as e:
            finer = None if target_pixel is not None else _ground_finer(frame, seg_impl, seg, object_name, config,
                                                                         referring, e)
            if finer is None:
                raise
            seg, g = finer
            return _finish_grounded(frame, seg_impl, seg, g), g
    except (ObjectNotFoundError, AmbiguousTargetError) as e:
        # one object-sized instance (the rest fragments): the single-object segmenter's choice, unsure
        largest = max(i.area for i in seg.instances)
        sized = [i for i in seg.instances if i.area >= config.min_rel_area * largest]
        if old is None or len(sized) != 1 or not _covers(old, sized[0]) or isinstance(e, AmbiguousTargetError):
            raise
        second = _second_opinion(old, seg.table, object_name, config)
        if second is not None and second < config.min_posterior:
            raise ObjectNotFoundError(
                f"{e}; the only object-sized instance does not look like a {object_name} to the learned shape "
                f"head either (posterior {second:.2f} < {config.min_posterior:.2f}){_size_hint(old, object_name)}") from e
        log.info("grounding: %s; the only object-sized instance is taken", e)
        return old, Grounding("single-object-fallback", object_name, (sized[0].id,), 0.0, 0.0, len(seg),
                              reason=f"the only object-sized instance of {len(seg)} (the rest are fragments); "
                                     f"it does not look like a {object_name} to the classifier: {e}" + (
                                  "" if second is None else f"; the learned shape head gives it {second:.2f}"))
    if old is not None and g.method.startswith("classifier:"):
        kept = _keep_single_object(old, seg, g, object_name, config)
        if kept is not None:
            return old, kept
    if old is not None and g.method == "single-instance":  # the learned merge joined everything into one
        return _single_or_finer(frame, seg_impl, seg, old, g, config, referring)
    return _finish_grounded(frame, seg_impl, seg, g), g


def _single_or_finer(frame: RGBDFrame, seg_impl: Any, seg: Any, objseg: Any, g: Grounding, config: GroundingConfig,
                     referring: Any) -> tuple[Any, Grounding]:
    """One instance on the table: the single-object segmenter's ``objseg`` as it is, unless neither
    classifier (the baseline's trees, the learned shape head) gives it the named known class a posterior
    of ``min_posterior``. Then a finer segmentation (:func:`_ground_finer`) may find the object -- a
    toothbrush the depth steps did not part from the plier it lies against -- and otherwise, with
    ``config.lone_object_check``, :class:`ObjectNotFoundError`: the one object is not the one asked for."""
    name = g.object_name
    if name not in CLASSES or not len(seg) or len(objseg.points_cam) < 10:
        return objseg, g
    post, _, _ = classify_cloud(objseg.points_cam, seg.table, replace(config, classifier=BASELINE))
    second = _second_opinion(objseg, seg.table, name, replace(config, classifier=BASELINE))
    p = post.get(name, 0.0)
    if p >= config.min_posterior or second is None or second >= config.min_posterior:
        return objseg, g
    top = max(post, key=post.get)
    why = ObjectNotFoundError(
        f"the one object on the table does not look like a {name} (posterior {p:.2f}, learned shape head "
        f"{second:.2f}; it looks like a {top} {post[top]:.2f}){_size_hint(objseg, name)}; if it is the "
        f"{name}, point at it with --target-pixel u,v")
    finer = None
    if config.instance_merge == "learned" and config.finer_merge_thresholds:
        finer = _ground_finer(frame, seg_impl, seg, name, config, referring, why)
    if finer is not None:
        seg2, g2 = finer
        return _finish_grounded(frame, seg_impl, seg2, g2), g2
    if config.lone_object_check:
        raise why
    return objseg, g


def _ground_finer(frame: RGBDFrame, seg_impl: Any, seg: Any, object_name: str, config: GroundingConfig,
                  referring: Any, first: ObjectNotFoundError) -> tuple[Any, Grounding] | None:
    """Grounding again on finer segmentations of the frame (``config.finer_merge_thresholds``, coarse to
    fine) when the learned merge's instances hold no candidate of a known class: ``(segmentation,
    grounding)`` of the first level that finds it, None when none does. There a candidate must be the
    named class first and reach ``config.finer_min_posterior``. An ambiguity at a finer level is raised
    (two pieces that each look like the object)."""
    from llm_handover.perception.instances import segment_instances

    if object_name not in CLASSES or config.instance_merge != "learned" or not config.finer_merge_thresholds:
        return None
    n0 = len(seg)
    strict = replace(config, min_posterior=max(config.min_posterior, config.finer_min_posterior), named_top_class=True)
    for t in sorted(config.finer_merge_thresholds):
        finer = segment_instances(frame, segmenter=seg_impl, full_resolution=False, clusters=seg.clusters,
                                  merge="learned", merge_model=config.merge_model, merge_threshold=t)
        if len(finer) <= n0:
            continue
        n0 = len(finer)
        try:
            g = ground_target(finer, frame, object_name, None, strict, referring=referring)
        except ObjectNotFoundError:
            continue
        log.info("grounding: found in the segmentation merged to %.2f (%d instances)", t, len(finer))
        level = "the over-segmentation" if t > 1.0 else f"the learned merge stopped at {t:.2f}"
        return finer, replace(g, method=f"{g.method}+finer", reason=(
            f"{g.reason}; in {level} ({len(finer)} instances): at the default merge ({len(seg)} instances) "
            f"nothing looked like it ({first})"))
    return None


def _inner_pixel_uv(pixels: np.ndarray) -> list[int]:
    """A pixel of the candidate to point at it with (``target_pixel`` u, v): the one nearest its pixels'
    median -- on the object even when the object is bent or ring-shaped."""
    px = np.asarray(pixels)
    med = np.median(px, axis=0)
    r, c = px[int(np.argmin(((px - med) ** 2).sum(axis=1)))]
    return [int(c), int(r)]


def _size_hint(objseg: Any, object_name: str) -> str:
    """What a refusal adds when the object's size cannot be the named class (the pipeline's size check):
    another object, or depth in the wrong unit, inverted or garbled; "" when the size fits."""
    lo, hi, _ = plausible_size_m(object_name)
    size = largest_extent_m(objseg.points_cam, max_points=4000)
    if lo <= size <= hi:
        return ""
    return (f"; it is {size:.3g} m across, but a {object_name} is {lo:.2g}-{hi:.2g} m (size check): the scene "
            "shows another object, or the depth is in the wrong unit (depth_scale), inverted or garbled")


def _second_opinion(objseg: Any, table: TablePlane, object_name: str, config: GroundingConfig) -> float | None:
    """The learned shape head's posterior of the named (known) class on ``objseg``'s cloud, when the
    grounding classifier is the baseline or :data:`NET_TREES` (the single-object fallback's and the
    lone-object check's second opinion: the real pan_1 capture, a mug to the trees, is a pan to the net);
    None when it does not apply or no net ships."""
    if object_name not in CLASSES or config.classifier not in (BASELINE, NET_TREES) or len(objseg.points_cam) < 10:
        return None
    net = _net_posterior(objseg.points_cam, table)
    return None if net is None else float(net.get(object_name, 0.0))


def _keep_single_object(old: Any, seg: Any, g: Grounding, object_name: str, config: GroundingConfig) -> Grounding | None:
    """The single-object segmenter's choice (its cluster and the clusters near it) when it holds the
    chosen candidate and names the object about as well: a tool the depth steps cut stays whole."""
    inside = tuple(sorted(i.id for i in seg.instances if _covers(old, i)))
    if not inside or not set(g.chosen) <= set(inside):
        return None
    post, _, _ = classify_cloud(old.points_cam, seg.table, config)
    p_old = post.get(object_name, 0.0)
    if p_old < config.ambiguity_ratio * g.confidence:
        return None
    log.info("grounding: the single-object segmenter's choice (instances %s, posterior %.2f)", inside, p_old)
    return replace(g, method=f"{g.method}+single-object", chosen=inside, confidence=float(p_old),
                   reason=f"{g.reason}; the single-object segmenter's choice holds it and names the "
                          f"{object_name} as well (posterior {p_old:.2f})")


def _finish_grounded(frame: RGBDFrame, seg_impl: Any, seg: Any, g: Grounding):
    """The chosen candidate's full-resolution mask (other instances' pixels excluded) and its cloud, with
    the other instances' points (4 mm voxels) in ``scene_points_cam``."""
    from llm_handover.perception import object_segmentation as OS
    from llm_handover.perception.cloud import voxel_downsample

    cl = seg.clusters
    half = np.zeros_like(cl.labels, bool)
    for inst in seg.instances:
        if inst.id in g.chosen:
            half |= inst.half_mask
    mask = seg_impl.full_resolution(frame, cl, half)
    others = np.zeros(frame.shape, bool)
    for inst in seg.instances:
        if inst.id not in g.chosen:
            others |= inst.mask.data
    mask &= ~others
    objseg = OS._finish(frame, mask, seg.table, "depth", g.reason, seg_impl.cfg, n_candidates=len(seg), cloud=cl.cloud)
    pts = [inst.points_cam for inst in seg.instances if inst.id not in g.chosen]
    if pts:
        P = np.vstack(pts)
        rep, _ = voxel_downsample(P, 0.004)
        objseg = replace(objseg, scene_points_cam=np.vstack([objseg.scene_points_cam, P[rep]]))
    log.info("grounding: %s", g.reason)
    return objseg

__all__ = ["BASELINE", "CLASSIFIERS", "FEATURE_NAMES", "LEARNED", "NET_FEATURES", "NET_TREES", "NONE_CLASS", "PRODUCT", "Grounding", "GroundingConfig", "classify_cloud", "cloud_features",
           "ground_target", "load_priors", "locate_target"]
