"""Task-aware handover orientation: named, configurable constraints on top of the paper's axis rule.

The paper orients the object so that the axis from the robot's grasp to the human grasp part points at
the human. Its user study reports the failure this misses -- a mug presented upside down -- and it lists
task-aware orientation as future work. Here the handover orientation is searched (rotations about the
grasp->human axis and about the vertical, plus tilts) so that named constraints hold:

``upright``            containers (mug, pan) keep their resting up axis within 15 deg of world +z;
``sharp_away``         sharp parts (blade, blades, tip, jaws) point away from the human (>= 90 deg from
                       the direction to the human, measured from the human part), unless the sharp part
                       *is* the human part;
``human_part_facing``  the human part points at the human (<= 45 deg).

Constraints have priorities (upright and sharp_away are safety constraints and win over facing when they
conflict). Among the orientations that satisfy the most important constraints, the solver prefers small
facing angles and a wrist that points back toward the robot (the hand is not between object and human),
and returns the first one the robot can reach (``reachable`` callback, e.g. the simulation's Panda IK).

Everything is in the world frame at pick time: the object is assumed rigid in the gripper, so a gripper
rotation ``R`` at the handover location rotates every object vector by ``D = R @ R_pick.T``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from llm_handover.core.registry import Registry
from llm_handover.core.transforms import (
    angle_between_deg,
    check_transform,
    matrices_from_axis_angle,
    rotation_between,
    rotations_between,
)
from llm_handover.core.types import Grasp, HandoverPlan
from llm_handover.errors import ConfigError, InputError

log = logging.getLogger(__name__)

#: Classes whose contents spill: presented upright. Sealed containers (bottle, spraying bottle) are not
#: listed -- a capped bottle may be presented lying, and its body below the neck could not face the human.
CONTAINER_CLASSES: tuple[str, ...] = ("mug", "pan")
#: Containers whose body is a cylinder with one open end (their up axis can come from the body's normals).
CYLINDRICAL_CONTAINERS: tuple[str, ...] = ("mug",)
#: Sharp or pinching parts per class.
SHARP_PARTS: dict[str, tuple[str, ...]] = {
    "knife": ("blade",),
    "scissor": ("blades",),
    "screwdriver": ("tip",),
    "plier": ("jaws",),
}


# ------------------------------------------------------------------------------------------ context
@dataclass(frozen=True)
class HandoverContext:
    """What the constraints look at, in the world frame at pick time.

    ``grasp2world``: the gripper pose when grasping. ``part_centers_world``: part name -> center.
    ``location_world``: where the gripper goes for the handover. ``receive_world``: the human's hand.
    ``up_world``: the object's up axis in its resting pose (default world +z: the object rests upright).
    """

    object_name: str
    grasp2world: np.ndarray
    part_centers_world: Mapping[str, np.ndarray]
    human_part: str
    location_world: np.ndarray
    receive_world: np.ndarray
    robot_base_world: np.ndarray = field(default_factory=lambda: np.array([-0.45, 0.0, 0.0]))
    up_world: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "grasp2world", np.array(check_transform(self.grasp2world, "grasp2world")))
        for name in ("location_world", "receive_world", "robot_base_world", "up_world"):
            v = np.asarray(getattr(self, name), float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise InputError(f"HandoverContext.{name} must be 3 finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if np.linalg.norm(self.receive_world - self.location_world) < 1e-6:
            raise InputError("the human's hand coincides with the handover location; move one of them")
        centers = {k: np.asarray(v, float).reshape(3) for k, v in self.part_centers_world.items()}
        object.__setattr__(self, "part_centers_world", centers)
        # computed once: the orientation search asks for them a few thousand times per handover
        names = [n for n in self.human_part.split("+") if n in centers]
        hc = np.mean([centers[n] for n in names], axis=0) if names else centers.get(self.human_part)
        if hc is None:
            raise InputError(
                f"human part {self.human_part!r} has no center; known parts: {sorted(centers)}"
            )
        d = self.receive_world - self.location_world
        object.__setattr__(self, "_human_center", np.asarray(hc, float))
        object.__setattr__(self, "_to_human", d / np.linalg.norm(d))

    def human_center(self) -> np.ndarray | None:
        return self._human_center.copy()

    @property
    def grasp_center(self) -> np.ndarray:
        return self.grasp2world[:3, 3]

    @property
    def to_human(self) -> np.ndarray:
        return self._to_human.copy()


# ------------------------------------------------------------------------------------------ constraints
def _angles_deg(V: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`angle_between_deg` of each row of ``V`` (n, 3) with the direction ``b``, degrees."""
    b = np.asarray(b, float)
    c = (V @ b) / (np.sqrt(np.einsum("ij,ij->i", V, V)) * np.sqrt(float(b @ b)))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


@dataclass(frozen=True)
class ConstraintResult:
    """One constraint evaluated on one orientation."""

    name: str
    satisfied: bool
    value_deg: float
    limit_deg: float


@dataclass(frozen=True)
class Upright:
    """Containers keep their resting up axis within ``max_tilt_deg`` of world +z."""

    max_tilt_deg: float = 15.0
    classes: tuple[str, ...] = CONTAINER_CLASSES
    priority: int = 3
    name: str = "upright"

    def applies(self, ctx: HandoverContext) -> bool:
        return ctx.object_name in self.classes

    def evaluate(self, ctx: HandoverContext, D: np.ndarray) -> list[ConstraintResult]:
        tilt = angle_between_deg(D @ ctx.up_world, [0.0, 0.0, 1.0])
        return [ConstraintResult(self.name, tilt <= self.max_tilt_deg, tilt, self.max_tilt_deg)]

    def evaluate_many(self, ctx: HandoverContext, Ds: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """:meth:`evaluate` on a stack of rotations ``Ds`` (n, 3, 3): (name, satisfied, value_deg, limit)."""
        tilt = _angles_deg(Ds @ ctx.up_world, [0.0, 0.0, 1.0])
        return [(self.name, tilt <= self.max_tilt_deg, tilt, self.max_tilt_deg)]


@dataclass(frozen=True)
class SharpAway:
    """Sharp parts point away from the human: the angle between (sharp part - human part) and the
    direction to the human is at least ``min_angle_deg``. Skipped for a sharp part the human takes."""

    min_angle_deg: float = 90.0
    sharp_parts: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: dict(SHARP_PARTS))
    priority: int = 2
    name: str = "sharp_away"

    def parts(self, ctx: HandoverContext) -> list[str]:
        human = set(ctx.human_part.split("+"))
        return [p for p in self.sharp_parts.get(ctx.object_name, ()) if p not in human and p in ctx.part_centers_world]

    def applies(self, ctx: HandoverContext) -> bool:
        return bool(self.parts(ctx))

    def evaluate(self, ctx: HandoverContext, D: np.ndarray) -> list[ConstraintResult]:
        hc = ctx.human_center()
        out = []
        for p in self.parts(ctx):
            v = D @ (ctx.part_centers_world[p] - hc)
            ang = angle_between_deg(v, ctx.to_human) if np.linalg.norm(v) > 1e-6 else 180.0
            out.append(ConstraintResult(f"{self.name}:{p}", ang >= self.min_angle_deg, ang, self.min_angle_deg))
        return out

    def evaluate_many(self, ctx: HandoverContext, Ds: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """:meth:`evaluate` on a stack of rotations ``Ds`` (n, 3, 3): (name, satisfied, value_deg, limit)."""
        hc = ctx.human_center()
        out = []
        for p in self.parts(ctx):
            V = Ds @ (ctx.part_centers_world[p] - hc)
            ang = np.where(np.linalg.norm(V, axis=1) > 1e-6, _angles_deg(V, ctx.to_human), 180.0)
            out.append((f"{self.name}:{p}", ang >= self.min_angle_deg, ang, self.min_angle_deg))
        return out


@dataclass(frozen=True)
class HumanPartFacing:
    """The human part points at the human: angle(grasp -> human part, grasp -> human hand) <= limit."""

    max_angle_deg: float = 45.0
    priority: int = 1
    name: str = "human_part_facing"

    def applies(self, ctx: HandoverContext) -> bool:
        return True

    def evaluate(self, ctx: HandoverContext, D: np.ndarray) -> list[ConstraintResult]:
        v = D @ (ctx.human_center() - ctx.grasp_center)
        ang = angle_between_deg(v, ctx.to_human) if np.linalg.norm(v) > 1e-6 else 180.0
        return [ConstraintResult(self.name, ang <= self.max_angle_deg, ang, self.max_angle_deg)]

    def evaluate_many(self, ctx: HandoverContext, Ds: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """:meth:`evaluate` on a stack of rotations ``Ds`` (n, 3, 3): (name, satisfied, value_deg, limit)."""
        V = Ds @ (ctx.human_center() - ctx.grasp_center)
        ang = np.where(np.linalg.norm(V, axis=1) > 1e-6, _angles_deg(V, ctx.to_human), 180.0)
        return [(self.name, ang <= self.max_angle_deg, ang, self.max_angle_deg)]


Constraint = Upright | SharpAway | HumanPartFacing

#: Name -> constraint class, for configuration by name (``make_constraints("upright,sharp_away")``).
CONSTRAINTS: Registry[type] = Registry("handover constraint")
CONSTRAINTS.register("upright", Upright)
CONSTRAINTS.register("sharp_away", SharpAway)
CONSTRAINTS.register("human_part_facing", HumanPartFacing)
DEFAULT_CONSTRAINTS: tuple[Any, ...] = (Upright(), SharpAway(), HumanPartFacing())


def make_constraints(spec: str | Sequence[str] | None = "default", **params: Mapping[str, Any]) -> tuple[Any, ...]:
    """Constraints by name. ``spec``: "default" (all three), "none"/"" (paper rule only), a comma list,
    or a list of names. ``params``: per-name keyword overrides, e.g. ``upright={"max_tilt_deg": 10}``."""
    if spec is None or spec == "default":
        names = list(CONSTRAINTS)
    elif spec in ("", "none"):
        names = []
    else:
        names = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    out = []
    for n in names:
        cls = CONSTRAINTS.get(n)
        try:
            out.append(cls(**dict(params.get(n, {}))))
        except TypeError as e:
            raise ConfigError(f"bad settings for constraint {n!r}: {e}") from None
    return tuple(out)


# ------------------------------------------------------------------------------------------ solver
@dataclass(frozen=True)
class ConstrainedHandover:
    """The chosen handover and why: ``checks`` on the chosen orientation, ``feasible`` when every
    applicable constraint holds and the pose is reachable."""

    plan: HandoverPlan
    checks: tuple[ConstraintResult, ...]
    feasible: bool
    reachable: bool
    n_candidates: int
    n_reachability_checks: int


def candidate_stack(ctx: HandoverContext, n_roll: int = 24, n_yaw: int = 24) -> np.ndarray:
    """Object rotations ``D`` to try, as one (n, 3, 3) array: the paper's axis rule with every roll about
    the human axis, tilts of it up to 40 deg, and the resting orientation turned about the vertical (with
    small tilts); for containers each again levelled exactly."""
    d = ctx.to_human
    a = ctx.human_center() - ctx.grasp_center
    D0 = rotation_between(a, d) if np.linalg.norm(a) > 1e-6 else np.eye(3)
    perp = np.cross(d, [0.0, 0.0, 1.0])
    if np.linalg.norm(perp) < 1e-6:
        perp = np.cross(d, [1.0, 0.0, 0.0])
    perp /= np.linalg.norm(perp)
    rolls = np.linspace(0.0, 2 * np.pi, n_roll, endpoint=False)
    about_d = matrices_from_axis_angle(np.tile(d, (n_roll, 1)), rolls)
    aligned = about_d @ D0  # the paper's rule, every roll
    # tilts of every second roll by 20 and 38 deg about four axes perpendicular to the human axis
    tilt_axes = matrices_from_axis_angle(np.tile(d, (4, 1)), np.arange(4) * np.pi / 2) @ perp
    phis = np.repeat(np.radians([20.0, 38.0]), 4)
    T = matrices_from_axis_angle(np.tile(tilt_axes, (2, 1)), phis)
    tilted = (T[:, None] @ aligned[None, ::2]).reshape(-1, 3, 3)
    # the resting orientation turned about the vertical, and tilted 10 deg either way about the
    # horizontal perpendicular to the grasp->human-part direction
    z = np.array([0.0, 0.0, 1.0])
    Rz = matrices_from_axis_angle(np.tile(z, (n_yaw, 1)), np.linspace(0.0, 2 * np.pi, n_yaw, endpoint=False))
    h0 = np.cross(z, a if np.linalg.norm(np.cross(z, a)) > 1e-6 else [1.0, 0, 0])
    horiz = Rz @ h0
    up10 = matrices_from_axis_angle(horiz, np.full(n_yaw, np.radians(10.0))) @ Rz
    down10 = matrices_from_axis_angle(horiz, np.full(n_yaw, -np.radians(10.0))) @ Rz
    yawed = np.stack([Rz, up10, down10], axis=1).reshape(-1, 3, 3)
    out = np.concatenate([aligned, tilted, yawed])
    if ctx.object_name in CONTAINER_CLASSES:
        # each orientation also levelled exactly: the smallest extra rotation that brings the container's
        # up axis to world +z (the rolls above come in 15 deg steps, so the best is up to 7.5 deg off)
        out = np.concatenate([out, rotations_between(out @ ctx.up_world, [0.0, 0.0, 1.0]) @ out])
    return out


def candidate_rotations(ctx: HandoverContext, n_roll: int = 24, n_yaw: int = 24) -> list[np.ndarray]:
    """:func:`candidate_stack` as a list of 3x3 rotations."""
    return list(candidate_stack(ctx, n_roll, n_yaw))


#: weight of a container's tilt (per its 15 deg limit) among the solver's soft preferences, against
#: facing / 45 deg and the wrist direction / 90 deg
UPRIGHT_SOFT_WEIGHT = 1.0


def _score(ctx: HandoverContext, constraints: Sequence[Any], D: np.ndarray, R_pick: np.ndarray
           ) -> tuple[tuple[float, ...], list[ConstraintResult]]:
    """One orientation's sort key ``(violated, soft)`` and its constraint results (what is reported)."""
    results: list[ConstraintResult] = []
    violated = 0.0
    for c in constraints:
        if not c.applies(ctx):
            continue
        for r in c.evaluate(ctx, D):
            results.append(r)
            if not r.satisfied:
                violated += 10.0 ** c.priority
    # soft preferences: small facing angle; the wrist (gripper -z) pointing back toward the robot base;
    # a container as level as possible (the estimated up axis is a few degrees off and the object can
    # pivot in the grip, so a plan at the 15 deg limit arrives beyond it)
    facing = angle_between_deg(D @ (ctx.human_center() - ctx.grasp_center), ctx.to_human)
    R = D @ R_pick
    to_base = ctx.robot_base_world + np.array([0.0, 0.0, 0.35]) - ctx.location_world
    wrist = angle_between_deg(-R[:, 2], to_base)
    tilt = UPRIGHT_SOFT_WEIGHT * sum(r.value_deg / max(r.limit_deg, 1e-6) for r in results if r.name == "upright")
    return (violated, facing / 45.0 + wrist / 90.0 + tilt), results


def _evaluate_many(c: Any, ctx: HandoverContext, Ds: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """A constraint on a stack of rotations: its ``evaluate_many``, or :meth:`evaluate` one by one for a
    constraint that has none (a user's own)."""
    if hasattr(c, "evaluate_many"):
        return c.evaluate_many(ctx, Ds)
    per_d = [c.evaluate(ctx, D) for D in Ds]
    return [(r0.name, np.array([rs[j].satisfied for rs in per_d]), np.array([rs[j].value_deg for rs in per_d]),
             r0.limit_deg) for j, r0 in enumerate(per_d[0])] if per_d else []


def _scores(ctx: HandoverContext, constraints: Sequence[Any], Ds: np.ndarray, R_pick: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_score`'s ``(violated, soft)`` for every rotation of ``Ds`` (n, 3, 3), as two (n,) arrays."""
    violated = np.zeros(len(Ds))
    tilt = np.zeros(len(Ds))
    for c in constraints:
        if not c.applies(ctx):
            continue
        for name, ok, value, limit in _evaluate_many(c, ctx, Ds):
            violated += np.where(ok, 0.0, 10.0 ** c.priority)
            if name == "upright":
                tilt += value / max(limit, 1e-6)
    with np.errstate(invalid="ignore", divide="ignore"):
        facing = _angles_deg(Ds @ (ctx.human_center() - ctx.grasp_center), ctx.to_human)
        to_base = ctx.robot_base_world + np.array([0.0, 0.0, 0.35]) - ctx.location_world
        wrist = _angles_deg(-(Ds @ R_pick[:, 2]), to_base)
    return violated, facing / 45.0 + wrist / 90.0 + UPRIGHT_SOFT_WEIGHT * tilt


def constrained_handover_pose(
    grasp_world: Grasp,
    ctx: HandoverContext,
    constraints: Sequence[Any] = DEFAULT_CONSTRAINTS,
    reachable: Callable[[np.ndarray], bool] | None = None,
    robot_part: str = "",
    max_reachability_checks: int = 30,
) -> ConstrainedHandover:
    """Search the handover orientation that satisfies ``constraints`` (plus the paper's axis rule) and is
    reachable. With ``constraints=()`` this is the paper's rule alone (facing by construction; the roll
    about the human axis is chosen for reachability and a wrist that points back at the robot).

    Every candidate is scored at once (:func:`_scores`); they are tried best first -- fewest violated
    constraints by priority, then the soft preferences, ties in candidate order -- and the first that
    ``reachable`` accepts is chosen."""
    if grasp_world.frame != "world":
        raise InputError(f"grasp_world.frame is {grasp_world.frame!r}; the handover pose needs a world-frame grasp")
    R_pick = np.asarray(ctx.grasp2world[:3, :3])
    cands = candidate_stack(ctx)
    if not constraints:  # paper rule: only the exact-alignment family
        cands = cands[:24]
    violated, soft = _scores(ctx, constraints, cands, R_pick)
    order = np.lexsort((soft, violated))  # stable: equal keys keep the candidate order

    def gripper2world(D: np.ndarray) -> np.ndarray:
        G = np.eye(4)
        G[:3, :3] = D @ R_pick
        G[:3, 3] = ctx.location_world
        return G

    n_checks = 0
    chosen = None
    for i in order:
        G = gripper2world(cands[i])
        if reachable is not None:
            if n_checks >= max_reachability_checks:
                break
            n_checks += 1
            if not reachable(G):
                continue
        chosen = (cands[i], G, True)
        break
    if chosen is None:  # nothing reachable: return the best-scoring orientation, flagged
        chosen = (cands[order[0]], gripper2world(cands[order[0]]), False)
        log.info("no reachable handover orientation among %d checked; returning the best unreachable one", n_checks)
    D, G, ok_reach = chosen
    _, res = _score(ctx, constraints, D, R_pick)
    plan = HandoverPlan(
        grasp=grasp_world,
        gripper2world=G,
        object2world=None,
        human_part=ctx.human_part,
        robot_part=robot_part,
        constraints=tuple(r.name for r in res),
    )
    return ConstrainedHandover(
        plan=plan, checks=tuple(res), feasible=ok_reach and all(r.satisfied for r in res), reachable=ok_reach,
        n_candidates=len(cands), n_reachability_checks=n_checks,
    )


def upright_axis_world(
    object_name: str,
    part_centers_world: Mapping[str, np.ndarray],
    part_axes_world: Mapping[str, np.ndarray] | None = None,
    part_extents: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """The object's up axis (its opening) in the world frame at pick time, from part geometry:

    * mug: the normal of the rim's ring -- the rim's thinnest PCA axis (``part_axes_world["rim"]``) when
      its extents (``part_extents["rim"]``, PCA order) show a flat ring (thinnest < half the middle one;
      a partly seen arc still spans its plane) -- signed from the body toward the rim; else rim center
      minus body center (biased when one view sees part of each; whether the mug stands or lies);
    * pan: the body's thinnest axis (``part_axes_world["body"]``, e.g. the last PCA axis), signed toward
      the handle (a pan's handle rises above the cooking surface's centre);
    * otherwise world +z (the object rests on its base).
    """
    z = np.array([0.0, 0.0, 1.0])
    c = {k: np.asarray(v, float) for k, v in part_centers_world.items()}
    if object_name == "mug" and "rim" in c and "body" in c and part_axes_world and "rim" in part_axes_world \
            and part_extents and "rim" in part_extents:
        e = np.asarray(part_extents["rim"], float)
        n = np.asarray(part_axes_world["rim"], float)
        if e[2] < 0.5 * e[1] and np.linalg.norm(n) > 1e-9:
            n = n / np.linalg.norm(n)
            return n if float(n @ (c["rim"] - c["body"])) >= 0 else -n
    if object_name == "mug" and "rim" in c and "body" in c:
        v = c["rim"] - c["body"]
        if np.linalg.norm(v) > 1e-4:
            return v / np.linalg.norm(v)
    if object_name == "pan" and part_axes_world and "body" in part_axes_world:
        n = np.asarray(part_axes_world["body"], float)
        n = n / np.linalg.norm(n)
        ref = (c["handle"] - c["body"]) if "handle" in c and "body" in c else z
        return n if float(n @ ref) >= 0 else -n
    return z


#: a body view whose normals are less cylinder-like than this is not used for the up axis: the share
#: of normals perpendicular to the axis, and the largest ratio of the two smallest eigenvalues of
#: their scatter (0 for a cylinder, 1 for a box's faces; single views of the mugs here: 0.01-0.74)
MIN_WALL_FRACTION = 0.6
MAX_EIGEN_RATIO = 0.8


@dataclass(frozen=True)
class ContainerAxis:
    """A mug's up axis (toward its opening) from its body's surface normals, and how it was signed."""

    up_world: np.ndarray
    wall_fraction: float
    sign_cue: str  # "inner wall", "outside bottom", "rim", or "none" (sign unknown: toward world +z)

    def to_dict(self) -> dict[str, Any]:
        return {"up_world": [round(float(v), 4) for v in self.up_world], "wall_fraction": round(self.wall_fraction, 3),
                "sign_cue": self.sign_cue}


def _within_outer_wall(X: np.ndarray, N: np.ndarray, a: np.ndarray, t: np.ndarray, slice_m: float = 0.01,
                       margin_m: float = 0.002, min_points: int = 10) -> np.ndarray:
    """Per point (``X`` relative to a point near the axis ``a``; ``t`` along it): whether it lies within
    the outer wall's radius in its ``slice_m`` slice along the axis (the whole wall's where a slice has
    too few wall points). The axis line is a robust circle fit (:func:`~llm_handover.core.geometry.robust_circle`) to the points
    across the axis whose normals are perpendicular to it -- a one-sided view's centroid is not on the
    axis; the outer wall is those points facing away from the fitted axis, its radius their median
    distance from it."""
    from llm_handover.core.geometry import plane_basis, robust_circle

    e1, e2 = plane_basis(a)
    xy = np.column_stack([X @ e1, X @ e2])
    side = np.abs(N @ a) < 0.2
    if side.sum() < 3 * min_points:
        return np.ones(len(X), bool)
    cen, _, _ = robust_circle(xy[side])  # a handle's points beside the body are trimmed
    d = xy - cen
    r = np.linalg.norm(d, axis=1)
    n2 = np.column_stack([N @ e1, N @ e2])
    outer = side & ((n2 * d).sum(axis=1) > 0.5 * r)
    if outer.sum() < min_points:
        return np.ones(len(X), bool)
    k = np.floor((t - t.min()) / slice_m).astype(int)
    wall_r = np.full(int(k.max()) + 1, float(np.median(r[outer])))
    for b in np.unique(k[outer]):
        m = outer & (k == b)
        if m.sum() >= min_points:
            wall_r[b] = float(np.median(r[m]))
    return r <= wall_r[k] + margin_m


def _end_face_sign(t: np.ndarray, na: np.ndarray, rn: np.ndarray, min_points: int = 30) -> float:
    """The sign toward the opening from the end face seen inside the wall (see :func:`container_axis_world`):
    minus the sign of the face points' median position along the axis; 0 when too few face points. ``t``
    positions along the axis (from the centroid), ``na`` normals' axis components, ``rn`` distances from it."""
    side = np.abs(na) < 0.2
    if side.sum() < min_points:
        return 0.0
    face = (np.abs(na) > 0.85) & (rn < 0.6 * float(np.median(rn[side])))
    if face.sum() < min_points:
        return 0.0
    return -float(np.sign(np.median(t[face])))


def container_axis_world(
    points_world: np.ndarray,
    normals_world: np.ndarray,
    rim_center_world: np.ndarray | None = None,
    body_center_world: np.ndarray | None = None,
    min_wall_fraction: float = MIN_WALL_FRACTION,
    axis_hint_world: np.ndarray | None = None,
) -> ContainerAxis | None:
    """The up axis of an open cylindrical container (a mug's body, handle points excluded) from one view.

    The axis is :func:`~llm_handover.core.geometry.cylinder_axis_with_end_faces` (the normals' cylinder
    axis, robust to a flat bottom or opening in view); None when the view is
    not cylinder-like enough (wall fraction below ``min_wall_fraction`` or eigenvalue ratio above
    ``MAX_EIGEN_RATIO``). Unlike the rim-ring normal of
    :func:`upright_axis_world` it does not need the rim segmented, which fails for most lying mugs. The
    sign (toward the opening), from the first cue present:

    1. **inner wall**: points within the wall's radius whose normal (oriented toward the camera) points
       toward the axis are the inside seen through the opening, so they lie toward the open end;
    2. **outside bottom**: with no inside in view, the flat faces across the axis are the closed bottom,
       whose outward normal points away from the opening;
    3. **rim**: the perceived rim's centre lies toward the opening from the body's;
    4. none: the sign that points up (a standing container).

    ``axis_hint_world``: an axis from elsewhere (e.g. the table normal for a container standing on it)
    for views whose normals are too noisy to give one (real depth): then it is signed by the **end face**
    when one is seen well inside the wall (at least 30 points facing along the axis within 0.6 of the
    wall's radius: the inner floor seen through the opening, or the outside of a closed bottom -- either
    way the closed end, so the opening lies away from it; sign cue ``"end face (hinted axis)"``), else by
    the inner-wall cue (``"inner wall (hinted axis)"``), else None. The end face comes first because a
    steep view down into a cup sees its inner wall from the rim to the floor, whose points then straddle
    the centroid (the real capture mug_2: their median 0.2-0.9 mm from it, signed either way by which
    points the handle mask took).
    """
    from llm_handover.core.geometry import cylinder_axis_with_end_faces

    P = np.asarray(points_world, float).reshape(-1, 3)
    N = np.asarray(normals_world, float).reshape(-1, 3)
    if len(P) != len(N):
        raise InputError(f"{len(P)} points but {len(N)} normals; give one normal per point")
    if len(P) < 50:
        return None
    N = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-12)
    a, wall, ratio, _ = cylinder_axis_with_end_faces(N)
    hinted = wall < min_wall_fraction or ratio > MAX_EIGEN_RATIO
    if hinted:
        if axis_hint_world is None or np.linalg.norm(axis_hint_world) < 1e-9:
            return None
        a = np.asarray(axis_hint_world, float) / np.linalg.norm(axis_hint_world)
        wall = float(np.mean(np.abs(N @ a) < 0.2))
    c = P.mean(axis=0)
    t = (P - c) @ a
    na = N @ a
    radial = (P - c) - np.outer(t, a)
    rn = np.linalg.norm(radial, axis=1)
    # the inside is seen within the outer wall's radius at the same place along the axis; points beyond
    # it whose normals face the axis are not inside but something next to the body (the inner side of a
    # handle that the part mask missed: a lying mug's handle under its body had signed the axis toward
    # the bottom, presenting the mug upside down). A flared rim's inside stays within its own slice's wall.
    inner = ((N * radial).sum(axis=1) < -0.5 * rn) & (np.abs(na) < 0.5) & (rn > 0.01)
    if inner.sum() >= 30:
        inner &= _within_outer_wall(P - c, N, a, t)
    inner_sign = float(np.sign(np.median(t[inner]))) if inner.sum() >= 30 else 0.0
    if hinted:
        end_sign = _end_face_sign(t, na, rn)
        if end_sign:
            return ContainerAxis(a * end_sign, wall, "end face (hinted axis)")
        return ContainerAxis(a * inner_sign, wall, "inner wall (hinted axis)") if inner_sign else None
    disc = np.abs(na) > 0.85
    if inner_sign:
        sign, cue = inner_sign, "inner wall"
    elif disc.sum() >= 10 and np.mean(na[disc]) != 0:
        sign, cue = -float(np.sign(np.mean(na[disc]))), "outside bottom"
    elif rim_center_world is not None and body_center_world is not None and \
            abs(float((np.asarray(rim_center_world) - np.asarray(body_center_world)) @ a)) > 1e-4:
        sign, cue = float(np.sign((np.asarray(rim_center_world) - np.asarray(body_center_world)) @ a)), "rim"
    else:
        sign, cue = (1.0 if a[2] >= 0 else -1.0), "none"
    return ContainerAxis(a * sign, wall, cue)


def perceived_up_axis(
    object_name: str,
    part_geometries_world: Mapping[str, Any],
    points_world: np.ndarray | None = None,
    normals_world: np.ndarray | None = None,
    exclude_points_world: np.ndarray | None = None,
    table_normal_world: np.ndarray | None = None,
    snap_to_table_deg: float = 30.0,
) -> tuple[ContainerAxis | None, np.ndarray | None]:
    """The up axis a container is planned with, from what was perceived (world frame, at pick time):
    ``(container axis or None, up axis or None)``.

    For a cylindrical container (a mug) with points and normals: :func:`container_axis_world` on the
    points minus ``exclude_points_world`` (its handle), with the parts' axis as the hint for noisy
    normals -- snapped to ``table_normal_world`` when within ``snap_to_table_deg`` of it (a container on
    a table stands, is upside down or lies). Otherwise, or when that finds nothing, the parts' rule
    :func:`upright_axis_world`. ``(None, None)`` for a class that is not a container."""
    if object_name not in CONTAINER_CLASSES:
        return None, None
    geoms = {n: g for n, g in part_geometries_world.items() if n != "object"}
    axes, extents = part_axes_and_extents(geoms)
    parts_up = upright_axis_world(object_name, {n: np.asarray(g.center, float) for n, g in geoms.items()},
                                  axes or None, extents or None)
    container = None
    if object_name in CYLINDRICAL_CONTAINERS and points_world is not None and normals_world is not None:
        P = np.asarray(points_world, float).reshape(-1, 3)
        N = np.asarray(normals_world, float).reshape(-1, 3)
        if exclude_points_world is not None and len(exclude_points_world):
            from scipy.spatial import cKDTree

            d, _ = cKDTree(np.asarray(exclude_points_world, float).reshape(-1, 3)).query(P, k=1)
            P, N = P[d > 1e-6], N[d > 1e-6]
        hint = parts_up
        if table_normal_world is not None and np.linalg.norm(table_normal_world) > 1e-9:
            n = np.asarray(table_normal_world, float) / np.linalg.norm(table_normal_world)
            if abs(float(n @ hint)) >= np.cos(np.radians(snap_to_table_deg)):
                hint = n
        rim, body = geoms.get("rim"), geoms.get("body")
        container = container_axis_world(
            P, N, rim_center_world=None if rim is None else np.asarray(rim.center, float),
            body_center_world=None if body is None else np.asarray(body.center, float), axis_hint_world=hint,
        )
    return container, (np.asarray(container.up_world, float) if container is not None else parts_up)


def part_axes_and_extents(part_geometries: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Each part's thinnest PCA axis and its PCA extents (from ``PartGeometry.obb_rotation`` /
    ``obb_extent``), the inputs :func:`upright_axis_world` takes besides the centres."""
    axes = {n: np.asarray(g.obb_rotation)[:, 2] for n, g in part_geometries.items() if hasattr(g, "obb_rotation")}
    extents = {n: np.asarray(g.obb_extent) for n, g in part_geometries.items() if hasattr(g, "obb_extent")}
    return axes, extents


def with_checks_as_names(plan: HandoverPlan, checks: Sequence[ConstraintResult]) -> HandoverPlan:
    """``plan`` whose ``constraints`` field lists the evaluated constraint names (for the JSON output)."""
    return replace(plan, constraints=tuple(c.name for c in checks))
