"""The short human-readable summary of a run (what ``llm-handover run`` prints without ``--json``)."""

from __future__ import annotations

import numpy as np

from llm_handover.pipeline.result import PipelineResult


def summary_lines(result: PipelineResult) -> list[str]:
    """One line per stage's outcome, then the timings and the files written."""
    r = result.reasoning
    g = result.grasp
    lines = [
        f"object: {result.object_name}   task: {result.task}",
        f"post-handover task: {r.post_handover_task}",
        f"human grasps: {r.human_grasp_part}   robot grasps: {r.robot_grasp_part}   "
        f"functional parts: {', '.join(r.object_parts)}",
        "parts found: " + ", ".join(f"{p.name} ({p.mask.area} px)" for p in result.parts),
    ]
    gr = getattr(result, "grounding", None)
    if gr is not None and gr.n_instances > 1:
        lines.append(f"target: {gr.method}, confidence {gr.confidence:.2f}, {gr.n_instances} objects on the table "
                     f"-- {gr.reason}")
    if not r.understood:  # the reasoner answered with the object's default
        lines.append(f"task not understood: {r.understanding}; the parts are the object's default")
    check = getattr(result, "object_check", None)
    if check is not None and check.note:
        lines.append(f"note: {check.note}")
    if getattr(r, "fallback", None):
        lines.append(f"task reasoning: {r.fallback}")
    sel_fallback = (getattr(result.selection, "details", None) or {}).get("fallback")
    if sel_fallback:
        lines.append(f"grasp selection: {sel_fallback}")
    hidden = result.hidden_part
    if hidden:
        where = (f" in the {hidden.sector_deg:.0f} deg around the body hidden from the camera"
                 if round(hidden.sector_deg, 1) > 0 else "")
        lines.append(f"{hidden.name}: not seen; placed from its layout{where} (a hypothesis, kept clear"
                     + (" and presented)" if hidden.present else "; not presented)"))
    done = result.completion
    if done:  # --complete-back: the mirrored back the grasps were made on, or why there was none
        lines.append(f"unseen back: {done.reason if done.applied else 'not completed: ' + done.reason}")
    sel = result.selection
    lines.append(
        f"grasp: on {sel.part}, candidate {sel.index} "
        f"of {len(result.candidates)} diverse ({result.n_generated} generated), width {g.width * 100:.1f} cm, "
        f"centre (cam) {np.round(g.center, 3).tolist()}")
    if result.handover is not None:
        p = np.asarray(result.handover.gripper2world)[:3, 3]
        cons = ", ".join(result.handover.constraints) or "none"
        lines.append(f"handover pose (world): position {np.round(p, 3).tolist()}, constraints: {cons}")
    if result.simulation is not None:
        s = result.simulation.result
        clearance = None if not np.isfinite(s.clearance_m) else round(float(s.clearance_m), 4)
        facing = None if not np.isfinite(s.facing_angle_deg) else round(float(s.facing_angle_deg), 2)
        lines.append(
            f"simulation: {'SUCCESS' if s.success else 'FAILED (' + str(s.failure_cause) + ')'}  "
            f"held {round(float(s.held_s), 3)} s, clearance {clearance} m, facing {facing} deg"
        )
        for rej in result.simulation.reselections:
            lines.append(f"  candidate {rej.index} rejected: {rej.motion_failure}")
        if not s.success and s.message:
            lines.append(f"  {s.message}")
    t = result.timings_ms
    lines.append("timings (ms): " + ", ".join(f"{k} {v:.0f}" for k, v in t.items()) + f"   LLM calls: {result.llm_calls}")
    for k, v in result.artifacts.items():
        lines.append(f"wrote {k}: {v}")
    return lines
