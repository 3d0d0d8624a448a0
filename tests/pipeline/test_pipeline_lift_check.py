"""The pipeline's grasp stage on a table with several objects (pipeline.run._grasp_stage: grasping.clutter.ClutterGrasps)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import ConfigError, TargetCoveredError
from llm_handover.pipeline import PipelineConfig
from llm_handover.pipeline.run import _Generator, _grasp_stage, _Timer

TABLE = TablePlane(normal=np.array([0.0, 0.0, 1.0]), offset=0.0, frame="cam")


def _box():
    xs, ys = np.meshgrid(np.arange(-0.05, 0.0501, 0.004), np.arange(-0.02, 0.0201, 0.004))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, 0.02)]


def _top_grasp(x):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down (-z), closing along -y
    T[:3, 3] = [x, 0.0, 0.02]
    return Grasp(pose=T, width=0.04, score=1.0, frame="cam")


def _objseg(scene_points):
    top = _box()
    return SimpleNamespace(points_cam=top[np.abs(top[:, 0]) > 0.012], table=TABLE, scene_points_cam=scene_points)


def _lift_filter(obj, objseg, grounding, config, sample=None):
    """The pipeline's stage for ``objseg`` (``sample``: the sampler; by default none is called)."""
    gen = _Generator(None, sample or (lambda seed, pts, **kw: None))
    several = grounding is not None and grounding.n_instances > 1
    return _grasp_stage(obj, objseg, gen, config, _Timer(), several)


ROD = np.array([[x, y, 0.035] for x in np.arange(-0.008, 0.0081, 0.004) for y in np.arange(-0.04, 0.0401, 0.004)])
SEVERAL = SimpleNamespace(n_instances=3)


def test_one_object_has_no_lift_check():
    grasps = (_top_grasp(-0.03), _top_grasp(0.03))
    for grounding in (SimpleNamespace(n_instances=1), None):
        st = _lift_filter("stapler", _objseg(ROD), grounding, PipelineConfig())
        assert not st.lifts and st.check(grasps) is None and st.keep(grasps) == grasps and st.options == {}


def test_another_object_lying_on_the_target_fails_typed_or_warns():
    grasps = (_top_grasp(-0.03), _top_grasp(0.03))
    f = _lift_filter("stapler", _objseg(ROD), SEVERAL, PipelineConfig())
    with pytest.raises(TargetCoveredError, match="another object lies on the stapler") as e:
        f.keep(grasps)
    assert e.value.n_points >= 8
    warn = PipelineConfig().with_overrides({"grasping": {"on_object_covered": "warn"}})
    f2 = _lift_filter("stapler", _objseg(ROD), SEVERAL, warn)
    assert {id(g) for g in f2.keep(grasps)} == {id(g) for g in grasps} and f2.lift_check.covered
    # a neighbour beside the box: nothing covers it, both grasps clear their lift, straight up
    beside = ROD + [0.1, 0.0, 0.0]
    f3 = _lift_filter("stapler", _objseg(beside), SEVERAL, PipelineConfig())
    assert f3.keep(grasps) == grasps and not f3.lift_check.covered
    assert f3.check(grasps).path_of(0) is None and f3.check(grasps).path_of(1) is None


def test_a_bad_setting_is_refused():
    with pytest.raises(ConfigError, match="on_object_covered"):  # when the config is read, before any run
        PipelineConfig().with_overrides({"grasping": {"on_object_covered": "ignore"}})


def test_with_several_objects_the_generator_and_the_lift_see_the_neighbours_unseen_volume():
    from llm_handover.pipeline.run import _generator

    # the camera looks down -z from above: the neighbour's visible top, 10 cm from the box
    cam_table = TablePlane(normal=np.array([0.0, 0.0, -1.0]), offset=0.70, frame="cam")
    top = ROD + [0.1, 0.0, 0.6]
    box = _box() + [0.0, 0.0, 0.6]
    objseg = SimpleNamespace(points_cam=box, normals_cam=np.tile([0.0, 0.0, -1.0], (len(box), 1)), table=cam_table,
                             scene_points_cam=top, mask=None)
    _, gen = _generator(None, objseg, PipelineConfig(), _Timer())
    one = _grasp_stage("stapler", objseg, gen, PipelineConfig(), _Timer(), several=False)
    assert np.array_equal(one.obstacles_cam, top) and one.options == {}  # one object: the scene points as they are
    timer = _Timer()
    st = _grasp_stage("stapler", objseg, gen, PipelineConfig(), timer, several=True)
    occ = st.obstacles_cam
    assert len(occ) > len(top) and occ[:, 2].max() > top[:, 2].max() + 0.02 and "neighbour_occupancy" in timer.ms
    assert st.options["max_checked"] == PipelineConfig().grasping.clutter_max_checked
    # the sampler sees the occupancy; the cover test keeps the visible points
    gset = st.generate(0)
    assert len(gset.grasps) and np.array_equal(st.visible_cam, top)


def test_several_objects_means_an_instance_outside_the_target():
    from llm_handover.perception.grounding import Grounding
    from llm_handover.pipeline.run import _several

    def g(chosen, n):
        return Grounding("classifier:size-shape-trees", "hammer", tuple(chosen), 0.9, 0.1, n)

    assert not _several(None)
    assert not _several(g([1], 1))
    assert not _several(g([1, 2], 2))  # a hammer cut in two, taken whole: one object on the table
    assert _several(g([1], 2))  # a neighbour
    assert _several(g([1, 2], 3))
