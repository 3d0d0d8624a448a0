"""Stage 6 -- the handover pose, the paper's rule.

The gripper brings its grasp centre to a fixed handover position. The orientation rotates the object
(rigid in the gripper) so that the axis from the robot grasp to the human grasp part points along the
robot base's axis toward the human: the human part is presented to the person. The one free rotation,
about that axis, is chosen so that the wrist (gripper -z) points back toward the robot base (the hand
is not between the object and the person). Positions and the robot base pose are configuration
(:class:`HandoverConfig`, world frame, z up, table top at z = 0).

With ``constraints=True`` and the part geometry, the task-aware orientation search of
:mod:`llm_handover.handover.constraints` (upright containers, sharp parts away, human part facing)
is used instead; it contains the paper's rule as its first candidate family.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from llm_handover.core.transforms import check_transform, matrix_from_axis_angle, rotation_between
from llm_handover.core.types import Grasp, HandoverPlan
from llm_handover.errors import InputError

log = logging.getLogger(__name__)


def _vec3(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be 3 finite numbers (metres, world frame), got {v!r}")
    return a


def _default_base() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [-0.45, 0.0, 0.0]
    return T


@dataclass(frozen=True)
class HandoverConfig:
    """Where the handover happens (world frame, metres).

    ``handover_position``: where the grasp centre goes. ``human_position``: the person's receiving
    hand. ``robot_base2world``: the robot base pose; the base axis toward the human is the horizontal
    direction from the base origin to ``human_position``. ``n_roll``: rotations about that axis tried.
    """

    handover_position: tuple[float, float, float] = (0.05, 0.0, 0.30)
    human_position: tuple[float, float, float] = (0.65, 0.0, 0.30)
    robot_base2world: np.ndarray = field(default_factory=_default_base)
    n_roll: int = 36

    def __post_init__(self) -> None:
        object.__setattr__(self, "handover_position", tuple(_vec3(self.handover_position, "handover_position")))
        object.__setattr__(self, "human_position", tuple(_vec3(self.human_position, "human_position")))
        object.__setattr__(self, "robot_base2world", np.array(check_transform(self.robot_base2world, "robot_base2world")))
        if int(self.n_roll) < 1:
            raise InputError(f"n_roll must be >= 1, got {self.n_roll}")
        if np.linalg.norm(self.base_to_human()) < 1e-6:
            raise InputError("human_position is straight above the robot base; the base axis toward the human is undefined")

    def base_to_human(self) -> np.ndarray:
        d = np.asarray(self.human_position) - self.robot_base2world[:3, 3]
        d[2] = 0.0
        return d

    @property
    def direction(self) -> np.ndarray:
        """Unit horizontal robot-base axis toward the human."""
        d = self.base_to_human()
        return d / np.linalg.norm(d)


def paper_rotation(axis_world: np.ndarray, direction: np.ndarray, R_pick: np.ndarray, wrist_target: np.ndarray,
                   n_roll: int = 36) -> np.ndarray:
    """Object rotation ``D`` (world) with ``D @ axis_world`` along ``direction``, rolled about it so the
    gripper's -z (``D @ R_pick``) points as closely as possible at ``wrist_target`` (a direction)."""
    D0 = rotation_between(axis_world, direction) if np.linalg.norm(axis_world) > 1e-9 else np.eye(3)
    best, best_c = D0, -np.inf
    for psi in np.linspace(0.0, 2 * np.pi, n_roll, endpoint=False):
        D = matrix_from_axis_angle(direction, psi) @ D0
        c = float(-(D @ R_pick)[:, 2] @ wrist_target)
        if c > best_c + 1e-12:
            best, best_c = D, c
    return best


def handover_pose(
    grasp_world: Grasp,
    human_part_center_world: Any,
    robot_grasp_center_world: Any,
    config: HandoverConfig = HandoverConfig(),
    *,
    object_name: str = "",
    part_geometries: Mapping[str, Any] | None = None,
    human_part: str = "",
    robot_part: str = "",
    constraints: bool = False,
    reachable: Callable[[np.ndarray], bool] | None = None,
    object2world: np.ndarray | None = None,
    up_world: np.ndarray | None = None,
) -> HandoverPlan:
    """The handover pose for a world-frame grasp.

    ``human_part_center_world``: centre of the human grasp part at pick time; ``robot_grasp_center_world``:
    the robot grasp point (usually ``grasp_world.center``). ``object2world``: the object's pose at pick
    time, to report where it ends up. ``constraints=True`` (with ``part_geometries`` and ``human_part``)
    uses the task-aware search of :mod:`.constraints`; ``reachable(gripper2world) -> bool`` filters
    orientations there. ``up_world``: the object's up axis when known from elsewhere (a mug's body normals,
    :func:`.constraints.container_axis_world`); else :func:`.constraints.upright_axis_world` from the parts.
    """
    if not isinstance(grasp_world, Grasp):
        raise InputError(f"grasp_world must be a Grasp, got {type(grasp_world).__name__}")
    if grasp_world.frame != "world":
        raise InputError(f"grasp_world.frame is {grasp_world.frame!r}; transform the grasp with cam2world first")
    hc = _vec3(human_part_center_world, "human_part_center_world")
    rc = _vec3(robot_grasp_center_world, "robot_grasp_center_world")
    G_pick = np.asarray(grasp_world.pose)
    R_pick = G_pick[:3, :3]
    p_h = np.asarray(config.handover_position)

    if constraints and part_geometries and human_part:
        from llm_handover.handover.constraints import (
            HandoverContext,
            constrained_handover_pose,
            part_axes_and_extents,
            upright_axis_world,
        )

        centers = {n: np.asarray(getattr(g, "center", g), float) for n, g in part_geometries.items()}
        centers.setdefault(human_part, hc)
        # thinnest PCA axis of each part (a pan body's normal, a mug rim's ring normal) and its extents
        axes, extents = part_axes_and_extents(part_geometries)
        try:
            ctx = HandoverContext(
                object_name=object_name, grasp2world=G_pick, part_centers_world=centers, human_part=human_part,
                location_world=p_h, receive_world=np.asarray(config.human_position),
                robot_base_world=config.robot_base2world[:3, 3],
                up_world=(_vec3(up_world, "up_world") if up_world is not None
                          else upright_axis_world(object_name, centers, axes or None, extents or None)),
            )
            res = constrained_handover_pose(grasp_world, ctx, reachable=reachable, robot_part=robot_part)
            plan = res.plan
            if object2world is not None:
                plan = HandoverPlan(grasp=plan.grasp, gripper2world=plan.gripper2world,
                                    object2world=plan.gripper2world @ np.linalg.inv(G_pick) @ object2world,
                                    human_part=plan.human_part, robot_part=plan.robot_part,
                                    constraints=plan.constraints)
            return plan
        except InputError as e:
            log.warning("task-aware handover constraints not applicable (%s); using the paper's rule", e)

    d = config.direction
    wrist_target = config.robot_base2world[:3, 3] + np.array([0.0, 0.0, 0.35]) - p_h
    wrist_target /= np.linalg.norm(wrist_target)
    D = paper_rotation(hc - rc, d, R_pick, wrist_target, config.n_roll)
    G = np.eye(4)
    G[:3, :3] = D @ R_pick
    G[:3, 3] = p_h
    obj2w = None if object2world is None else G @ np.linalg.inv(G_pick) @ check_transform(object2world, "object2world")
    return HandoverPlan(grasp=grasp_world, gripper2world=G, object2world=obj2w, human_part=human_part,
                        robot_part=robot_part, constraints=("paper_axis_rule",))
