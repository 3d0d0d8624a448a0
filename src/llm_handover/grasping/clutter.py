"""Grasps among neighbours: what the generator sees of the other objects, and where it samples again.

Applied only when grounding saw more than one object on the table (one object: nothing changes).

* **The neighbours' unseen volume** (:func:`neighbour_occupancy`). The camera sees the near side of every
  other object; a hand planned against those points alone may close onto a neighbour's hidden back.
  Conservatively, each visible neighbour point stands for the ray behind it: the points are extruded
  away from the camera along their view rays by ``hidden_depth_m`` (cut at the table), the extrusion's
  shell only (:func:`llm_handover.core.geometry.extrude_along_view`). The approach, closing-finger and
  lift checks then see that volume. The test of "another object lies on the target"
  (grasping.lift) keeps the visible points: an extruded neighbour behind the target is not on it.
* **Re-sampling on the robot's part** (:func:`needs_robot_part_grasps`). The neighbours' points remove
  candidates; when fewer than ``robot_part_min`` of the remaining ones lie off the person's part, the
  sampler runs once more with its seeds on the points of the other parts (a planner re-samples where it
  needs grasps), and those join the pool.
* **The lift** (grasping.lift): candidates whose lift (the held object and the closed hand swept along the
  first path that clears the neighbours) hits a neighbour are removed; each kept one has its lift path.

:class:`ClutterGrasps` is that path as one object -- the occupancy, the sampler's larger candidate budget
(``grasping.clutter_max_checked``), the lift filter, the re-sampling and the diversity step's
regenerations -- used by the pipeline and by ``eval grasps``' ground-truth half alike.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from llm_handover.core.geometry import extrude_along_view
from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import ConfigError, NoFeasibleGraspError, TargetCoveredError

if TYPE_CHECKING:  # grasping.config imports this module
    from llm_handover.grasping.config import GraspingConfig
    from llm_handover.grasping.lift import LiftCheck

log = logging.getLogger(__name__)

#: the re-sampling run's seed is the run's seed plus this (the diversity step's regenerations add 1000 k)
RESAMPLE_SEED_OFFSET = 500


@dataclass(frozen=True)
class ClutterGraspConfig:
    """Grasping with several objects on the table (metres). ``hidden_depth_m``: the neighbours' visible
    points extruded this far behind themselves along the view rays (0: off); ``hidden_step_m`` the
    extrusion's spacing; ``voxel_m`` the occupancy's voxel size. ``robot_part_min``: re-sample on the
    parts other than the person's when fewer pool candidates than this lie there (0: off);
    ``robot_part_samples`` seeds of that run."""

    hidden_depth_m: float = 0.03
    hidden_step_m: float = 0.006
    voxel_m: float = 0.005
    robot_part_min: int = 5
    robot_part_samples: int = 64
    # a pool grasp counts for the robot's part only this far from the person's part (the metric's and the
    # selection's 2 cm: a grasp at the parts' border leaves the person nothing to hold)
    robot_part_clear_m: float = 0.02
    # the re-sampling's hand orientations (more than the first run's: the neighbours block some approaches)
    robot_part_tilts_deg: tuple[float, ...] = (0.0, -35.0, 35.0)
    robot_part_axial_tilts_deg: tuple[float, ...] = ()
    robot_part_rolls_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0)

    def generator_options(self) -> dict:
        """The antipodal options of the re-sampling run (besides its seeds)."""
        return {"n_samples": self.robot_part_samples, "tilts_deg": self.robot_part_tilts_deg,
                "axial_tilts_deg": self.robot_part_axial_tilts_deg, "rolls_deg": self.robot_part_rolls_deg}

    def __post_init__(self) -> None:
        for name in ("hidden_depth_m", "hidden_step_m", "voxel_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0 or (name != "hidden_depth_m" and v == 0):
                raise ConfigError(f"grasping.clutter.{name} = {v!r}; use a positive distance in metres")
        if self.robot_part_min < 0 or self.robot_part_samples < 1:
            raise ConfigError(f"grasping.clutter: robot_part_min = {self.robot_part_min} must be >= 0 and "
                              f"robot_part_samples = {self.robot_part_samples} >= 1")


def neighbour_occupancy(scene_points_cam: np.ndarray, table: TablePlane | None,
                        config: ClutterGraspConfig = ClutterGraspConfig()) -> np.ndarray:
    """The neighbours' visible points (camera frame, camera at the origin) plus their unseen volume
    behind them, ``config.hidden_depth_m`` along the view rays, above ``table``; voxel means."""
    P = np.asarray(scene_points_cam, float).reshape(-1, 3)
    if not len(P) or config.hidden_depth_m <= 0:
        return P
    return extrude_along_view(P, config.hidden_depth_m, step_m=config.hidden_step_m, table=table,
                              voxel_m=config.voxel_m)


def _points_by_side(part_points_cam: Mapping[str, np.ndarray], human_part: str | None
                    ) -> tuple[np.ndarray | None, np.ndarray]:
    """(the person's part's points or None, every other part's points or (0, 3)); ``a+b`` names both
    parts, and without a human part there is no other side either."""
    human = set(human_part.split("+")) if human_part else set()
    pts = {n: np.asarray(p, float).reshape(-1, 3) for n, p in part_points_cam.items() if len(p)}
    mine = [p for n, p in pts.items() if n in human]
    other = [p for n, p in pts.items() if n not in human]
    return (np.vstack(mine) if mine else None), (np.vstack(other) if other and human else np.zeros((0, 3)))


def off_part_points(part_points_cam: Mapping[str, np.ndarray], human_part: str | None) -> np.ndarray:
    """The points of every part other than the person's (``a+b``: neither); (0, 3) when none."""
    return _points_by_side(part_points_cam, human_part)[1]


def needs_robot_part_grasps(pool: Sequence[Grasp], preferred: Callable[[Sequence[Grasp]], np.ndarray] | None,
                            config: ClutterGraspConfig = ClutterGraspConfig(),
                            human_points: np.ndarray | None = None) -> bool:
    """Whether fewer than ``robot_part_min`` of ``pool`` lie off the person's part (``preferred``, the
    mask of :func:`llm_handover.selection.off_part_mask`; None: no human part, nothing to do) and, given
    ``human_points``, at least ``robot_part_clear_m`` from them."""
    if preferred is None or config.robot_part_min <= 0:
        return False
    if not len(pool):
        return True
    ok = np.asarray(preferred(list(pool)), bool)
    if human_points is not None and len(human_points) and config.robot_part_clear_m > 0:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(np.asarray(human_points, float).reshape(-1, 3)).query(np.array([g.center for g in pool]))
        ok &= d >= config.robot_part_clear_m
    return int(np.count_nonzero(ok)) < config.robot_part_min


def with_robot_part_grasps(pool: Sequence[Grasp], preferred: Callable[[Sequence[Grasp]], np.ndarray] | None,
                           part_points_cam: Mapping[str, np.ndarray], human_part: str | None,
                           generate_on: Callable[[np.ndarray], Sequence[Grasp]],
                           config: ClutterGraspConfig = ClutterGraspConfig()) -> tuple[list[Grasp], int]:
    """``pool`` plus, when :func:`needs_robot_part_grasps`, the grasps of ``generate_on(seed_points)`` -- the
    caller's sampler (same checks as the pool's) seeded on :func:`off_part_points`. Returns the pool and how
    many grasps joined it (a sampler finding none adds none)."""
    out = list(pool)
    human_points, seeds = _points_by_side(part_points_cam, human_part)
    if not needs_robot_part_grasps(out, preferred, config, human_points):
        return out, 0
    if not len(seeds):
        return out, 0
    try:
        new = list(generate_on(seeds))
    except NoFeasibleGraspError as e:
        log.info("robot-part re-sampling found no grasp: %s", e)
        return out, 0
    log.info("robot-part re-sampling: %d grasps joined a pool of %d", len(new), len(out))
    return out + new, len(new)


class ClutterGrasps:
    """The grasp stage's candidate pool, with several objects on the table or one (then it is the plain
    sampler: no occupancy, no lift check, no re-sampling -- single-object results are unchanged).

    ``sample(seed, scene_points_cam, **options) -> GraspSet`` is the caller's sampler on its cloud (the
    pipeline's: its backend on the perceived or completed cloud; ``eval grasps``: the ground-truth points).
    ``scene_points_cam``: the other objects' visible points (camera frame, camera at the origin);
    ``object_points_cam``: the target's, for the lift check. ``several``: grounding saw more than one
    object; ``antipodal``: the sampler is the antipodal one (it takes ``max_checked`` and ``seed_points``).
    ``object_name`` given: a target with another object lying on it raises :class:`TargetCoveredError`
    at the first lift check when ``config.on_object_covered`` is ``"fail"`` (else logs)."""

    def __init__(self, sample: Callable[..., Any], table: TablePlane | None, object_points_cam: np.ndarray,
                 scene_points_cam: np.ndarray | None, config: GraspingConfig, several: bool, seed: int = 0,
                 antipodal: bool = True, object_name: str | None = None):
        self.sample, self.table, self.config, self.seed = sample, table, config, int(seed)
        self.object_points_cam = np.asarray(object_points_cam, float).reshape(-1, 3)
        self.visible_cam = None if scene_points_cam is None else np.asarray(scene_points_cam, float).reshape(-1, 3)
        self.several, self.antipodal, self.object_name = bool(several), bool(antipodal), object_name
        self.options: dict[str, Any] = {}
        if self.several and self.antipodal:  # the neighbours reject many: check more candidates
            self.options["max_checked"] = max(int(config.antipodal.max_checked), int(config.clutter_max_checked))
        self.obstacles_cam = self.visible_cam  # the points the hand must clear
        if self.several and self.visible_cam is not None and len(self.visible_cam):
            self.obstacles_cam = neighbour_occupancy(self.visible_cam, table, config.clutter)
        self.lift_check: LiftCheck | None = None  # the first lift check (the generated candidates')
        self._contacts: dict[int, int] = {}  # the held object's contacts per lift path (grasp-independent)
        self.n_resampled = 0

    @property
    def lifts(self) -> bool:
        """The lift check applies: several objects, a table, neighbour points, ``config.lift.enabled``."""
        return (self.several and self.config.lift.enabled and self.table is not None
                and self.visible_cam is not None and len(self.visible_cam) > 0)

    def generate(self, seed: int, **more: Any) -> Any:
        """The caller's sampler against the occupancy, with the clutter budget."""
        return self.sample(seed, self.obstacles_cam, **{**self.options, **more})

    def check(self, grasps: Sequence[Grasp]) -> LiftCheck | None:
        """The lift check (grasping.lift) of ``grasps`` -- each one's lift path -- or None when it does not
        apply; the hand and the held object against the occupancy, the cover test against the visible points."""
        if not self.lifts:
            return None
        from llm_handover.grasping.lift import check_lift

        return check_lift(list(grasps), self.object_points_cam, self.visible_cam, self.table, self.config.lift,
                          hand_obstacles=self.obstacles_cam, contacts_cache=self._contacts)

    def keep(self, grasps: Sequence[Grasp]) -> tuple[Grasp, ...]:
        """``grasps`` without those whose lift hits a neighbour (all of them when the lift check does not
        apply); the first call raises :class:`TargetCoveredError` for a covered target (see the class)."""
        chk = self.check(grasps)
        if chk is None:
            return tuple(grasps)
        first, self.lift_check = self.lift_check is None, chk if self.lift_check is None else self.lift_check
        if first and chk.covered and self.object_name is not None:
            obj = self.object_name
            msg = (f"another object lies on the {obj}: {chk.object_hits} of its points are on top of it, and "
                   f"lifting the {obj} would carry that object along; clear it first, or point at the object "
                   "on top (--target-pixel)")
            if self.config.on_object_covered == "fail":
                raise TargetCoveredError(msg, chk.object_hits)
            log.warning("%s", msg)
        log.info("lift check: %d of %d grasps clear the neighbours%s", 0 if chk.all_hit else len(chk.kept),
                 len(grasps), " (none does: all kept)" if chk.all_hit else "")
        return tuple(grasps[i] for i in chk.kept)

    def pool(self, gset: Any, preferred: Callable[[Sequence[Grasp]], np.ndarray] | None,
             part_points_cam: Mapping[str, np.ndarray], human_part: str | None) -> list[Grasp]:
        """The generated set's grasps that pass :meth:`keep`, plus (several objects, antipodal sampler)
        those of the re-sampling on the robot's part (:func:`with_robot_part_grasps`)."""
        pool = list(self.keep(gset.grasps))
        if self.several and self.antipodal:
            c_cfg = self.config.clutter
            pool, self.n_resampled = with_robot_part_grasps(
                pool, preferred, part_points_cam, human_part,
                lambda seeds: self.keep(self.generate(self.seed + RESAMPLE_SEED_OFFSET, seed_points=seeds,
                                                      **c_cfg.generator_options()).grasps), c_cfg)
        return pool

    def regenerate(self, attempt: int) -> tuple[Grasp, ...]:
        """The diversity step's ``attempt``-th regeneration (seed + 1000 attempt), lift-checked."""
        return self.keep(self.generate(self.seed + 1000 * attempt).grasps)


__all__ = ["RESAMPLE_SEED_OFFSET", "ClutterGraspConfig", "ClutterGrasps", "needs_robot_part_grasps", "neighbour_occupancy", "off_part_points",
           "with_robot_part_grasps"]
