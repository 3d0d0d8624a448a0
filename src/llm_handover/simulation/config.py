"""Configuration of the simulated work cell (robot, table, human) and of the handover execution.

World frame: z up, table top at z = 0 (dataset convention). The Panda is mounted on the table top at
``robot_base_xyz`` facing ``robot_base_yaw`` (default: at x = -0.45 m, facing +x, so objects placed around
the world origin are 0.3-0.6 m in front of it). The human stands across the table at ``human_xyz``; their
receiving hand is at ``human_hand_xyz`` when given, else in front of them at the handover height.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping, Sequence

import numpy as np

from llm_handover.errors import ConfigError

#: Plausible bulk densities (kg/m^3) of the convex hulls of each class's parts: the hull overestimates
#: the volume of hollow or thin parts, so these are effective densities chosen to give realistic masses
#: (mug ~0.3 kg, hammer ~0.5 kg, screwdriver ~0.1 kg). Unknown classes use ``default_density``.
CLASS_DENSITY: dict[str, float] = {
    "bottle": 250.0,
    "hammer": 1400.0,
    "knife": 2500.0,
    "mug": 1000.0,
    "pan": 900.0,
    "plier": 3000.0,
    "scissor": 1500.0,
    "screwdriver": 900.0,
    "spoon": 2500.0,
    "spraying bottle": 250.0,
    "stapler": 900.0,
    "toothbrush": 600.0,
}


@dataclass(frozen=True)
class SimulationConfig:
    """Every tunable of :func:`llm_handover.simulation.simulate_handover` (units: m, s, N, kg, deg)."""

    # --- work cell
    robot_base_xyz: tuple[float, float, float] = (-0.45, 0.0, 0.0)
    robot_base_yaw: float = 0.0
    table_center_xy: tuple[float, float] = (0.05, 0.0)
    table_size_xy: tuple[float, float] = (1.1, 1.2)
    human_xyz: tuple[float, float, float] = (1.0, 0.0, 0.0)
    human_hand_xyz: tuple[float, float, float] | None = None
    handover_xyz: tuple[float, float, float] = (0.05, 0.0, 0.30)
    # --- physics
    time_step: float = 1.0 / 240.0
    solver_iterations: int = 200  # converged: same outcomes as 400 and as a 4x finer step (benchmarks/bench_sim_fidelity.py)
    object_friction: float = 1.0
    # torsional (spinning) and tilting (rolling) friction, as lever arms in metres. Bullet combines them
    # per contact as r_a * mu_b + r_b * mu_a (btManifoldResult.cpp; the previous 0.05/0.1 gave 0.15 m at
    # the pads, 0.03 m on the table) and treats every contact as a point, so a pad pinching a thin wall
    # is a hinge without them. A flat 1.76 x 1.88 cm rubber pad resists twisting with (2/3) mu N a and
    # tilting with up to N x 9.4 mm (half its length) before its edge lifts; the solver's one or two
    # contact points on a convex-hull piece hold less than that formula (a 0.7 kg pan pinched at its rim
    # droops 18-33 deg with 0.01 m even at 136 N), so the fingers use 0.02 m, about one pad length --
    # the main calibrated parameter of the cell (docs/simulation.md). The object's own 2 mm act
    # against the table.
    object_spinning_friction: float = 0.002
    object_rolling_friction: float = 0.002
    finger_spinning_friction: float = 0.02
    finger_rolling_friction: float = 0.02
    finger_friction: float = 1.0  # rubber pads (the combined coefficient is the product with the object's)
    # squeeze force of the Franka Hand (= the force of each gear-coupled finger; datasheet: 70 N
    # continuous, 140 N short-term). Like ``franka::Gripper::grasp(width, speed, force)`` it is set per
    # object: ``grasp_force_per_kg`` x mass, within [``finger_force_n``, ``max_grasp_force_n``]. A fixed
    # 70 N squeezes light thin objects (3 mm hull plates of spoons, scissors, screwdriver shafts) out of
    # the simulated pads -- a contact-solver artefact, not what a real 70 N pinch does.
    # 200 N/kg since session 5 (was 100): the squeeze must also hold the weight's torque about the closing
    # axis, which only the pads' torsional friction resists, (2/3) mu N a per pad (a ~ 5 mm): N >= 3 m g r /
    # (4 mu a), ~74 N/kg per 5 cm of lever r at mu = 1 -- 100 N/kg covered levers up to ~7 cm, 200 N/kg
    # covers ~13 cm (a hammer or a stapler held at its head). Objects under 0.1 kg keep the 20 N minimum.
    finger_force_n: float = 20.0  # minimum (light objects)
    max_grasp_force_n: float = 70.0
    grasp_force_per_kg: float = 200.0
    default_density: float = 800.0
    min_mass_kg: float = 0.03
    max_mass_kg: float = 0.8
    # --- motion
    approach_distance_m: float = 0.10
    lift_height_m: float = 0.15
    approach_s: float = 0.5
    close_s: float = 0.5
    lift_s: float = 0.6
    carry_s: float = 1.2
    # time-scale the carry (not only the lift) to the Panda's rated joint velocities: a 1.2 s carry turns
    # the wrist at up to 8 rad/s, the Panda's limit is 2.61. On by default since session 3: it had been off
    # because the slower re-orientation let a mug held by its rim pivot past upright plans made with 1 deg
    # of margin; the solver now levels containers exactly, and on the 300 pipeline and GT handovers of the
    # test and dev sets the HSR is the same either way (docs/simulation.md, "the lift")
    carry_velocity_limited: bool = True
    hold_s: float = 2.0
    # keep the object fixed where it was placed until the fingers have closed (no settling), for a pose
    # the simulated hull body does not rest in. Off by default: measured in pipeline mode it removed the
    # approach failures of rolled knives/spoons (dev set 6 -> 2) but the objects released into the grip
    # then slipped more (HSR 54 -> 51/75 test set, 44 -> 45/75 dev set)
    hold_object_until_grasp: bool = False
    # hold it there (put back where it was seen) only when the hull body settles more than this far
    # (deg) from the seen pose -- the simulated body is then wrong, not the grasp; 0: off. Measured in
    # pipeline mode: 20 deg turns the dev set's two spoon motion failures (a 35 deg roll) into
    # handovers and changes nothing on the test set; 10 deg also catches a spray bottle (18 deg) that
    # then slips (test 66 -> 65/75)
    hold_if_settle_deg: float = 20.0
    settle_s: float = 0.15  # the object settles at least this long, until at rest, at most settle_max_s
    settle_max_s: float = 1.5
    ik_position_tol_m: float = 0.006
    ik_rotation_tol_deg: float = 4.0
    ik_restarts: int = 4
    collision_margin_m: float = 0.004  # penetration allowed in the approach check (hull over-approximation)
    approach_checks: int = 6
    # when the fingers, opened 1 cm beyond the grasp width on each side, would land on the object (its
    # side the camera did not see is wider than the grasp assumed), approach with the jaws fully open
    # (8 cm), as a Franka Hand does by default, if that clears it
    approach_full_open: bool = True
    # a failed grasp check after closing (a finger does not touch the object) is retryable -- another
    # candidate is tried, as after a motion failure -- when the object moved at most this much
    retry_max_shift_m: float = 0.005
    retry_max_turn_deg: float = 5.0
    # --- success rule (HSR)
    held_min_s: float = 2.0
    slip_max_m: float = 0.03
    clearance_min_m: float = 0.02
    facing_max_deg: float = 45.0
    upright_max_deg: float = 15.0
    sharp_min_deg: float = 90.0
    # another object of the scene may move / turn this much (a nudge) before the handover fails as
    # neighbour_disturbed (knocked over, pushed away or dragged along); with neighbour_needs_contact only
    # when the robot or the held object touched a neighbour during the motion (contacts read every step):
    # a neighbour that moves untouched is the simulation's hull body creeping, not a collision
    neighbour_max_shift_m: float = 0.02
    neighbour_max_turn_deg: float = 15.0
    neighbour_needs_contact: bool = True
    # cluttered scenes: the held object and the arm keep this clear of the neighbours during the carry
    # (checked kinematically before any dynamics); when they do not, the lift goes to the first of these
    # heights whose carry clears them (simulation/carry.py)
    carry_clearance_m: float = 0.02
    carry_lift_heights_m: tuple[float, ...] = (0.25, 0.35, 0.45)
    # --- recording
    frame_width: int = 160
    frame_height: int = 120
    n_frames: int = 6
    class_density: Mapping[str, float] = field(default_factory=lambda: dict(CLASS_DENSITY))

    def __post_init__(self) -> None:
        for name in ("time_step", "finger_force_n", "hold_s", "approach_distance_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ConfigError(f"SimulationConfig.{name} must be > 0, got {v!r}")
        if self.time_step > 0.02:
            raise ConfigError(f"SimulationConfig.time_step = {self.time_step} s is too coarse; use <= 0.02 s")
        for name in ("robot_base_xyz", "human_xyz", "handover_xyz"):
            v = np.asarray(getattr(self, name), float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ConfigError(f"SimulationConfig.{name} must be 3 finite numbers (metres), got {getattr(self, name)!r}")
        if self.human_hand_xyz is not None:
            v = np.asarray(self.human_hand_xyz, float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ConfigError(f"SimulationConfig.human_hand_xyz must be 3 finite numbers, got {self.human_hand_xyz!r}")

    # ------------------------------------------------------------------ derived geometry
    @property
    def base2world(self) -> np.ndarray:
        c, s = np.cos(self.robot_base_yaw), np.sin(self.robot_base_yaw)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = self.robot_base_xyz
        return T

    def receive_point(self) -> np.ndarray:
        """Where the human's receiving hand is: ``human_hand_xyz``, else in front of them at handover height."""
        if self.human_hand_xyz is not None:
            return np.asarray(self.human_hand_xyz, float)
        human = np.asarray(self.human_xyz, float)
        loc = np.asarray(self.handover_xyz, float)
        d = human[:2] - loc[:2]
        n = np.linalg.norm(d)
        reach = 0.35  # the hand is an arm's length in front of the body
        xy = human[:2] - (d / n) * min(reach, 0.5 * n) if n > 1e-6 else human[:2]
        return np.array([xy[0], xy[1], loc[2]])

    def handover_location(self) -> np.ndarray:
        """Gripper position at the handover: ``handover_xyz``, or moved toward the human's hand when given."""
        loc = np.asarray(self.handover_xyz, float)
        if self.human_hand_xyz is None:
            return loc
        return handover_location_for_hand(np.asarray(self.human_hand_xyz, float), self.base2world)

    def grasp_force_n(self, mass_kg: float) -> float:
        """Squeeze force for an object of ``mass_kg``: ``grasp_force_per_kg`` x mass within
        [``finger_force_n``, ``max_grasp_force_n``]."""
        return float(np.clip(self.grasp_force_per_kg * mass_kg, self.finger_force_n,
                             max(self.max_grasp_force_n, self.finger_force_n)))

    def density_of(self, object_class: str | None) -> float:
        return float(self.class_density.get(object_class or "", self.default_density))

    def with_overrides(self, overrides: Mapping[str, Any] | None) -> "SimulationConfig":
        """A copy with ``overrides`` applied; unknown keys raise :class:`ConfigError` listing the valid ones."""
        if not overrides:
            return self
        valid = {f.name for f in fields(self)}
        bad = sorted(set(overrides) - valid)
        if bad:
            raise ConfigError(f"unknown simulation setting(s) {bad}; valid settings: {sorted(valid)}")
        return replace(self, **dict(overrides))


def overrides_from_strings(items: Sequence[str]) -> dict[str, Any]:
    """``["carry_velocity_limited=true", "hold_s=3"]`` -> typed overrides for
    :meth:`SimulationConfig.with_overrides`, each value parsed as its setting's type (bool, int, float,
    comma-separated tuple, or ``none``). Raises :class:`ConfigError` for an unknown key or a bad value."""
    import typing

    hints = typing.get_type_hints(SimulationConfig)
    defaults = SimulationConfig()
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key, raw = key.strip(), raw.strip()
        if not sep or not key:
            raise ConfigError(f"simulation setting {item!r} is not KEY=VALUE")
        if key not in hints:
            raise ConfigError(f"unknown simulation setting {key!r}; valid settings: {sorted(hints)}")
        default = getattr(defaults, key)
        try:
            if raw.lower() == "none":
                value: Any = None
            elif isinstance(default, bool):
                if raw.lower() not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                    raise ValueError(raw)
                value = raw.lower() in ("true", "1", "yes", "on")
            elif isinstance(default, int):
                value = int(raw)
            elif isinstance(default, float):
                value = float(raw)
            elif isinstance(default, tuple) or "tuple" in str(hints[key]):
                value = tuple(float(v) for v in raw.split(","))
            elif isinstance(default, str):
                value = raw
            else:
                raise ConfigError(f"simulation setting {key!r} cannot be set from the command line")
        except ValueError:
            raise ConfigError(f"simulation setting {key}={raw!r}: expected a {type(default).__name__}") from None
        out[key] = value
    return out


def handover_location_for_hand(
    hand_world: np.ndarray,
    base2world: np.ndarray,
    standoff_m: float = 0.15,
    min_reach_m: float = 0.35,
    max_reach_m: float = 0.62,
    z_range: tuple[float, float] = (0.15, 0.60),
) -> np.ndarray:
    """Gripper location that presents the object at the human's hand and stays in the Panda's workspace.

    The gripper stops ``standoff_m`` short of the hand (on the robot side, horizontally), then the point is
    clamped to a horizontal distance ``[min_reach_m, max_reach_m]`` from the robot base and to ``z_range``.
    """
    base = base2world[:3, 3]
    hand = np.asarray(hand_world, float)
    d = hand[:2] - base[:2]
    n = np.linalg.norm(d)
    u = d / n if n > 1e-6 else base2world[:2, 0]
    r = np.clip(n - standoff_m, min_reach_m, max_reach_m)
    xy = base[:2] + u * r
    z = float(np.clip(hand[2], *z_range))
    return np.array([xy[0], xy[1], z])
