"""The robot-grasp success metric: does the robot grasp leave the human grasp part free?

The paper judges a robot grasp successful when it "does not interfere with the human grasp". With
ground-truth part points (any frame, the grasp's frame) the rule here is, all four must hold:

1. **on the object** -- at least ``min_object_points`` object points lie between the closed fingertip
   pads (the closing region at the grasp's width, grown by ``on_object_margin_m``);
2. **away from the human part** -- the grasp centre is at least ``min_distance_m`` (2 cm) from every
   point of the human part;
3. **on another part** -- the grasp centre is nearer to some other part than to the human part;
4. **fingers clear** -- no human-part point lies inside the closed gripper's finger boxes (pads and
   finger bodies of the Franka Panda at the grasp's width; grasping/gripper.py).

With several objects on the table (``obstacle_points``: the other objects' complete ground-truth
surfaces), a fifth:

5. **clear of the neighbours** -- no neighbour point inside the hand on its way in (the hand at the
   pre-grasp opening, width + 2 x ``pregrasp_margin_m``, swept back along the approach by
   ``approach_distance_m``), nor inside the closed hand as it lifts ``lift_height_m`` along ``up``
   (grasping.lift.hand_lift_hits) -- or along the planned ``lift_path`` when the pipeline planned one
   (grasping.lift.hand_path_hits).

Where the human needs only a region of a part, that region is the human part (:data:`HUMAN_REGIONS`,
:func:`split_human_region`): a stapler's upper arm spans the whole base, so the person's region is its
front half (the end away from the hinge, where the palm presses to staple); the rest of the arm then
counts as another part. A spray bottle's trigger is already its own part. Callers may also pass the
region's points directly (``human_points``).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from scipy.spatial import cKDTree

from llm_handover.core.transforms import check_points
from llm_handover.core.types import Grasp
from llm_handover.errors import InputError
from llm_handover.grasping.gripper import PANDA, PandaHand, count_in_boxes, points_in_box, to_grasp_frame

MIN_DISTANCE_M = 0.02

#: (object, human part) -> the region of that part the person needs, in the generator's object frame
#: (x runs from the hinge end to the free end for a stapler; see datasets/shapes.py).
HUMAN_REGIONS: dict[tuple[str, str], str] = {("stapler", "upper arm"): "front half along object x"}


def split_human_region(
    object_name: str, human_part: str, part_points: Mapping[str, np.ndarray], points2object: np.ndarray | None
) -> dict[str, np.ndarray]:
    """``part_points`` with the human part reduced to its region (:data:`HUMAN_REGIONS`) and the rest
    of it under ``"<part> (rest)"``. ``points2object``: 4x4 from the points' frame to the object frame.
    Unchanged when no region rule applies or the transform is unknown."""
    rule = HUMAN_REGIONS.get((object_name, human_part))
    if rule is None or points2object is None or human_part not in part_points:
        return dict(part_points)
    P = np.asarray(part_points[human_part], float)
    x = P @ np.asarray(points2object)[:3, :3].T[:, 0] + np.asarray(points2object)[0, 3]
    front = x >= 0.5 * (x.min() + x.max())
    out = dict(part_points)
    out[human_part] = P[front]
    if np.any(~front):
        out[f"{human_part} (rest)"] = P[~front]
    return out


def grasp_success(
    grasp: Grasp,
    gt_part_points: Mapping[str, np.ndarray],
    human_part: str,
    object_points: np.ndarray | None = None,
    *,
    human_points: np.ndarray | None = None,
    min_distance_m: float = MIN_DISTANCE_M,
    min_object_points: int = 1,
    on_object_margin_m: float = 0.002,
    hand: PandaHand = PANDA,
    obstacle_points: np.ndarray | None = None,
    up: np.ndarray | None = None,
    approach_distance_m: float = 0.10,
    pregrasp_margin_m: float = 0.01,
    lift_height_m: float = 0.15,
    lift_path: np.ndarray | None = None,
) -> tuple[bool, str]:
    """``(success, reason)`` for one grasp; ``reason`` is "ok" or names the first rule that failed with
    its numbers. ``object_points`` defaults to the union of ``gt_part_points``. ``lift_path``: the
    planned lift ((P, 3) offsets of the grasp centre, the grasp's frame) rule 5 sweeps the hand along
    instead of ``lift_height_m`` straight up ``up``."""
    if not isinstance(grasp, Grasp):
        raise InputError(f"grasp must be a Grasp, got {type(grasp).__name__}")
    parts = {n: check_points(p, f"gt_part_points[{n!r}]") for n, p in gt_part_points.items() if len(p)}
    if human_points is None:
        if human_part not in parts:
            raise InputError(
                f"human part {human_part!r} has no ground-truth points; parts with points: {sorted(parts)}"
            )
        human = parts[human_part]
    else:
        human = check_points(human_points, "human_points")
        if len(human) == 0:
            raise InputError("human_points is empty; give the human region's points")
    obj = (check_points(object_points, "object_points") if object_points is not None
           else np.concatenate(list(parts.values())))
    T = np.asarray(grasp.pose)
    c = T[:3, 3]

    n_between = int(points_in_box(to_grasp_frame(T, obj), hand.closing_region(grasp.width, on_object_margin_m)).sum())
    if n_between < min_object_points:
        return False, f"off_object: {n_between} object points between the pads (need {min_object_points})"
    d_h = float(cKDTree(human).query(c)[0])
    if d_h < min_distance_m:
        return False, f"too_close: centre {d_h:.3f} m from the {human_part} (need >= {min_distance_m:.3f} m)"
    others = {n: float(cKDTree(p).query(c)[0]) for n, p in parts.items() if n != human_part}
    if not others:
        return False, f"no_other_part: the object has no part besides the {human_part}"
    nearest = min(others, key=others.get)
    if others[nearest] >= d_h:
        return False, (f"nearer_human_part: centre {d_h:.3f} m from the {human_part}, "
                       f"{others[nearest]:.3f} m from the nearest other part ({nearest})")
    n_in = count_in_boxes(to_grasp_frame(T, human), hand.finger_boxes(grasp.width))
    if n_in:
        return False, f"fingers_on_human_part: {n_in} {human_part} points inside the closed finger boxes"
    if obstacle_points is not None and len(obstacle_points):
        return _clear_of_neighbours(grasp, check_points(obstacle_points, "obstacle_points"), up, hand,
                                    approach_distance_m, pregrasp_margin_m, lift_height_m, lift_path)
    return True, "ok"


def _clear_of_neighbours(grasp: Grasp, Q: np.ndarray, up, hand: PandaHand, approach_distance_m: float,
                         pregrasp_margin_m: float, lift_height_m: float,
                         lift_path: np.ndarray | None = None) -> tuple[bool, str]:
    from llm_handover.grasping.lift import hand_lift_hits, hand_path_hits

    T = np.asarray(grasp.pose)
    pre_w = min(grasp.width + 2 * pregrasp_margin_m, hand.max_width)
    n_app = count_in_boxes(to_grasp_frame(T, Q), hand.swept_boxes(pre_w, approach_distance_m))
    if n_app:
        return False, f"hits_neighbour: {n_app} points of another object inside the hand on its approach"
    if lift_path is not None:
        n_lift = int(hand_path_hits(T[None], [grasp.width], Q, np.asarray(lift_path, float), 0.0, hand)[0])
        if n_lift:
            return False, f"hits_neighbour: {n_lift} points of another object in the closed hand's planned lift"
    elif up is not None:
        n_lift = int(hand_lift_hits(T[None], [grasp.width], Q, np.asarray(up, float), lift_height_m, 0.0, hand)[0])
        if n_lift:
            return False, f"hits_neighbour: {n_lift} points of another object in the closed hand's lift"
    return True, "ok"
