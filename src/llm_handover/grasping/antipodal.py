"""The embedded grasp generator: antipodal sampling on an object point cloud with normals.

Algorithm (GPD-style, vectorised over every candidate):

1. Voxel-downsample the object cloud (``voxel_m``) and orient the normals toward the viewpoint.
2. Pick ``n_samples`` seed points by furthest point sampling (coverage of every part). Each seed gets a
   local frame: its smoothed normal ``n`` and the dominant direction ``e`` of its neighbourhood (PCA).
3. Candidate hands per seed: approach ``a = -n`` tilted about ``e`` by ``tilts_deg``, along the camera's
   view ray (both sides of the object are visible across it) and straight down; closing axis
   across ``e`` rolled about ``a`` by ``rolls_deg``; grasp centre ``depths_m`` beyond the seed along ``a``.
4. Contacts: object points in the pad slab (|x| <= pad half-width, |z| <= pad half-length) within the
   maximum opening. Their extent along y is the contact width; the centre is shifted along y to the
   middle of the contacts. Rejected: fewer than ``min_contact_points``, width > 0.08 - margin, (one
   view, ``viewpoint`` given) a side whose contacts face *away* from its pad (the mean of their
   normals' component toward the pad below ``min_facing``: the one visible face of the object spans
   both sides, the real contact is on the unseen back; not applied to walls thinner than two contact
   bands, whose two sides are the same points), (one view) a side whose probes just beyond its contacts
   lie hidden behind the observed surface while its contacts do not face its pad (the unseen back runs
   on past them: checked for the candidates sent to step 6), and (optional, off by default: a single view sees one side only obliquely) two contact
   sides whose mean normals are less than ``min_opposition_deg`` apart.
5. Quality in [0, 1]: antipodality (mean normal component toward its pad, clipped at 0, of the contact
   points on each side; |n . y| on a thin wall or a complete surface), friction-cone fraction (that component >=
   cos(atan(mu))), contact depth (extent of the contacts along z over the pad length):
   ``0.45 * antipodal + 0.35 * friction + 0.20 * depth``.
6. Collisions, for the best ``max_checked`` candidates: no object or scene point inside the fingers or
   the palm at the pre-grasp opening (width + 2 * pregrasp_margin, <= 0.08), swept back along the
   approach by ``approach_distance_m``, nor inside the fingers' closing sweep from that opening in to
   the contacts (``contact_tolerance_m`` outside them); every hand corner at the grasp and pre-grasp poses at least
   ``table_clearance_m`` above the table plane.
7. One grasp per (seed, orientation) -- its best collision-free depth; every seed's best grasps are kept
   first (so small parts keep candidates), up to ``max_grasps``, sorted by score.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from llm_handover.core.config import check_known_options
from llm_handover.core.geometry import farthest_point_sampling as farthest_point_indices  # noqa: F401 (re-exported)
from llm_handover.core.geometry import voxel_mean as voxel_downsample  # noqa: F401 (re-exported)
from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import ConfigError, InputError, NoFeasibleGraspError
from llm_handover.grasping.gripper import PANDA, PandaHand, box_corners

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AntipodalConfig:
    """Parameters of the antipodal sampler (metres, degrees)."""

    n_samples: int = 64
    voxel_m: float = 0.004
    collision_voxel_m: float = 0.005
    neighbourhood: int = 128  # points per seed considered for contacts
    frame_radius_m: float = 0.015  # local PCA radius
    tilts_deg: tuple[float, ...] = (0.0, -35.0, 35.0)
    axial_tilts_deg: tuple[float, ...] = ()  # tilts of -n about n x e (toward the part's ends)
    view_approach: bool = True  # also approach along the camera's view ray
    top_approach: bool = True  # also approach straight down onto the table
    rolls_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0)
    depths_m: tuple[float, ...] = (0.0, 0.008, 0.016, 0.026)
    friction_mu: float = 0.5
    min_opposition_deg: float = 0.0  # angle between the two contact sides' mean normals (0: off)
    # each side's contacts must not face away from their pad: the mean of their normals' component
    # toward it >= this (-1: off; sides closer than two contact bands -- a thin wall -- are exempt).
    # -0.5: the side's visible face turned on average > 120 deg from the pad (issue 7: a bottle's
    # shoulder and a spray bottle's side at -0.57; -0.3 also removed a spray bottle at -0.32 but cost
    # 3 of 180 end-to-end cases of `eval grasps`, docs/grasping.md)
    min_facing: float = -0.5
    # one view: a side whose contacts are the near surface running on into space hidden behind it (the
    # object's unseen back continues past the observed contacts: the true width is larger and the pad
    # lands inside the object) -- at least ``max_hidden_share`` of its probe points just beyond the
    # contacts hidden behind the observed surface while its contacts face their pad by less than
    # ``hidden_facing_max``; a side whose observed surface turns toward its pad (the far edge of a lying
    # handle) is a seen edge. 1.0: off. Issue 7: spray bottles pinched 13-21 mm on a 56-64 mm body.
    max_hidden_share: float = 0.6
    hidden_facing_max: float = 0.3
    hidden_probe_m: tuple[float, ...] = (0.004, 0.008)  # probe offsets beyond the contacts along y
    hidden_tolerance_m: float = 0.004  # a probe is hidden when the observed surface is this much nearer
    contact_band_m: float = 0.004
    min_contact_points: int = 3
    min_width_m: float = 0.003
    width_margin_m: float = 0.004  # contact width must be <= max_width - margin
    pregrasp_margin_m: float = 0.01  # jaw clearance on each side while approaching
    contact_tolerance_m: float = 0.002  # points this close outside the contacts are the contacts
    collision_margin_m: float = 0.003  # hand boxes grown by this for the voxel-downsampled check
    approach_distance_m: float = 0.10
    table_clearance_m: float = 0.003
    table_points_band_m: float = 0.008  # scene points this close to the table plane are the table
    max_collision_points: int = 0
    max_checked: int = 768
    check_batch: int = 128
    max_grasps: int = 64
    max_points: int = 2000  # object cloud cap (voxel size grows to meet it)
    max_collision_cloud: int = 1200
    viewpoint: tuple[float, float, float] | None = (0.0, 0.0, 0.0)
    # seeds only on the object points within ``seed_radius_m`` of these (K, 3) points (None: anywhere):
    # a planner re-sampling where it needs grasps (grasping.clutter); contacts and collisions still use
    # the whole cloud
    seed_points: Any = None
    seed_radius_m: float = 0.006

    @classmethod
    def from_kwargs(cls, **cfg: Any) -> "AntipodalConfig":
        check_known_options(cls, cfg, "antipodal grasp")
        for k in ("tilts_deg", "axial_tilts_deg", "rolls_deg", "depths_m"):
            if k in cfg:
                cfg[k] = tuple(float(v) for v in cfg[k])
        c = cls(**cfg)
        if c.n_samples < 1:
            raise ConfigError(f"n_samples must be >= 1, got {c.n_samples}")
        if c.voxel_m <= 0 or c.collision_voxel_m <= 0:
            raise ConfigError("voxel sizes must be positive metres")
        return c


@dataclass
class _Stats:
    n_points: int = 0
    n_seeds: int = 0
    n_candidates: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    n_collision_checked: int = 0
    n_feasible: int = 0
    time_ms: float = 0.0
    stage_ms: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "n_points": self.n_points,
            "n_seeds": self.n_seeds,
            "n_candidates": self.n_candidates,
            "rejected": dict(self.rejected),
            "n_collision_checked": self.n_collision_checked,
            "n_feasible": self.n_feasible,
            "time_ms": round(self.time_ms, 2),
            "stage_ms": dict(self.stage_ms),
        }


# ------------------------------------------------------------------------------------------------ helpers
def _downsample_to(points: np.ndarray, voxel: float, max_points: int, normals: np.ndarray | None = None):
    """Voxel-downsample, growing the voxel until at most ``max_points`` remain."""
    P, N = voxel_downsample(points, voxel, normals)
    for _ in range(4):
        if len(P) <= max_points:
            break
        voxel *= float(np.sqrt(len(P) / max_points)) * 1.05
        P, N = voxel_downsample(points, voxel, normals)
    return P, N


def _rodrigues(axes: np.ndarray, vecs: np.ndarray, angle) -> np.ndarray:
    """Rotate (..., 3) ``vecs`` about unit (..., 3) ``axes`` by ``angle`` (scalar or (...,) array)."""
    angle = np.asarray(angle, float)
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    dot = np.sum(axes * vecs, axis=-1, keepdims=True)
    return vecs * c + np.cross(axes, vecs) * s + axes * dot * (1.0 - c)


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


# ------------------------------------------------------------------------------------------------ sampler
class _Laps:
    """Wall time per phase of one sampling run (``stats["stage_ms"]``)."""

    def __init__(self) -> None:
        self.t0 = self.t_last = time.perf_counter()
        self.ms: dict[str, float] = {}

    def __call__(self, name: str) -> None:
        t = time.perf_counter()
        self.ms[name] = round((t - self.t_last) * 1e3, 2)
        self.t_last = t

    def total_ms(self) -> float:
        return (time.perf_counter() - self.t0) * 1e3


def sample_antipodal(
    points: np.ndarray,
    normals: np.ndarray,
    table: TablePlane | None = None,
    scene_points: np.ndarray | None = None,
    seed: int = 0,
    frame: str = "cam",
    hand: PandaHand = PANDA,
    config: AntipodalConfig | None = None,
) -> tuple[list[Grasp], dict[str, Any]]:
    """Antipodal grasps on ``points`` (N, 3) with ``normals`` (N, 3), both in ``frame``.

    Seeds by farthest-point sampling; per seed a set of hand orientations and depths (:func:`_seed_frames`);
    per candidate the contacts inside the pads and a quality score (:func:`_contact_quality`); the best
    candidates, stratified by seed, through the hidden-back, collision and table checks
    (:func:`_feasible`); one grasp per seed and orientation (:func:`_one_per_frame`).
    Returns ``(grasps sorted by score, stats)``; raises :class:`NoFeasibleGraspError` when none survive.
    """
    cfg = config or AntipodalConfig()
    st = _Stats()
    rng = np.random.default_rng(seed)
    lap = _Laps()

    P, Nrm = _downsample_to(points, cfg.voxel_m, cfg.max_points, normals)
    if cfg.viewpoint is not None:
        flip = np.sum(Nrm * (np.asarray(cfg.viewpoint) - P), axis=1) < 0
        Nrm[flip] *= -1
    st.n_points = len(P)
    if len(P) < cfg.min_contact_points:
        raise NoFeasibleGraspError(
            f"the object cloud has only {len(P)} points after {cfg.voxel_m} m voxels; need a denser cloud",
            reason="too_few_points",
        )
    tree = cKDTree(P)
    lap("prep")
    ps, R = _seed_frames(P, Nrm, tree, rng, seed, table, cfg, st)
    lap("frames")
    q = _contact_quality(P, Nrm, tree, ps, R, table, cfg, hand, st, lap)
    lap("quality")
    order = _check_order(q.score, cfg, st, lap.t0)
    si, oi, di = np.unravel_index(order, q.score.shape)
    Rc = R[si, oi]  # (M, 3, 3)
    yshift = 0.5 * (q.ymin + q.ymax)[si, oi, di]
    centers = ps[si] + np.matmul(Rc, np.stack([np.zeros_like(yshift), yshift, q.dep[si, oi, di]], 1)[..., None])[..., 0]
    widths = q.width[si, oi, di]
    lap("order")
    ok = _feasible(P, points, scene_points, table, q, si, oi, di, Rc, centers, widths, cfg, hand, st)
    lap("collision")
    keep = np.flatnonzero(ok)
    keep = keep[np.argsort(-q.score.ravel()[order[keep]], kind="stable")]
    if len(keep) == 0:
        st.time_ms = lap.total_ms()
        reason = "table" if st.rejected.get("table", 0) > st.rejected["collision"] else "collision"
        raise NoFeasibleGraspError(
            f"every one of the {st.n_collision_checked} best contact pairs collides (hand vs object/scene: "
            f"{st.rejected['collision']}, hand vs table: {st.rejected.get('table', 0)})",
            reason=reason,
        )
    grasps: list[Grasp] = []
    for j in _one_per_frame(keep, si, oi, q.score.ravel()[order], cfg.max_grasps):
        T = np.eye(4)
        T[:3, :3] = Rc[j]
        T[:3, 3] = centers[j]
        grasps.append(Grasp(pose=T, width=float(widths[j]), score=float(q.score.ravel()[order[j]]), frame=frame))
    st.n_feasible = len(grasps)
    st.time_ms = lap.total_ms()
    st.stage_ms = lap.ms
    log.debug("antipodal: %s", st.as_dict())
    return grasps, st.as_dict()


def _seed_frames(P: np.ndarray, Nrm: np.ndarray, tree: cKDTree, rng: np.random.Generator, seed: int,
                 table: TablePlane | None, cfg: AntipodalConfig, st: _Stats) -> tuple[np.ndarray, np.ndarray]:
    """The seed points ``ps`` (S, 3) -- FPS from a random start (the seed varies the sample) -- and the hand
    orientations to try at each, ``R`` (S, O, 3, 3) with columns x, y, z (approach)."""
    region = _seed_region(P, cfg)
    if region is None:
        S = min(cfg.n_samples, len(P))
        seeds = farthest_point_indices(P, S, start=int(rng.integers(len(P))))
    else:
        S = min(cfg.n_samples, len(region))
        seeds = region[farthest_point_indices(P[region], S, start=int(rng.integers(len(region))))]
    st.n_seeds = S
    ps = P[seeds]
    kf = min(16, len(P))
    _, nb = tree.query(ps, k=kf, distance_upper_bound=cfg.frame_radius_m)
    nb = np.atleast_2d(nb)
    valid_nb = nb < len(P)
    nb_safe = np.where(valid_nb, nb, seeds[:, None])
    nbp = P[nb_safe]  # (S, kf, 3)
    w = valid_nb[..., None].astype(float)
    mu = (nbp * w).sum(1) / np.maximum(w.sum(1), 1)
    cen = (nbp - mu[:, None]) * w
    cov = np.einsum("ski,skj->sij", cen, cen)
    _, evecs = np.linalg.eigh(cov)
    e_major = evecs[:, :, 2]
    n_seed = _normalize((Nrm[nb_safe] * w).sum(1))
    # dominant direction orthogonal to the normal (fallback: any perpendicular)
    e = e_major - np.sum(e_major * n_seed, 1, keepdims=True) * n_seed
    small = np.linalg.norm(e, axis=1) < 1e-6
    if small.any():
        alt = np.cross(n_seed[small], [1.0, 0.0, 0.0])
        alt2 = np.cross(n_seed[small], [0.0, 1.0, 0.0])
        e[small] = np.where(np.linalg.norm(alt, axis=1, keepdims=True) > 1e-3, alt, alt2)
    e = _normalize(e)
    # a small random roll offset per seed so regeneration with a new seed explores new orientations
    roll0 = rng.uniform(-np.pi / 8, np.pi / 8, size=S) if seed else np.zeros(S)

    # Approaches: -normal tilted about the local dominant direction; the camera's view ray (a single
    # view sees both sides of the object across it); straight down onto the table.
    approaches = [_rodrigues(e, -n_seed, t) for t in np.radians(cfg.tilts_deg)]
    if cfg.axial_tilts_deg:  # leaning along the dominant direction: reaches the ends of long parts
        b = _normalize(np.cross(n_seed, e))
        approaches += [_rodrigues(b, -n_seed, t) for t in np.radians(cfg.axial_tilts_deg)]
    if cfg.viewpoint is not None and cfg.view_approach:
        approaches.append(_normalize(ps - np.asarray(cfg.viewpoint, float)))
    if table is not None and cfg.top_approach:
        approaches.append(np.broadcast_to(-table.normal, ps.shape).copy())
    Rs = []
    for a in approaches:
        ep = e - np.sum(e * a, 1, keepdims=True) * a
        bad = np.linalg.norm(ep, axis=1) < 1e-3
        if bad.any():
            ep[bad] = np.cross(a[bad], np.where(np.abs(a[bad, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        y0 = _normalize(np.cross(a, _normalize(ep)))
        for roll in np.radians(cfg.rolls_deg):
            y = _normalize(_rodrigues(a, y0, roll + roll0))
            x = np.cross(y, a)
            Rs.append(np.stack([x, y, a], axis=-1))
    return ps, np.stack(Rs, axis=1)


def _seed_region(P: np.ndarray, cfg: AntipodalConfig) -> np.ndarray | None:
    """Rows of ``P`` the seeds may be drawn from (``cfg.seed_points``; None: every row, also when no row
    lies near them)."""
    if cfg.seed_points is None:
        return None
    Q = np.asarray(cfg.seed_points, float).reshape(-1, 3)
    if not len(Q):
        return None
    d, _ = cKDTree(Q).query(P, distance_upper_bound=cfg.seed_radius_m)
    rows = np.flatnonzero(np.isfinite(d))
    return rows if len(rows) else None


@dataclass(frozen=True)
class _Slab:
    """Per (seed S, orientation O, depth D) candidate: the points inside the pads' slab (padded to Kx)."""

    dep: np.ndarray  # (S, O, D) approach depth, table-limited
    zl: np.ndarray  # (S, O, D, Kx) point z relative to the pads
    yl: np.ndarray  # (S, O, D, Kx) point y (closing axis)
    wide: np.ndarray  # (S, O, D, Kx) inside the grown pad footprint
    slab: np.ndarray  # (S, O, D, Kx) inside the true pads
    nloc: list[np.ndarray]  # normal . (x, y, z) per point (S, O, Kx), only with min_opposition_deg
    nloc_y: np.ndarray  # (S, O, Kx) normal . closing axis


def _slab(P: np.ndarray, Nrm: np.ndarray, tree: cKDTree, ps: np.ndarray, R: np.ndarray, table: TablePlane | None,
          cfg: AntipodalConfig, hand: PandaHand) -> _Slab:
    """The object points near each seed in each candidate's gripper frame, kept where the pads can reach."""
    S, O, D = len(ps), R.shape[1], len(cfg.depths_m)
    K = min(cfg.neighbourhood, len(P))
    reach = 0.5 * hand.max_width + max(cfg.depths_m) + hand.pad_half_z + 0.01
    dist, nbk = tree.query(ps, k=K, distance_upper_bound=reach)
    dist, nbk = np.atleast_2d(dist), np.atleast_2d(nbk)
    in_nb = nbk < len(P)
    nbk_safe = np.where(in_nb, nbk, 0)
    rel = (P[nbk_safe] - ps[:, None, :]).astype(np.float32)  # (S, K, 3)
    nrel = Nrm[nbk_safe].astype(np.float32)
    Rf = R.astype(np.float32)

    def _dot(v, j):  # (S, K, 3) . column j of R -> (S, O, K), as 3 broadcast multiply-adds
        return (v[:, None, :, 0] * Rf[:, :, None, 0, j] + v[:, None, :, 1] * Rf[:, :, None, 1, j]
                + v[:, None, :, 2] * Rf[:, :, None, 2, j])

    lx, ly, lz = _dot(rel, 0), _dot(rel, 1), _dot(rel, 2)
    opposition = cfg.min_opposition_deg > 0
    nloc_y = _dot(nrel, 1)  # (S, O, K): normal . closing axis
    nloc_x, nloc_z = (_dot(nrel, 0), _dot(nrel, 2)) if opposition else (None, None)
    depths = np.asarray(cfg.depths_m)
    dep = np.broadcast_to(depths[None, None, :], (S, O, D)).copy()
    if table is not None:
        # table-limited depth: the lowest hand corner (jaws fully open) must stay clearance above the
        # table, so on a flat object the pads take its top instead of hitting the table
        corners = hand_corners(hand, np.array([hand.max_width]))[0]  # (C, 3)
        low = (np.matmul(R, corners.T) * table.normal[None, None, :, None]).sum(2).min(-1)  # (S, O)
        na = R[..., 2] @ table.normal  # (S, O)
        h_seed = table.signed_distance(ps)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            d_tab = np.where(na < -1e-3, (h_seed + low - cfg.table_clearance_m - 1e-4) / -na, np.inf)
        dep = np.minimum(dep, d_tab[..., None])
    # compact: keep, per (seed, orientation), only the points inside the pad slab's x and y range (x and
    # y do not depend on the depth), padded to the largest count
    slab_x = hand.pad_half_x + cfg.collision_margin_m  # the pad footprint, grown as in the collision check
    slab_z = hand.pad_half_z + cfg.collision_margin_m
    m_xy = (np.abs(lx) <= slab_x) & (np.abs(ly) <= 0.5 * hand.max_width)
    m_xy &= in_nb[:, None, :]
    Kx = max(int(m_xy.sum(-1).max()), 1)
    pick = np.argsort(~m_xy, axis=-1, kind="stable")[..., :Kx]
    m_xy = np.take_along_axis(m_xy, pick, -1)
    y_c = np.take_along_axis(ly, pick, -1)
    x_c = np.take_along_axis(lx, pick, -1)
    z_c = np.take_along_axis(lz, pick, -1)
    nloc_y = np.take_along_axis(nloc_y, pick, -1)
    nloc = [np.take_along_axis(v, pick, -1) for v in (nloc_x, nloc_y, nloc_z)] if opposition else []
    if opposition:
        nloc[1] = nloc_y
    zl = z_c[:, :, None, :] - dep[..., None].astype(np.float32)  # (S, O, D, Kx)
    yl = np.broadcast_to(y_c[:, :, None, :], zl.shape)
    # width: extent along y of the object inside the (grown) pad footprint -- what the jaws must
    # clear; contacts: the points inside the true pads, which must reach out to that width
    wide = (np.abs(zl) <= slab_z) & m_xy[:, :, None, :]
    slab = wide & (np.abs(zl) <= hand.pad_half_z) & (np.abs(x_c) <= hand.pad_half_x)[:, :, None, :]
    return _Slab(dep, zl, yl, wide, slab, nloc, nloc_y)


@dataclass(frozen=True)
class _Quality:
    """Per (seed, orientation, depth) candidate: its score (-1: invalid), opening and contact facts."""

    score: np.ndarray
    width: np.ndarray
    ymin: np.ndarray
    ymax: np.ndarray
    dep: np.ndarray
    face_l: np.ndarray  # mean signed normal component toward the -y pad
    face_r: np.ndarray  # ... toward the +y pad
    distinct: np.ndarray  # the two contact sides are different points (not one thin wall)


def _contact_quality(P: np.ndarray, Nrm: np.ndarray, tree: cKDTree, ps: np.ndarray, R: np.ndarray,
                     table: TablePlane | None, cfg: AntipodalConfig, hand: PandaHand, st: _Stats,
                     lap: _Laps) -> _Quality:
    """Contacts, width limits, facing and antipodal quality of every candidate (the rejections counted)."""
    s = _slab(P, Nrm, tree, ps, R, table, cfg, hand)
    slab, wide, yl, zl = s.slab, s.wide, s.yl, s.zl
    n_slab = slab.sum(-1)
    lap("slab")
    big = 1e3
    ymin = np.where(wide, yl, big).min(-1)
    ymax = np.where(wide, yl, -big).max(-1)
    width = ymax - ymin
    ymin_t = np.where(slab, yl, big).min(-1)
    ymax_t = np.where(slab, yl, -big).max(-1)
    zmin = np.where(slab, zl, big).min(-1)
    zmax = np.where(slab, zl, -big).max(-1)
    st.n_candidates = int(np.prod(s.dep.shape))
    reach = cfg.contact_band_m + cfg.collision_margin_m
    ok_pts = (n_slab >= cfg.min_contact_points) & (ymin_t <= ymin + reach) & (ymax_t >= ymax - reach)
    ok_w = width <= hand.max_width - cfg.width_margin_m
    ok_min = width >= cfg.min_width_m
    st.rejected["too_few_contact_points"] = int((~ok_pts).sum())
    st.rejected["too_wide"] = int((ok_pts & ~ok_w).sum())
    st.rejected["too_thin"] = int((ok_pts & ok_w & ~ok_min).sum())
    valid = ok_pts & ok_w & ok_min

    nys = np.broadcast_to(s.nloc_y[:, :, None, :], zl.shape)  # signed normal . closing axis
    left = slab & (yl <= ymin_t[..., None] + cfg.contact_band_m)
    right = slab & (yl >= ymax_t[..., None] - cfg.contact_band_m)
    cos_fc = np.cos(np.arctan(cfg.friction_mu))

    def _mean(m, v):
        return (v * m).sum(-1) / np.maximum(m.sum(-1), 1)

    # facing: a pad can only press a surface whose outward normal points back at it -- the -y side's
    # contacts need n . y < 0, the +y side's n . y > 0. ``|n . y|`` (the old measure) also credits a
    # surface facing *away* from its pad: with one view, the visible face of the object when the
    # closing axis runs along the view ray, or one slanted face (a bottle's shoulder, a spray bottle's
    # tapered side) spanning the whole opening -- the pad's real contact is then on the unseen back,
    # wider and sloped (true contact normals 35-55 deg off the closing axis, outside the friction cone:
    # the object is squeezed out when lifted). Per side: the mean of the signed component.
    face_l = _mean(left, -nys)
    face_r = _mean(right, nys)
    # only where the two sides are different points: on a wall thinner than two contact bands (a mug's
    # or pan's rim, a plier's jaw) one view sees one face, both sides are that face, and |n . y| is the
    # measure (the unseen face behind it is taken as parallel)
    distinct = (ymax_t - ymin_t) > 2 * cfg.contact_band_m
    # a single view only (``viewpoint`` given): on a complete surface with mesh normals (GT mode) the
    # old |n . y| measure is kept -- there both the rejection and the signed credit re-ranked a GT
    # stapler's grasps onto one that slips (issue 7, stapler_01_p1)
    single_view = cfg.viewpoint is not None
    if cfg.min_facing > -1.0 and single_view:
        ok_face = ~distinct | (np.minimum(face_l, face_r) >= cfg.min_facing)
        st.rejected["one_sided"] = int((valid & ~ok_face).sum())
        valid &= ok_face
    # per side: the normal's component toward its pad, clipped at 0 (a thin wall or a complete
    # surface: |n . y|)
    thin = ~distinct[..., None] if single_view else np.ones(distinct.shape + (1,), bool)
    nl = np.where(thin, np.abs(nys), np.maximum(-nys, 0.0))
    nr = np.where(thin, np.abs(nys), np.maximum(nys, 0.0))
    antipodal = 0.5 * (_mean(left, nl) + _mean(right, nr))
    # the two contact sides must face each other: the angle between their mean normals is at least
    # ``min_opposition_deg`` (pinching the edge between two perpendicular faces slips). A single view
    # sees one side only obliquely, so this is a loose bound.
    if cfg.min_opposition_deg > 0:
        nL = np.stack([_mean(left, nv[:, :, None, :]) for nv in s.nloc], -1)
        nR = np.stack([_mean(right, nv[:, :, None, :]) for nv in s.nloc], -1)
        opp = np.sum(nL * nR, -1) / np.maximum(np.linalg.norm(nL, axis=-1) * np.linalg.norm(nR, axis=-1), 1e-9)
        ok_anti = opp <= np.cos(np.radians(cfg.min_opposition_deg)) + 1e-9
        st.rejected["not_antipodal"] = int((valid & ~ok_anti).sum())
        valid &= ok_anti
    friction = 0.5 * (_mean(left, nl >= cos_fc) + _mean(right, nr >= cos_fc))
    depth_frac = np.clip((zmax - zmin) / hand.pad_length, 0.0, 1.0)
    score = 0.45 * antipodal + 0.35 * friction + 0.20 * depth_frac
    return _Quality(np.where(valid, score, -1.0), width, ymin, ymax, s.dep, face_l, face_r, distinct)


def _check_order(score: np.ndarray, cfg: AntipodalConfig, st: _Stats, t0: float) -> np.ndarray:
    """Flat indices of the valid candidates to check, stratified by seed (every seed's best candidate
    first, then every seed's second, ...) so the checked set covers the whole object; at most max_checked."""
    flat = np.flatnonzero(score.ravel() >= 0)
    if len(flat) == 0:
        st.time_ms = (time.perf_counter() - t0) * 1e3
        reason = max(st.rejected, key=st.rejected.get)
        raise NoFeasibleGraspError(
            f"no antipodal contact pair fits the Panda: of {st.n_candidates} candidates {st.rejected}",
            reason=reason,
        )
    fs = score.ravel()[flat]
    fseed = np.unravel_index(flat, score.shape)[0]
    by_seed = np.lexsort((-fs, fseed))
    rank = np.empty(len(flat), np.int64)
    starts = np.r_[0, np.flatnonzero(np.diff(fseed[by_seed])) + 1]
    counts = np.diff(np.r_[starts, len(flat)])
    rank[by_seed] = np.arange(len(flat)) - np.repeat(starts, counts)
    return flat[np.lexsort((-fs, rank))][: cfg.max_checked]


def _feasible(P: np.ndarray, points: np.ndarray, scene_points: np.ndarray | None, table: TablePlane | None,
              q: _Quality, si: np.ndarray, oi: np.ndarray, di: np.ndarray, Rc: np.ndarray, centers: np.ndarray,
              widths: np.ndarray, cfg: AntipodalConfig, hand: PandaHand, st: _Stats) -> np.ndarray:
    """(M,) which of the ordered candidates pass the hidden-back, collision and table checks, checked in
    batches until enough (seed, orientation) pairs are feasible (the rest stay False)."""
    pre_w = np.minimum(widths + 2 * cfg.pregrasp_margin_m, hand.max_width)
    # collision cloud: object (coarser voxels) + scene points
    Q, _ = _downsample_to(points, cfg.collision_voxel_m, cfg.max_collision_cloud)
    if scene_points is not None and len(scene_points):
        Sp = np.asarray(scene_points, float)
        if table is not None:  # table samples are the plane, which is checked exactly (with clearance)
            Sp = Sp[table.signed_distance(Sp) > cfg.table_points_band_m]
        if len(Sp):
            Qs, _ = _downsample_to(Sp, cfg.collision_voxel_m, cfg.max_collision_cloud)
            Q = np.concatenate([Q, Qs])
    # one view: the hidden-back test (its view-ray index built once), for the candidates checked below
    single_view = cfg.viewpoint is not None
    rays = ViewRays(P, cfg.viewpoint) if single_view and cfg.max_hidden_share < 1.0 else None
    if rays is not None:
        fac = np.stack([q.face_l[si, oi, di], q.face_r[si, oi, di]], 1)
        st.rejected["hidden_back"] = 0
    n = len(si)
    ok = np.zeros(n, bool)
    checked = np.zeros(n, bool)
    st.rejected["collision"] = 0
    st.rejected["table"] = 0
    found: set[tuple[int, int]] = set()
    for b in range(0, n, cfg.check_batch):
        sl = slice(b, b + cfg.check_batch)
        seen_ok = np.ones(len(si[sl]), bool)
        if rays is not None:
            hid = hidden_beyond(P, cfg.viewpoint, centers[sl], Rc[sl], widths[sl], cfg, hand, rays=rays)  # (B, 2)
            runs_on = (hid >= cfg.max_hidden_share) & (fac[sl] < cfg.hidden_facing_max)
            seen_ok = ~(runs_on.any(1) & q.distinct[si[sl], oi[sl], di[sl]])
            st.rejected["hidden_back"] += int((~seen_ok).sum())
        # the collision check only for the candidates the hidden-back test kept (each is checked alone)
        ok_col = np.zeros(len(seen_ok), bool)
        todo = b + np.flatnonzero(seen_ok)
        if len(todo):
            ok_col[todo - b] = _collision_free(Q, centers[todo], Rc[todo], pre_w[todo], cfg, hand,
                                               contact_widths=widths[todo])
        st.rejected["collision"] += int((~ok_col & seen_ok).sum())
        okb = ok_col
        if table is not None:
            ok_tab = _table_free(table, centers[sl], Rc[sl], pre_w[sl], cfg, hand)
            st.rejected["table"] += int((ok_col & ~ok_tab).sum())
            okb = okb & ok_tab
        ok[sl] = okb
        checked[sl] = True
        found.update((int(si[j]), int(oi[j])) for j in np.flatnonzero(ok[: b + cfg.check_batch]))
        if len(found) >= cfg.max_grasps:
            break
    st.n_collision_checked = int(checked.sum())
    return ok


def _one_per_frame(keep: np.ndarray, si: np.ndarray, oi: np.ndarray, scores: np.ndarray, max_grasps: int) -> list[int]:
    """One grasp per (seed, orientation): its best-scoring feasible depth (``keep`` is by score); then every
    seed's best grasp first, its second best next, ... (coverage of small parts), up to ``max_grasps``,
    returned best score first."""
    seen: set[tuple[int, int]] = set()
    uniq = []
    for j in keep:
        key = (int(si[j]), int(oi[j]))
        if key not in seen:
            seen.add(key)
            uniq.append(j)
    per_seed: dict[int, int] = {}
    tiers = []
    for j in uniq:  # uniq is by score, so the rank within a seed grows along it
        r = per_seed.get(int(si[j]), 0)
        per_seed[int(si[j])] = r + 1
        tiers.append(r)
    chosen = [uniq[t] for t in np.argsort(np.asarray(tiers), kind="stable")[:max_grasps]]
    chosen.sort(key=lambda j: -scores[j])
    return chosen


def _collision_free(Q, centers, Rc, widths, cfg: AntipodalConfig, hand: PandaHand, chunk: int = 256,
                    contact_widths=None) -> np.ndarray:
    """Per candidate: at most ``max_collision_points`` of Q inside the hand swept along the approach at
    the pre-grasp opening ``widths`` and inside the fingers' closing sweep down to ``contact_widths``."""
    if contact_widths is None:
        contact_widths = widths
    out = np.ones(len(centers), bool)
    # only points near any candidate matter
    reach = hand.palm_half_y + 0.05
    for s in range(0, len(centers), chunk):
        c, Rm, w = centers[s : s + chunk], Rc[s : s + chunk], widths[s : s + chunk]
        cw = contact_widths[s : s + chunk]
        lo_c, hi_c = c.min(0) - reach - cfg.approach_distance_m, c.max(0) + reach + cfg.approach_distance_m
        sel = np.all((Q >= lo_c) & (Q <= hi_c), axis=1)
        Qc = Q[sel]
        if len(Qc) == 0:
            continue
        # gripper-frame coordinates of every point for every candidate in one GEMM: (n, m, 3)
        Rf = Rm.astype(np.float32)
        loc = (Qc.astype(np.float32) @ Rf.transpose(1, 0, 2).reshape(3, -1)).reshape(len(Qc), len(c), 3)
        loc -= np.einsum("mi,mij->mj", c.astype(np.float32), Rf)[None]
        x, y, z = loc[..., 0].T, loc[..., 1].T, loc[..., 2].T  # (m, n)
        h = 0.5 * w[:, None]
        ay = np.abs(y)
        ax = np.abs(x)
        ad = cfg.approach_distance_m
        m = cfg.collision_margin_m  # the voxel means stand in for the points around them
        pad = (ax <= hand.pad_half_x + m) & (ay >= h - m) & (ay <= h + hand.pad_thickness + m) & (
            z <= hand.pad_half_z + m) & (z >= -hand.pad_half_z - ad)
        root = (ax <= hand.finger_half_x + m) & (ay >= h + hand.finger_y_lo - m) & (
            ay <= h + hand.finger_y_hi + m) & (z <= -hand.pad_half_z) & (z >= hand.finger_z_lo - ad)
        palm = (ax <= hand.palm_half_x + m) & (ay <= hand.palm_half_y + m) & (z <= hand.palm_z_hi + m) & (
            z >= hand.palm_z_lo - ad)
        # closing: the fingers sweep from the pre-grasp opening in to the contacts
        wc = 0.5 * cw[:, None] + cfg.contact_tolerance_m
        pad_c = (ax <= hand.pad_half_x + m) & (ay >= wc) & (ay <= h + hand.pad_thickness + m) & (
            np.abs(z) <= hand.pad_half_z + m)
        root_c = (ax <= hand.finger_half_x + m) & (ay >= wc + hand.finger_y_lo) & (
            ay <= h + hand.finger_y_hi + m) & (z <= -hand.pad_half_z) & (z >= hand.finger_z_lo - m)
        n_hit = (pad | root | palm | pad_c | root_c).sum(1)
        out[s : s + chunk] = n_hit <= cfg.max_collision_points
    return out


class ViewRays:
    """The observed points ``P`` as directions and ranges from ``viewpoint``, with a KD-tree over the
    directions: which observed point lies along the ray to a query point."""

    def __init__(self, P: np.ndarray, viewpoint: np.ndarray):
        self.viewpoint = np.asarray(viewpoint, float)
        rel = np.asarray(P, float) - self.viewpoint
        self.r = np.linalg.norm(rel, axis=1)
        self.tree = cKDTree(rel / np.maximum(self.r, 1e-9)[:, None])

    def hidden(self, X: np.ndarray, angle_m: float, tolerance_m: float) -> np.ndarray:
        """(N,) whether each point of ``X`` (N, 3) lies behind the observed surface: an observed point
        within ``angle_m`` (at the query's range) of its ray is nearer by more than ``tolerance_m``."""
        rel = np.asarray(X, float) - self.viewpoint
        r_x = np.linalg.norm(rel, axis=1)
        ang = np.maximum(angle_m / np.maximum(r_x, 1e-3), 1e-4)
        dist, nb = self.tree.query(rel / np.maximum(r_x, 1e-9)[:, None], k=8, distance_upper_bound=float(ang.max()))
        n = len(self.r)
        near = (nb < n) & (dist <= ang[:, None])
        r_nb = np.where(near, self.r[np.minimum(nb, n - 1)], np.inf)
        return r_nb.min(1) < r_x - tolerance_m


def hidden_beyond(P: np.ndarray, viewpoint: np.ndarray, centers: np.ndarray, Rc: np.ndarray, widths: np.ndarray,
                  cfg: AntipodalConfig, hand: PandaHand = PANDA, rays: ViewRays | None = None) -> np.ndarray:
    """(M, 2): per candidate, the share of probe points just beyond its -y and +y contacts that lie hidden
    behind the observed surface ``P`` as seen from ``viewpoint`` (an observed point along the same ray,
    within one voxel, is nearer by more than ``hidden_tolerance_m``). Probes: ``hidden_probe_m`` past the
    contact half-width, at three heights along the pad. ``rays``: ``ViewRays(P, viewpoint)``, when built
    already."""
    M = len(centers)
    if M == 0:
        return np.zeros((0, 2))
    rays = ViewRays(P, viewpoint) if rays is None else rays
    zs = np.array([-0.5, 0.0, 0.5]) * hand.pad_half_z
    ds = np.asarray(cfg.hidden_probe_m, float)
    dd, zz = np.meshgrid(ds, zs, indexing="ij")
    dd, zz = dd.ravel(), zz.ravel()
    K = len(dd)
    loc = np.zeros((M, 2, K, 3))
    h = 0.5 * np.asarray(widths, float)[:, None, None]
    loc[:, 0, :, 1] = -(h[:, 0] + dd)
    loc[:, 1, :, 1] = h[:, 0] + dd
    loc[..., 2] = zz
    X = np.einsum("mij,mskj->mski", Rc, loc) + centers[:, None, None, :]
    hidden = rays.hidden(X.reshape(-1, 3), cfg.voxel_m, cfg.hidden_tolerance_m)
    return hidden.reshape(M, 2, K).mean(-1)


def _table_free(table: TablePlane, centers, Rc, widths, cfg: AntipodalConfig, hand: PandaHand) -> np.ndarray:
    """Per candidate: every hand corner at the grasp and the pre-grasp pose above the table."""
    corners = hand_corners(hand, widths)  # (M, C, 3)
    world = np.matmul(corners, np.swapaxes(Rc, 1, 2)) + centers[:, None, :]
    h_final = world @ table.normal + table.offset
    h_pre = h_final - cfg.approach_distance_m * (Rc[:, :, 2] @ table.normal)[:, None]
    return np.minimum(h_final.min(1), h_pre.min(1)) >= cfg.table_clearance_m


def hand_corners(hand: PandaHand, widths: np.ndarray) -> np.ndarray:
    """(M, 40, 3) corners of the palm and the four finger boxes for each jaw opening in ``widths``."""
    w = np.asarray(widths, float).reshape(-1)
    M = len(w)
    palm = np.broadcast_to(box_corners(hand.palm_box()), (M, 8, 3))
    h = 0.5 * w
    out = [palm]
    for s in (-1.0, 1.0):
        for hx, y0, y1, z0, z1 in (
            (hand.pad_half_x, h, h + hand.pad_thickness, -hand.pad_half_z, hand.pad_half_z),
            (hand.finger_half_x, h + hand.finger_y_lo, h + hand.finger_y_hi, hand.finger_z_lo, -hand.pad_half_z),
        ):
            c = np.empty((M, 8, 3))
            k = 0
            for xs in (-hx, hx):
                for ys in (y0, y1):
                    for zs in (z0, z1):
                        c[:, k, 0] = xs
                        c[:, k, 1] = s * ys
                        c[:, k, 2] = zs
                        k += 1
            out.append(c)
    return np.concatenate(out, axis=1)


def check_cloud(points: Any, normals: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate an object cloud and its normals for the grasp generators."""
    from llm_handover.core.transforms import check_points

    P = check_points(points, "points_cam")
    Nn = check_points(normals, "normals_cam")
    if P.shape != Nn.shape:
        raise InputError(f"normals_cam must match points_cam, got {Nn.shape} vs {P.shape}")
    if len(P) < 10:
        raise InputError(f"points_cam has {len(P)} points; grasp generation needs at least 10 object points")
    ln = np.linalg.norm(Nn, axis=1)
    if np.any(ln < 1e-9):
        raise InputError(f"normals_cam has {int((ln < 1e-9).sum())} zero-length normals; estimate normals first")
    return P, Nn / ln[:, None]
