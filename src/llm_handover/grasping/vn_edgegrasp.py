"""Grasp backend ``vn-edgegrasp``: VN-EdgeGrasp (Huang et al., ICRA 2023) with its published parameters.

Needs torch (CPU) -- ``pip install '.[edgegrasp]'`` -- and the authors' four ``state_dict`` files in a
local folder: ``checkpoint=DIR`` (the pipeline config's ``grasping.vn_edgegrasp.checkpoint``) or ``$LLM_HANDOVER_EDGEGRASP_DIR``,
holding ``checkpoints/{local_emd_model,global_emd_model,std,classifier_model}-ckpt-105.pt`` (or those
files directly). Nothing is downloaded. The network itself is :mod:`.vn_edgegrasp_net` (plain torch);
this module is the inference procedure of the authors' ``test_clutter_grasp.py`` around it.

Inference (upstream's numbers unless marked *ours*):

1. The object cloud is averaged into 4.5 mm voxels (with its normals; upstream estimates the normals
   itself with Open3D -- here they are the pipeline's, oriented toward the camera; the network's
   approach vectors do not depend on a normal's sign).
2. ``n_samples`` points by furthest point sampling (upstream 32, a random start; here the start is drawn
   from ``seed``). Each sampled point ``p_a`` (the *approach point*) gets a ball: the cloud points within
   5 cm (at most 1024).
3. Every ball member ``p_c`` (the *contact point*, normal ``n_c``) makes an edge. Its approach vector
   ``a = -normalize(normalize(n_c x r) x n_c)`` with ``r = p_c - p_a``: the direction from ``p_c`` back
   toward ``p_a`` orthogonal to ``n_c`` (it points *out* of the object, toward the hand); ``depth = -r . a``
   (how much deeper ``p_c`` lies than ``p_a``). Kept: ``a . up > -0.1`` (no approach from below the
   table), ``0.003 < |r| < 0.038``, ``0 < depth < 0.04``; at most 1500 at random (seeded).
4. The network scores each kept edge (a logit; ``score = sigmoid``).
5. Pose, upstream (``simulator/utility.py: orthognal_grasps``), in upstream's hand frame ``U`` (the hand
   body of its simulator, fingertips at ``z_U = 0.072``): ``z = -a``, ``y = n_c`` made orthogonal to ``z``,
   ``x = y x z``; origin ``p_a - (0.072 - 0.007 - depth) z``, i.e. the contact ``p_c`` sits 7 mm behind
   the fingertips and ``p_a`` lies on the hand's centre line.

Conversion to the project's gripper frame (docs/conventions.md: origin between the pads, +z approach,
+y closing, x = y x z). The axes are the same (z = approach toward the object, y = the closing line
along ``n_c``, x = y x z); only the origin moves. Our pads' centre lies ``PAD_HALF_LENGTH_M`` (9.4 mm)
behind the fingertips, so ``grasp2frame = U2frame @ translate(0, 0, 0.072 - 0.0094)`` and the grasp
centre is ``p_a + (depth - 0.0024) z``: the contact ``p_c`` is at ``z = +2.4 mm`` in the gripper frame,
inside the pad. :func:`grasp_from_edge` does exactly this and ``tests/grasping/test_vn_edgegrasp.py``
checks it. ``width`` = ``2 (|r . n_c| + 16 mm)`` (at most 0.08), upstream's own width option: the
contact lies ``|r . n_c|`` off the hand's centre line, and the jaws open 16 mm beyond it on both sides
(by default upstream executes fully open). The hand stays centred on ``p_a`` as upstream places it:
re-centring on the observed points between the pads would clamp the one visible side of a single-view
cloud. Then (*ours*, the checks the ``antipodal`` backend
applies, so both feed the selector alike) a candidate is dropped if any object or scene point lies
inside the hand at the pre-grasp opening (width + 2 x 10 mm) swept back along the approach by 10 cm,
or a hand corner comes within 3 mm of the table (upstream checks seven hand points against the table). Candidates with
``score < min_score`` (0.5, the classifier's decision boundary) are dropped; upstream's own threshold
test (``max_score.any() < 0.85``) compares a boolean and never fires. At most ``per_sample`` grasps per
sampled point and ``max_grasps`` in all, best score first.
"""

from __future__ import annotations

import functools
import importlib
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from llm_handover.core.config import check_known_options
from llm_handover.core.geometry import voxel_mean
from llm_handover.core.types import PANDA_MAX_WIDTH_M, Grasp, TablePlane
from llm_handover.errors import BackendUnavailableError, NoFeasibleGraspError
from llm_handover.grasping.gripper import PANDA, PandaHand, hand_collides, hand_min_height

log = logging.getLogger(__name__)

ENV_DIR = "LLM_HANDOVER_EDGEGRASP_DIR"
EPOCH = 105
#: upstream hand frame: fingertips at this z (``orthognal_grasps``: 0.072 - 0.007)
UPSTREAM_FINGERTIP_Z_M = 0.072
#: upstream: the contact point sits this far behind the fingertips
UPSTREAM_CONTACT_BACKOFF_M = 0.007
#: upstream hand frame -> project gripper frame: a shift along +z (fingertips at +pad half-length)
UPSTREAM_TO_GRASP_Z_M = UPSTREAM_FINGERTIP_Z_M - PANDA.pad_half_z
#: upstream's width option: 2 (|r . n_c| + this), at most 0.08
UPSTREAM_WIDTH_MARGIN_M = 0.016
INSTALL_HINT = "pip install '.[edgegrasp]' (torch, CPU build: add --extra-index-url https://download.pytorch.org/whl/cpu)"


@dataclass(frozen=True)
class VNEdgeGraspConfig:
    """Parameters of the ``vn-edgegrasp`` backend (metres)."""

    n_samples: int = 32
    voxel_m: float = 0.0045
    ball_radius_m: float = 0.05
    max_ball_points: int = 1024
    min_edge_m: float = 0.003
    max_edge_m: float = 0.038
    max_depth_m: float = 0.04
    min_up_dot: float = -0.1
    max_edges: int = 1500
    min_score: float = 0.5
    max_grasps: int = 64
    per_sample: int = 8
    pregrasp_margin_m: float = 0.01
    approach_distance_m: float = 0.10
    table_clearance_m: float = 0.003
    collision_voxel_m: float = 0.004
    threads: int = 1

    @classmethod
    def from_kwargs(cls, **cfg: Any) -> VNEdgeGraspConfig:
        check_known_options(cls, cfg, "vn-edgegrasp")
        return cls(**cfg)


# ------------------------------------------------------------------------------------------------ loading
def _torch():
    try:
        return importlib.import_module("torch")
    except ImportError as e:
        raise BackendUnavailableError(f"grasp backend 'vn-edgegrasp' needs torch ({e}); {INSTALL_HINT}") from None


def parameter_paths(folder: str | os.PathLike | None = None, epoch: int = EPOCH) -> dict[str, Path]:
    """The four parameter files under ``folder`` (or ``$LLM_HANDOVER_EDGEGRASP_DIR``), by stem."""
    from llm_handover.grasping.vn_edgegrasp_net import PARAMETER_FILES

    root = folder or os.environ.get(ENV_DIR)
    if not root:
        raise BackendUnavailableError(
            f"grasp backend 'vn-edgegrasp' needs the VN-EdgeGrasp parameters: set ${ENV_DIR} (or the config's "
            "grasping.vn_edgegrasp.checkpoint) to the folder holding checkpoints/*-ckpt-105.pt; nothing is downloaded")
    root = Path(root).expanduser()
    base = root / "checkpoints" if (root / "checkpoints").is_dir() else root
    paths = {stem: base / f"{stem}-ckpt-{epoch}.pt" for stem in PARAMETER_FILES}
    missing = [p.name for p in paths.values() if not p.is_file()]
    if missing:
        raise BackendUnavailableError(
            f"VN-EdgeGrasp parameters not found: {base} lacks {', '.join(missing)} (the release's four "
            f"*-ckpt-{epoch}.pt state_dicts); point ${ENV_DIR} at the folder that holds them")
    return paths


def check_available(folder: str | os.PathLike | None = None) -> None:
    """Raise :class:`BackendUnavailableError` now if torch or a parameter file is missing."""
    parameter_paths(folder)
    _torch()


def load_network(folder: str | os.PathLike | None = None, epoch: int = EPOCH):
    """The network with the published parameters loaded strictly (cached per folder and file times)."""
    paths = parameter_paths(folder, epoch)
    key = tuple((str(p.resolve()), p.stat().st_mtime_ns) for p in paths.values())
    return _load_cached(key)


@functools.lru_cache(maxsize=2)
def _load_cached(key: tuple):
    torch = _torch()
    from llm_handover.grasping.vn_edgegrasp_net import PARAMETER_FILES, VNEdgeGraspNet

    net = VNEdgeGraspNet()
    for (path, _), (stem, attr) in zip(key, PARAMETER_FILES.items()):
        module = getattr(net, attr)
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # noqa: BLE001 -- any unreadable file is the same user error
            raise BackendUnavailableError(f"{path}: not a readable torch state_dict ({type(e).__name__}: {e})") from None
        expected = module.state_dict()
        if not isinstance(state, dict):
            raise BackendUnavailableError(f"{path}: expected a state_dict (a dict of tensors), got {type(state).__name__}")
        missing = sorted(set(expected) - set(state))
        extra = sorted(set(state) - set(expected))
        if missing or extra:
            raise BackendUnavailableError(
                f"{path}: not the VN-EdgeGrasp {stem} parameters: missing {missing[:4]}, unexpected {extra[:4]}")
        for k, v in expected.items():
            if tuple(state[k].shape) != tuple(v.shape):
                raise BackendUnavailableError(
                    f"{path}: {k} has shape {tuple(state[k].shape)}, expected {tuple(v.shape)} ({stem})")
        module.load_state_dict(state, strict=True)
    net.eval()
    log.info("vn-edgegrasp: loaded %s", Path(key[0][0]).parent)
    return net


# ------------------------------------------------------------------------------------------------ geometry
def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def edge_approaches(rel: np.ndarray, n_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upstream's approach vector (pointing out of the object, toward the hand) and depth of edges
    ``rel = p_c - p_a`` with contact normals ``n_c`` (both (E, 3))."""
    x = _unit(np.cross(n_c, _unit(rel)))
    a = -_unit(np.cross(x, n_c))
    return a, -np.sum(rel * a, axis=1)


def upstream_pose(p_a: np.ndarray, a: np.ndarray, n_c: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(E, 4, 4) poses of upstream's hand frame (``orthognal_grasps``) for edges."""
    z = -_unit(a)
    x = _unit(np.cross(n_c, z))
    y = _unit(np.cross(z, x))
    T = np.zeros((len(z), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = p_a - (UPSTREAM_FINGERTIP_Z_M - UPSTREAM_CONTACT_BACKOFF_M - depth)[:, None] * z
    T[:, 3, 3] = 1.0
    return T


def grasp_from_upstream(U2frame: np.ndarray) -> np.ndarray:
    """Upstream hand frame -> the project's gripper frame (same axes; origin moved along +z)."""
    T = np.array(U2frame, dtype=float, copy=True)
    T[..., :3, 3] = T[..., :3, 3] + UPSTREAM_TO_GRASP_Z_M * T[..., :3, 2]
    return T


def grasp_from_edge(p_a: np.ndarray, p_c: np.ndarray, n_c: np.ndarray) -> tuple[np.ndarray, float]:
    """``(grasp2frame, depth)`` of one edge, in the project's gripper frame (before re-centring)."""
    a, d = edge_approaches((np.asarray(p_c, float) - p_a)[None], np.asarray(n_c, float)[None])
    return grasp_from_upstream(upstream_pose(np.asarray(p_a, float)[None], a, np.asarray(n_c, float)[None], d))[0], float(d[0])


# ------------------------------------------------------------------------------------------------ network input
@dataclass
class EdgeBatch:
    """What the network reads for one cloud: the balls and the candidate edges (numpy, in ``frame``)."""

    pos: np.ndarray  # (N, 3) downsampled cloud
    normals: np.ndarray  # (N, 3)
    sample: np.ndarray  # (B,) indices of the approach points
    ball: np.ndarray  # (M,) ball of each member
    member: np.ndarray  # (M,) cloud index of each member
    nbr: np.ndarray  # (M, k) member rows of each member's neighbours within its ball
    edges: np.ndarray  # (E,) member rows of the candidate edges
    approaches: np.ndarray  # (E, 3)
    depth: np.ndarray  # (E,)


def build_edges(pos: np.ndarray, normals: np.ndarray, sample: np.ndarray, up: np.ndarray,
                cfg: VNEdgeGraspConfig, rng: np.random.Generator) -> EdgeBatch:
    """Balls around ``pos[sample]``, the local kNN graphs and upstream's edge masks."""
    from llm_handover.grasping.vn_edgegrasp_net import LOCAL_K

    tree = cKDTree(pos)
    balls = tree.query_ball_point(pos[sample], r=cfg.ball_radius_m)
    ball, member, nbr = [], [], []
    start = 0
    for b, idx in enumerate(balls):
        idx = np.sort(np.asarray(idx, dtype=np.int64))[: cfg.max_ball_points]
        rel = pos[idx] - pos[sample[b]]
        k = min(LOCAL_K, len(idx))
        _, nn = cKDTree(rel).query(rel, k=k)
        nn = np.asarray(nn, dtype=np.int64).reshape(len(idx), k)
        if k < LOCAL_K:  # a tiny ball: repeat self (a repeated message leaves the max unchanged)
            nn = np.concatenate([nn, np.repeat(np.arange(len(idx))[:, None], LOCAL_K - k, axis=1)], axis=1)
        ball.append(np.full(len(idx), b))
        member.append(idx)
        nbr.append(nn + start)
        start += len(idx)
    ball, member, nbr = np.concatenate(ball), np.concatenate(member), np.concatenate(nbr)
    rel = pos[member] - pos[sample[ball]]
    n_c = normals[member]
    a, depth = edge_approaches(rel, n_c)
    length = np.linalg.norm(rel, axis=1)
    keep = ((a @ up) > cfg.min_up_dot) & (length > cfg.min_edge_m) & (length < cfg.max_edge_m) \
        & (depth > 0.0) & (depth < cfg.max_depth_m)
    edges = np.flatnonzero(keep)
    if len(edges) > cfg.max_edges:
        edges = np.sort(rng.choice(edges, cfg.max_edges, replace=False))
    return EdgeBatch(pos, normals, np.asarray(sample), ball, member, nbr, edges, a[edges], depth[edges])


def score_edges(net, batch: EdgeBatch, threads: int = 1, double: bool = False) -> np.ndarray:
    """Success probabilities of ``batch.edges`` (sigmoid of the network's logits). ``double``: run in
    float64 (a copy of the network; for tests: VN max pooling picks one of two nearly tied vectors
    differently under float32 rounding, so a rotated input can flip a few picks)."""
    torch = _torch()
    if len(batch.edges) == 0:
        return np.zeros(0)
    if double:
        import copy

        net = copy.deepcopy(net).double()
    f32 = functools.partial(torch.as_tensor, dtype=torch.float64 if double else torch.float32)
    i64 = functools.partial(torch.as_tensor, dtype=torch.int64)
    counts = np.bincount(batch.ball, minlength=len(batch.sample))
    L = int(counts.max())
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    offs = np.arange(L)[None, :]
    valid = offs < counts[:, None]
    rows = np.where(valid, starts[:, None] + offs, 0)
    rel = batch.pos[batch.member] - batch.pos[batch.sample[batch.ball]]
    old = torch.get_num_threads()
    torch.set_num_threads(max(1, int(threads)))
    try:
        with torch.inference_mode():
            logits = net(f32(rel), f32(batch.normals[batch.member]), i64(batch.ball), i64(batch.nbr),
                         i64(rows), torch.as_tensor(valid), i64(batch.edges), f32(batch.approaches))
    finally:
        torch.set_num_threads(old)
    return 1.0 / (1.0 + np.exp(-logits.double().numpy()))


def _up_vector(table: TablePlane | None, points: np.ndarray, frame: str) -> np.ndarray:
    if table is not None:
        return np.asarray(table.normal, float)
    if frame == "cam":  # no table: "up" = toward the camera, which looks down on the scene
        return -_unit(points.mean(axis=0))
    return np.array([0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------------------------ backend
def sample_vn_edgegrasp(points: np.ndarray, normals: np.ndarray, table: TablePlane | None = None,
                        scene_points: np.ndarray | None = None, seed: int = 0, frame: str = "cam",
                        checkpoint: str | os.PathLike | None = None, hand: PandaHand = PANDA,
                        **cfg: Any) -> tuple[list[Grasp], dict[str, Any]]:
    """VN-EdgeGrasp grasps on the object cloud ``points``/``normals`` (N, 3) in ``frame``, best first."""
    cfg.pop("viewpoint", None)  # an antipodal option (the completed cloud); the network needs none
    c = VNEdgeGraspConfig.from_kwargs(**cfg)
    t0, cpu0 = time.perf_counter(), time.process_time()
    net = load_network(checkpoint)
    t_load = time.perf_counter()
    rng = np.random.default_rng(seed)
    P, N = voxel_mean(np.asarray(points, float), c.voxel_m, np.asarray(normals, float))
    if len(P) < 16:
        raise NoFeasibleGraspError(f"vn-edgegrasp: {len(P)} points after the 4.5 mm voxels (need 16)",
                                   reason="too_few_points")
    from llm_handover.grasping.antipodal import farthest_point_indices

    sample = np.unique(farthest_point_indices(P, c.n_samples, start=int(rng.integers(len(P)))))
    up = _up_vector(table, P, frame)
    batch = build_edges(P, N, sample, up, c, rng)
    t_edges = time.perf_counter()
    probs = score_edges(net, batch, c.threads)
    t_net = time.perf_counter()
    stats: dict[str, Any] = {"n_points": len(P), "n_samples": len(sample), "n_edges": len(batch.member),
                             "n_candidate_edges": len(batch.edges),
                             "n_above_threshold": int((probs >= c.min_score).sum()),
                             "max_score": float(probs.max()) if len(probs) else None}
    if len(batch.edges) == 0:
        raise NoFeasibleGraspError("vn-edgegrasp: no edge fits the gripper (upstream's geometry masks)",
                                   reason="too_few_contact_points")
    p_a = P[batch.sample[batch.ball[batch.edges]]]
    n_c = N[batch.member[batch.edges]]
    T_all = grasp_from_upstream(upstream_pose(p_a, batch.approaches, n_c, batch.depth))
    obstacles = P if scene_points is None or len(scene_points) == 0 else np.concatenate(
        [P, voxel_mean(np.asarray(scene_points, float), c.collision_voxel_m)[0]])
    order = np.argsort(-probs, kind="stable")
    per_ball = np.zeros(len(batch.sample), int)
    grasps: list[Grasp] = []
    # upstream's width option: the contact lies |r . n_c| off the hand's centre line, plus 16 mm a side
    widths = np.clip(2.0 * (np.abs(np.sum((P[batch.member[batch.edges]] - p_a) * n_c, axis=1)) + UPSTREAM_WIDTH_MARGIN_M),
                     0.0, PANDA_MAX_WIDTH_M)
    rejected = {"low_score": int((probs < c.min_score).sum()), "collision": 0, "table": 0, "per_sample": 0}
    for j in order[probs[order] >= c.min_score]:
        b = batch.ball[batch.edges[j]]
        if per_ball[b] >= c.per_sample:
            rejected["per_sample"] += 1
            continue
        T, w = T_all[j], float(widths[j])
        pre_w = min(w + 2 * c.pregrasp_margin_m, hand.max_width)
        if table is not None and hand_min_height(T, pre_w, table, c.approach_distance_m, hand) < c.table_clearance_m:
            rejected["table"] += 1
            continue
        if hand_collides(T, pre_w, obstacles, c.approach_distance_m, hand) > 0:
            rejected["collision"] += 1
            continue
        grasps.append(Grasp(pose=T, width=float(min(w, PANDA_MAX_WIDTH_M)), score=float(probs[j]), frame=frame))
        per_ball[b] += 1
        if len(grasps) >= c.max_grasps:
            break
    stats.update(rejected=rejected, n_feasible=len(grasps), load_ms=round((t_load - t0) * 1e3, 1),
                 edges_ms=round((t_edges - t_load) * 1e3, 1), network_ms=round((t_net - t_edges) * 1e3, 1),
                 post_ms=round((time.perf_counter() - t_net) * 1e3, 1),
                 cpu_ms=round((time.process_time() - cpu0) * 1e3, 1))
    if not grasps:
        reason = "vn_edgegrasp_low_score" if stats["n_above_threshold"] == 0 else "all_in_collision"
        raise NoFeasibleGraspError(
            f"vn-edgegrasp: no grasp survived (best score {stats['max_score']:.2f}, {stats['n_above_threshold']} "
            f"edges >= {c.min_score}; rejected {rejected})", reason=reason)
    log.info("vn-edgegrasp: %d grasps from %d edges (%s)", len(grasps), len(batch.edges), rejected)
    return grasps, stats
