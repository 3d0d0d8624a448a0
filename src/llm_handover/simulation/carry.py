"""The carry's clearance from the other objects of a cluttered scene.

The lift goes ``lift_height_m`` (0.15 m) straight up, then the arm carries the object to the handover
pose in joint space. On a cluttered table the held object can hang low enough that the carry sweeps it
through a neighbour (a standing spraying bottle lifted 0.15 m still reaches down to 0.15 m, and the
joint-space carry does not keep the hand at the top height): in the session-10 evaluation two of the
four disturbed neighbours were hit by the grasped object during the carry.

Before any dynamics, :func:`carry_hits` sweeps the carry kinematically -- ``CARRY_SAMPLES`` arm
configurations along the same minimum-jerk joint path the execution follows, the object held where the
grasp holds it -- and asks PyBullet for the closest points between the held object (and the robot's
links) and every neighbour body. When something comes closer than ``carry_clearance_m``,
:func:`carry_over_neighbours` plans the motion again with a higher lift (``carry_lift_heights_m``, in
order) and takes the first that clears; when none does it keeps the default one (the execution then
shows what it hits). Like the approach's collision check, this is the simulated execution's motion
check, made on the simulated bodies (a real cell would use its perceived occupancy map).

The lift itself follows the pipeline's plan (grasping.lift: a slide away from touching neighbours, then
up, when the straight lift would drag them); a higher carry raises that path's top.
"""

from __future__ import annotations

import logging
from typing import Any, Mapping

import numpy as np

from llm_handover.core.transforms import invert_transform
from llm_handover.errors import MotionPlanningError

log = logging.getLogger(__name__)

#: arm configurations checked along the carry (the joint path from the lift's top to the handover pose)
CARRY_SAMPLES = 16


def carry_hits(ep: Any, motion: Mapping[str, Any], grasptarget2world: np.ndarray, obj_now: np.ndarray,
               clearance_m: float) -> str | None:
    """What first comes within ``clearance_m`` of a neighbour along the carry of ``motion``: ``"object"``
    (the held object), ``"arm"`` (a robot link), or None when the carry clears every neighbour.
    ``grasptarget2world``: the ``panda_grasptarget`` pose at the grasp; ``obj_now``: object2world there."""
    from llm_handover.simulation import world as W
    from llm_handover.simulation.execute import _interp

    pb, c, panda, body = W.pybullet(), ep.c, ep.panda, ep.body
    nb_ids = [b.body_id for b in ep.neighbours]
    obj2target = invert_transform(np.asarray(grasptarget2world, float)) @ np.asarray(obj_now, float)
    saved_q, saved_obj = panda.arm_q(), W.object_pose(c, body)
    try:
        for q in _interp(np.asarray(motion["q_lift"], float), np.asarray(motion["q_handover"], float), CARRY_SAMPLES):
            panda.set_arm(q)
            W.set_object_pose(c, body.body_id, body.com_object, panda.ee_pose() @ obj2target)
            for nb in nb_ids:
                if pb.getClosestPoints(body.body_id, nb, distance=clearance_m, physicsClientId=c):
                    return "object"
            if panda.collisions(nb_ids, 0.0):
                return "arm"
        return None
    finally:
        panda.set_arm(saved_q)
        W.set_object_pose(c, body.body_id, body.com_object, saved_obj)
        pb.resetBaseVelocity(body.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=c)


def carry_over_neighbours(ep: Any, motion: dict[str, Any], grasp2world: np.ndarray, handover2world: np.ndarray,
                          width: float, bodies: Mapping[str, int], obj_now: np.ndarray) -> dict[str, Any]:
    """``motion`` when its carry clears the neighbours, else the motion re-planned with the first higher
    lift of ``carry_lift_heights_m`` whose carry clears them (``motion["carry_check"]`` says which)."""
    from llm_handover.simulation.execute import grasptarget_from_grasp, plan_motion

    cfg = ep.cfg
    target = grasptarget_from_grasp(grasp2world)
    hit = carry_hits(ep, motion, target, obj_now, cfg.carry_clearance_m)
    if hit is None:
        return {**motion, "carry_check": "clear"}
    for h in cfg.carry_lift_heights_m:
        if h <= motion["lift_height_m"]:
            continue
        try:
            higher = plan_motion(ep.panda, grasp2world, handover2world, width, bodies, lift_height_m=h,
                                 lift_path_world=motion.get("lift_path_world"))
        except MotionPlanningError as e:  # the higher lift has no IK: keep the lower one
            log.info("carry: no lift to %.2f m (%s)", h, e)
            break
        if carry_hits(ep, higher, target, obj_now, cfg.carry_clearance_m) is None:
            log.info("carry: the %s would pass a neighbour closer than %.0f mm; lifting %.2f m instead",
                     hit, cfg.carry_clearance_m * 1e3, h)
            return {**higher, "carry_check": f"lifted to {h:.2f} m ({hit} near a neighbour at {motion['lift_height_m']:.2f} m)"}
    log.info("carry: the %s passes a neighbour closer than %.0f mm at every lift height tried", hit,
             cfg.carry_clearance_m * 1e3)
    return {**motion, "carry_check": f"{hit} near a neighbour at every lift height"}


__all__ = ["CARRY_SAMPLES", "carry_hits", "carry_over_neighbours"]
