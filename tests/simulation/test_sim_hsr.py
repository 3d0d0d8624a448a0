"""The handover success rule on known outcomes, one per failure cause, and the taxonomy's order."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.errors import ConfigError
from llm_handover.simulation.config import SimulationConfig, handover_location_for_hand
from llm_handover.simulation.hsr import (
    FAILURE_CAUSES,
    ConstraintCheck,
    FailureCause,
    HandoverMeasurements,
    HandoverOutcome,
    attribute_failure,
    failure_breakdown,
    judge_handover,
    success_rate,
)

GOOD = dict(reached=True, held_s=2.0, slip_m=0.005, clearance_m=0.05, facing_angle_deg=10.0)


def _m(**kw) -> HandoverMeasurements:
    return HandoverMeasurements(**{**GOOD, **kw})


def test_success():
    assert judge_handover(_m()) == (True, None)


@pytest.mark.parametrize(
    "kw, cause",
    [
        (dict(reached=False), FailureCause.MOTION_FAILURE),
        (dict(held_s=1.2), FailureCause.GRASP_SLIP_DROP),
        (dict(slip_m=0.05), FailureCause.GRASP_SLIP_DROP),
        (dict(clearance_m=0.019), FailureCause.HUMAN_PART_BLOCKED),
        (dict(facing_angle_deg=46.0), FailureCause.ORIENTATION),
        (dict(constraints=(ConstraintCheck("upright", False, 20.0, 15.0),)), FailureCause.ORIENTATION),
    ],
)
def test_each_failure_gets_its_cause(kw, cause):
    assert judge_handover(_m(**kw)) == (False, cause)


def test_boundaries_are_inclusive():
    assert judge_handover(_m(clearance_m=0.02, facing_angle_deg=45.0))[0]
    assert judge_handover(_m(constraints=(ConstraintCheck("upright", True, 15.0, 15.0),)))[0]


def test_first_cause_in_pipeline_order_wins():
    # dropped *and* blocked *and* badly oriented: the drop is the cause
    m = _m(held_s=0.3, clearance_m=0.0, facing_angle_deg=170.0)
    assert judge_handover(m) == (False, FailureCause.GRASP_SLIP_DROP)
    assert attribute_failure(FailureCause.TASK_REASONING, FailureCause.GRASP_SLIP_DROP) is FailureCause.TASK_REASONING
    assert attribute_failure(None, FailureCause.ORIENTATION) is FailureCause.ORIENTATION


def test_taxonomy_is_fixed():
    assert FAILURE_CAUSES == (
        "task_reasoning", "object_grounding", "part_segmentation", "no_diverse_grasps", "target_covered",
        "motion_failure", "neighbour_disturbed", "grasp_slip_drop", "human_part_blocked", "orientation",
    )


def test_a_disturbed_neighbour_fails_the_handover():
    ok = dict(reached=True, held_s=2.0, slip_m=0.0, clearance_m=0.05, facing_angle_deg=5.0)
    assert judge_handover(HandoverMeasurements(**ok, neighbour_shift_m=0.01, neighbour_turn_deg=5.0)) == (True, None)
    assert judge_handover(HandoverMeasurements(**ok, neighbour_shift_m=0.05)) == (False, FailureCause.NEIGHBOUR_DISTURBED)
    assert judge_handover(HandoverMeasurements(**ok, neighbour_turn_deg=40.0)) == (False, FailureCause.NEIGHBOUR_DISTURBED)
    # a neighbour that moved while nothing of the robot's touched any neighbour is the hull body creeping
    untouched = HandoverMeasurements(**ok, neighbour_shift_m=0.05, neighbour_touched=False)
    assert judge_handover(untouched) == (True, None)
    assert judge_handover(untouched, SimulationConfig(neighbour_needs_contact=False)) == (
        False, FailureCause.NEIGHBOUR_DISTURBED)


def test_rate_and_breakdown():
    outs = [
        HandoverOutcome("a", "mug", "drink", "conventional easy", True),
        HandoverOutcome("b", "mug", "drink", "conventional easy", False, FailureCause.ORIENTATION),
        HandoverOutcome("c", "mug", "drink", "conventional easy", False, FailureCause.ORIENTATION),
        HandoverOutcome("d", "mug", "drink", "conventional easy", True),
    ]
    assert success_rate(outs) == 0.5
    bd = failure_breakdown(outs)
    assert bd["orientation"] == 2 and sum(bd.values()) == 2 and set(bd) == set(FAILURE_CAUSES)


def test_thresholds_come_from_config():
    strict = SimulationConfig(facing_max_deg=5.0)
    assert judge_handover(_m(), strict) == (False, FailureCause.ORIENTATION)


def test_human_hand_moves_the_handover_location():
    cfg = SimulationConfig()
    hand = (0.6, 0.4, 0.30)
    moved = cfg.with_overrides({"human_hand_xyz": hand})
    loc = moved.handover_location()
    assert not np.allclose(loc, cfg.handover_location())
    assert np.allclose(moved.receive_point(), hand)
    base = np.asarray(cfg.robot_base_xyz)
    r = np.linalg.norm(loc[:2] - base[:2])
    assert 0.35 - 1e-9 <= r <= 0.62 + 1e-9 and loc[2] == pytest.approx(0.30)
    # the location lies on the robot side of the hand, toward it
    assert np.linalg.norm(loc[:2] - np.asarray(hand[:2])) < np.linalg.norm(base[:2] - np.asarray(hand[:2]))
    # a hand far away is clamped into the workspace
    far = handover_location_for_hand(np.array([3.0, 0.0, 1.5]), cfg.base2world)
    assert np.linalg.norm(far[:2] - base[:2]) == pytest.approx(0.62) and far[2] == pytest.approx(0.60)


def test_bad_settings_are_typed_errors():
    with pytest.raises(ConfigError, match="valid settings"):
        SimulationConfig().with_overrides({"gravity": 3})
    with pytest.raises(ConfigError, match="time_step"):
        SimulationConfig(time_step=0.5)
    with pytest.raises(ConfigError, match="human_hand_xyz"):
        SimulationConfig(human_hand_xyz=(1.0, 2.0))


def test_settings_from_the_command_line_are_typed_and_checked():
    from llm_handover.errors import ConfigError
    from llm_handover.simulation import SimulationConfig
    from llm_handover.simulation.config import overrides_from_strings

    o = overrides_from_strings(["carry_velocity_limited=true", "hold_s=3", "solver_iterations=80",
                                "human_hand_xyz=0.9,0.1,0.3"])
    assert o == {"carry_velocity_limited": True, "hold_s": 3.0, "solver_iterations": 80,
                 "human_hand_xyz": (0.9, 0.1, 0.3)}
    cfg = SimulationConfig().with_overrides(o)
    assert cfg.carry_velocity_limited is True and cfg.solver_iterations == 80
    assert overrides_from_strings(["human_hand_xyz=none"]) == {"human_hand_xyz": None}
    for bad, says in (("gravity=3", "unknown simulation setting 'gravity'"), ("hold_s=long", "expected a float"),
                      ("carry_velocity_limited=maybe", "expected a bool"), ("hold_s", "not KEY=VALUE")):
        with pytest.raises(ConfigError, match=says):
            overrides_from_strings([bad])


def test_generated_scenes_know_their_up_axis_and_other_sources_do_not(tmp_path):
    import json

    import trimesh

    from llm_handover.datasets import make_scene
    from llm_handover.simulation import as_sim_object

    assert np.allclose(as_sim_object(make_scene("mug", instance=0, pose=1, seed=0)).up_object, [0, 0, 1])
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box([0.05, 0.05, 0.05]).export(tmp_path / "meshes" / "body.ply")
    meta = {"id": "scan", "object": "mug", "object2world": np.eye(4).tolist()}
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    assert as_sim_object(tmp_path).up_object is None  # a scan: judged against the perceived up axis
    meta["generator"] = "llm_handover.datasets v1"
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    assert np.allclose(as_sim_object(tmp_path).up_object, [0, 0, 1])
