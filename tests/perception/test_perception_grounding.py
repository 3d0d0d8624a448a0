"""Instance segmentation and grounding on cluttered scenes; the typed errors of a missing or ambiguous target."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import Mask
from llm_handover.errors import AmbiguousTargetError, ObjectNotFoundError
from llm_handover.perception.grounding import (
    GroundingConfig,
    classify_cloud,
    cloud_features,
    ground_target,
    locate_target,
)
from llm_handover.perception.instances import Instance, InstanceSegmentation, segment_instances


@pytest.fixture(scope="module")
def spoon_scene():
    from llm_handover.datasets import make_scene

    return make_scene("spoon", instance=0, pose=0, seed=3).scene


@pytest.fixture(scope="module")
def spoon_objseg(spoon_scene):
    from llm_handover.perception.object_segmentation import segment_object

    return segment_object(spoon_scene.frame, "spoon")


def _instance(objseg, k, shift_cam=(0.0, 0.0, 0.0)):
    return Instance(id=k, mask=Mask(objseg.mask.data.copy(), f"instance {k}"),
                    points_cam=objseg.points_cam + np.asarray(shift_cam), pixels=objseg.pixels,
                    half_mask=objseg.mask.data[::2, ::2])


def test_features_are_finite_and_named(spoon_objseg):
    f = cloud_features(spoon_objseg.points_cam, spoon_objseg.table, spoon_objseg.colors)
    assert f.shape == (8,) and np.isfinite(f).all()
    post, _, name = classify_cloud(spoon_objseg.points_cam, spoon_objseg.table)
    assert sum(post.values()) <= 1.0 + 1e-6 and name == "shape-net-trees"


def test_two_equally_likely_instances_raise_ambiguous(spoon_scene, spoon_objseg):
    # the same spoon twice, 15 cm apart along the camera's x axis (parallel to the table)
    seg = InstanceSegmentation((_instance(spoon_objseg, 1), _instance(spoon_objseg, 2, (0.15, 0.0, 0.0))),
                               spoon_objseg.table, None)
    with pytest.raises(AmbiguousTargetError, match="point at the one you mean with --target-pixel") as e:
        ground_target(seg, spoon_scene.frame, "spoon")
    assert len(e.value.candidates) >= 2 and e.value.exit_code == 1


def test_missing_target_raises_not_found(spoon_scene, spoon_objseg):
    seg = InstanceSegmentation((_instance(spoon_objseg, 1), _instance(spoon_objseg, 2)), spoon_objseg.table, None)
    with pytest.raises(ObjectNotFoundError, match="no object on the table looks like a pan"):
        ground_target(seg, spoon_scene.frame, "pan")


def test_target_pixel_picks_the_instance_under_it(spoon_scene, spoon_objseg):
    seg = InstanceSegmentation((_instance(spoon_objseg, 1), _instance(spoon_objseg, 2)), spoon_objseg.table, None)
    r, c = spoon_objseg.pixels[0]
    g = ground_target(seg, spoon_scene.frame, "spoon", target_pixel=(int(r), int(c)))
    assert g.method == "target-pixel" and g.chosen == (1,)
    with pytest.raises(ObjectNotFoundError, match="is on no object"):
        ground_target(seg, spoon_scene.frame, "spoon", target_pixel=(0, 0))


def test_single_object_scene_keeps_the_single_object_segmenter(spoon_scene, spoon_objseg):
    objseg, g = locate_target(spoon_scene.frame, "spoon")
    assert g.method == "single-instance"
    assert np.array_equal(objseg.mask.data, spoon_objseg.mask.data)
    assert np.array_equal(objseg.points_cam, spoon_objseg.points_cam)


def test_clutter_scene_instances_and_grounding():
    from llm_handover.datasets.clutter import ClutterConfig, make_clutter_scene

    # two objects a few centimetres apart (no touching): both found, the named one chosen
    cs = make_clutter_scene(3, seed=5, classes=["mug"], config=ClutterConfig(n_objects=(2, 2), touch_p=0.0,
                                                                             same_class_p=0.0))
    sc = cs.gs.scene
    seg = segment_instances(sc.frame, full_resolution=False)
    assert len(seg) == 2
    for k in (1, 2):
        gt = cs.instance_image == k
        best = max((i.mask.data & gt).sum() / (i.mask.data | gt).sum() for i in seg.instances)
        assert best > 0.6
    objseg, g = locate_target(sc.frame, "mug")
    gt = sc.object_mask.data
    assert (objseg.mask.data & gt).sum() / (objseg.mask.data | gt).sum() > 0.6
    assert g.n_instances == 2 and g.method.startswith("classifier:")
    # the other object's points are collision points for the grasps
    other = seg.instances[0] if (seg.instances[0].mask.data & gt).sum() < (seg.instances[1].mask.data & gt).sum() else seg.instances[1]
    from scipy.spatial import cKDTree

    d, _ = cKDTree(objseg.scene_points_cam).query(other.points_cam[::50])
    assert np.median(d) < 0.01


@pytest.mark.realdata
def test_spat_1_as_a_whisk_keeps_its_handle(real_rgbd):
    """The whisk lying on a beaker (spat_1): an object outside the 12 classes; its shiny handle (image
    columns ~420-600 on row ~278) and its wires (columns ~200-380) are one object."""
    from llm_handover.io.scene import load_scene

    sc = load_scene(real_rgbd / "spat_1")
    objseg, g = locate_target(sc.frame, "whisk")
    assert g.method == "unknown-class"
    m = objseg.mask.data
    assert m[270:290, 440:580].mean() > 0.5  # the handle
    assert m[240:330, 190:380].sum() > 1500  # the wires
    assert not m[:90, :40].any()  # not the bracket in the corner


def test_classifier_variants_and_a_bad_name(spoon_objseg):
    from llm_handover.errors import ConfigError
    from llm_handover.perception.grounding import CLASSIFIERS, GroundingConfig

    for name in CLASSIFIERS:
        post, f, used = classify_cloud(spoon_objseg.points_cam, spoon_objseg.table, GroundingConfig(classifier=name))
        assert used == name and len(post) == 12 and f.shape == (8,)
        assert all(0.0 <= p <= 1.0 for p in post.values()) and sum(post.values()) <= 1.0 + 1e-6
    with pytest.raises(ConfigError, match="grounding classifier 'shape-oracle' is unknown"):
        GroundingConfig(classifier="shape-oracle")


def test_shape_net_trees_names_the_spoon_and_needs_samples_with_the_heads_posteriors(spoon_objseg, tmp_path):
    """The default classifier reads the shape head's posteriors beside the size/shape features; a samples
    file without them (the baseline's) is refused with a message that says how to build one."""
    import json
    from importlib import resources

    from llm_handover.errors import ConfigError
    from llm_handover.perception.grounding import NET_TREES

    assert GroundingConfig().classifier == NET_TREES
    post, _, used = classify_cloud(spoon_objseg.points_cam, spoon_objseg.table, GroundingConfig())
    assert used == NET_TREES and max(post, key=post.get) == "spoon" and post["spoon"] > 0.5
    base = json.loads(resources.files("llm_handover.perception").joinpath("class_priors.json").read_text())
    path = tmp_path / "priors.json"
    path.write_text(json.dumps(base))
    with pytest.raises(ConfigError, match="fit_class_priors.py --net"):
        classify_cloud(spoon_objseg.points_cam, spoon_objseg.table, GroundingConfig(priors_path=str(path)))


def _moved(objseg, k, shift_cam, shift_px):
    """The spoon as instance ``k``, moved by ``shift_cam`` (m, camera frame) and ``shift_px`` image columns."""
    H, W = objseg.mask.data.shape
    px = objseg.pixels + np.array([0, shift_px])
    mask = np.zeros((H, W), bool)
    mask[px[:, 0], px[:, 1]] = True
    return Instance(id=k, mask=Mask(mask, f"instance {k}"), points_cam=objseg.points_cam + np.asarray(shift_cam),
                    pixels=px, half_mask=mask[::2, ::2])


def test_a_referring_phrase_picks_one_of_two_equally_likely_objects(spoon_scene, spoon_objseg):
    from llm_handover.core.referring import ReferringPhrase

    # the same spoon twice: instance 2 lies 12 cm to the camera's right and 10 cm farther, on the table
    n = np.asarray(spoon_objseg.table.normal, float)
    right, away = (v - (v @ n) * n for v in (np.array([1.0, 0, 0]), np.array([0, 0, 1.0])))
    shift = 0.12 * right / np.linalg.norm(right) + 0.10 * away / np.linalg.norm(away)
    seg = InstanceSegmentation((_moved(spoon_objseg, 1, (0, 0, 0), 0), _moved(spoon_objseg, 2, shift, 150)),
                               spoon_objseg.table, None)
    with pytest.raises(AmbiguousTargetError):  # no qualifier: ambiguous, the right answer
        ground_target(seg, spoon_scene.frame, "spoon")
    for phrase, want in ((ReferringPhrase("side", "left"), 1), (ReferringPhrase("side", "right"), 2),
                         (ReferringPhrase("distance", "nearer"), 1), (ReferringPhrase("distance", "farther"), 2)):
        g = ground_target(seg, spoon_scene.frame, "spoon", referring=phrase)
        assert g.chosen == (want,) and g.method.startswith("referring:"), (phrase, g)
        assert g.referring["value"] == phrase.value and 0 < g.margin <= 1


def test_a_referring_phrase_in_a_generated_twin_scene():
    """A generated scene with two hammers and the generator's phrase: the task parser reads it from the
    request and grounding takes the target; without the phrase the same scene is not a silent wrong pick."""
    from llm_handover.datasets.clutter import make_clutter_scene
    from llm_handover.reasoning import referring_from_task

    cs = make_clutter_scene(23, seed=8181)
    sc = cs.gs.scene
    ref = sc.meta["referring"]
    assert sc.meta["object"] == "hammer" and ref["kind"] == "colour" and ref["noun_phrase"] == "orange hammer"
    phrase = referring_from_task(f"Hand me the {ref['noun_phrase']}, I need to hammer a nail.", "hammer")
    objseg, g = locate_target(sc.frame, "hammer", referring=phrase)
    iou = (objseg.mask.data & sc.object_mask.data).sum() / (objseg.mask.data | sc.object_mask.data).sum()
    assert g.method.startswith("referring:") and iou > 0.5
    assert ["side", "right"] in ref["holds"]  # the target is also the hammer on the right, the twin on the left
    for side, is_target in (("right", True), ("left", False)):
        m = locate_target(sc.frame, "hammer", referring=referring_from_task(f"the hammer on the {side}", "hammer"))[0]
        iou = (m.mask.data & sc.object_mask.data).sum() / (m.mask.data | sc.object_mask.data).sum()
        assert (iou > 0.5) == is_target, (side, iou)


def test_the_learned_merge_separates_touching_objects_and_keeps_a_single_one():
    """Dev scene 14 of seed 5000 (the black mug against the wooden hammer handle, one instance by the
    rules): the learned region merge keeps the mug apart; the single spoon stays one instance."""
    from llm_handover.datasets.clutter import make_clutter_scene
    from llm_handover.perception.grounding import GroundingConfig
    from llm_handover.perception.instances import PAIR_FEATURES, merge_probabilities

    cs = make_clutter_scene(14, seed=5000)
    sc = cs.gs.scene
    gt = sc.object_mask.data
    iou = lambda m: (m & gt).sum() / (m | gt).sum()
    rules = segment_instances(sc.frame, full_resolution=False)
    assert max(iou(i.mask.data) for i in rules.instances) < 0.5  # merged with the hammer by the rules
    seg = segment_instances(sc.frame, full_resolution=False, merge="learned")
    assert max(iou(i.mask.data) for i in seg.instances) > 0.6
    objseg, g = locate_target(sc.frame, "mug", config=GroundingConfig(instance_merge="learned"))
    assert iou(objseg.mask.data) > 0.6 and g.method.startswith("classifier:")
    p = merge_probabilities(np.zeros((1, len(PAIR_FEATURES))))
    assert p.shape == (1,) and 0.0 <= p[0] <= 1.0
    from llm_handover.datasets import make_scene

    spoon = make_scene("spoon", instance=0, pose=0, seed=3).scene
    assert len(segment_instances(spoon.frame, full_resolution=False, merge="learned")) == 1
    with pytest.raises(Exception, match="instance merge 'magic' is unknown"):
        segment_instances(spoon.frame, merge="magic")


def test_border_geometry_tells_a_concave_valley_from_a_ridge():
    """Two halves of a synthetic depth map meeting at a ridge (nearer to the camera at the join: one
    object's fold) or in a valley (two objects leaning apart): the convexity's sign and the normal angle."""
    from llm_handover.perception.instances import _border_geometry

    H, W = 40, 60
    cols = np.arange(W) - W / 2 + 0.5
    x = np.tile(cols * 0.003, (H, 1))
    y = np.tile((np.arange(H)[:, None] - H / 2) * 0.003, (1, W))
    seg = np.where(np.arange(W)[None, :] < W // 2, 1, 2).repeat(H, axis=0).astype(np.int32)
    out = {}
    for name, k in (("ridge", 0.8), ("valley", -0.8), ("flat", 0.0)):
        z = 0.6 + k * np.abs(x)  # ridge (k > 0): the join is the nearest to the camera looking down on it
        P = np.dstack([x, y, z])
        height = 0.7 - z  # the table 0.7 m along the view: height above it
        geo = _border_geometry(seg, P, height, {(1, 2)}, {1: float(height.max()), 2: float(height.max())})
        out[name] = geo[(1, 2)]
    assert out["ridge"][1] > 0.5 and out["valley"][1] < -0.5  # convex > 0, concave < 0 (LCCP)
    assert out["valley"][2] < out["ridge"][2]  # the valley's sides are lower at the join than at their tops
    assert abs(out["flat"][1]) < 0.05 and out["flat"][0] < 0.05
    assert out["ridge"][0] > 1.0 and out["valley"][0] > 1.0  # ~2 * atan(0.8)


def test_a_merge_samples_file_names_its_features_and_learner(tmp_path):
    """The learned merge fits the learner a samples file names on the columns it names; an unknown
    feature or learner is a typed error that names it."""
    import json

    from llm_handover.errors import InputError
    from llm_handover.perception.instances import PAIR_FEATURES, merge_probabilities

    rng = np.random.default_rng(0)
    X = rng.random((200, 2))
    y = (X[:, 0] > 0.5).astype(int)  # only the first named column matters
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"features": ["convexity", "gap_3d_m"], "learner": "hist-gb",
                             "X": X.tolist(), "y": y.tolist()}))
    rows = np.zeros((2, len(PAIR_FEATURES)))
    rows[:, PAIR_FEATURES.index("convexity")] = [0.9, 0.1]
    p = merge_probabilities(rows, str(f))
    assert p[0] > 0.8 > 0.2 > p[1]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"features": ["magic"], "X": [[0.0]], "y": [1]}))
    with pytest.raises(InputError, match="magic"):
        merge_probabilities(rows, str(bad))
    bad.write_text(json.dumps({"features": ["gap_3d_m"], "learner": "svm", "X": [[0.0]], "y": [1]}))
    with pytest.raises(InputError, match="'svm' is unknown"):
        merge_probabilities(rows, str(bad))  # (a failed fit is not cached)


def test_a_merge_samples_file_names_the_boundary_net_its_pairs_came_from(tmp_path, monkeypatch):
    """A samples file that names a boundary net (relative to the file) makes the learned merge run that
    net; one that names none runs the packaged net."""
    import json

    from llm_handover.datasets.clutter import make_clutter_scene
    from llm_handover.perception import boundary_net as BN
    from llm_handover.perception import instances as I

    rng = np.random.default_rng(0)
    X = rng.random((60, 1))
    base = {"features": ["gap_3d_m"], "learner": "hist-gb", "X": X.tolist(), "y": (X[:, 0] > 0.5).astype(int).tolist(),
            "boundary_cut": 0.8}
    (tmp_path / "with.json").write_text(json.dumps({**base, "boundary_net": "net.npz"}))
    (tmp_path / "without.json").write_text(json.dumps(base))
    seen = []
    monkeypatch.setattr(BN, "load_boundary_net", lambda path=None: seen.append(path) or BN.BoundaryNet.load(
        BN.resources.files("llm_handover.perception").joinpath("boundary_net.npz")))
    frame = make_clutter_scene(14, seed=5000).gs.scene.frame
    for name in ("with.json", "without.json"):
        I.segment_instances(frame, full_resolution=False, merge="learned", merge_model=str(tmp_path / name))
    assert seen == [str(tmp_path / "net.npz"), None]


def test_a_thin_tool_merged_with_its_neighbour_is_found_in_a_finer_segmentation():
    """A generated clutter scene whose screwdriver the learned merge joins to what it touches: at the default
    merge nothing looks like a screwdriver; the second look in finer segmentations finds it (a piece
    that is a screwdriver first, posterior >= finer_min_posterior), with the rest of the table as neighbours."""
    from llm_handover.datasets.clutter import make_clutter_scene

    sc = make_clutter_scene(16, seed=9907).gs.scene
    assert sc.meta["object"] == "screwdriver"
    with pytest.raises(ObjectNotFoundError):
        locate_target(sc.frame, "screwdriver", config=GroundingConfig(finer_merge_thresholds=()))
    objseg, g = locate_target(sc.frame, "screwdriver")
    iou = (objseg.mask.data & sc.object_mask.data).sum() / (objseg.mask.data | sc.object_mask.data).sum()
    assert g.method.endswith("+finer") and ("over-segmentation" in g.reason or "stopped at" in g.reason)
    assert iou > 0.5 and g.confidence >= GroundingConfig().finer_min_posterior
    assert len(g.chosen) < g.n_instances and len(objseg.scene_points_cam) > len(objseg.points_cam) // 4


def test_an_absent_class_is_not_taken_from_an_object_that_looks_more_like_another():
    """Asked for a knife on a table without one: to the baseline a candidate's knife posterior passes
    min_posterior, but it looks more like another class -- ObjectNotFoundError saying so
    (named_top_class=False takes it). The default classifier gives no candidate the knife at all."""
    from llm_handover.datasets.clutter import make_clutter_scene
    from llm_handover.perception.grounding import BASELINE

    sc = make_clutter_scene(21, seed=9907).gs.scene
    assert "knife" not in {r["class"] for r in sc.meta["instances"]}
    with pytest.raises(ObjectNotFoundError, match="no object on the table looks like a knife"):
        locate_target(sc.frame, "knife")
    with pytest.raises(ObjectNotFoundError, match="looks more like"):
        locate_target(sc.frame, "knife", config=GroundingConfig(classifier=BASELINE))
    _, g = locate_target(sc.frame, "knife", config=GroundingConfig(classifier=BASELINE, named_top_class=False,
                                                                   finer_merge_thresholds=()))
    assert g.method.startswith("classifier:") and g.confidence >= GroundingConfig().min_posterior


def test_grounding_config_rejects_bad_finer_settings():
    from llm_handover.errors import ConfigError

    with pytest.raises(ConfigError, match="finer_merge_thresholds"):
        GroundingConfig(finer_merge_thresholds=(0.0,))
    with pytest.raises(ConfigError, match="finer_min_posterior"):
        GroundingConfig(finer_min_posterior=1.5)


def test_a_lone_object_that_is_not_the_named_class_is_refused(spoon_scene):
    """One spoon on the table, asked for a mug: neither classifier takes it for one -> ObjectNotFoundError
    that says what it looks like; lone_object_check=False keeps the paper's assumption (the one object is
    the one asked for); the spoon itself is still taken."""
    with pytest.raises(ObjectNotFoundError, match="the one object on the table does not look like a mug"):
        locate_target(spoon_scene.frame, "mug")
    _, g = locate_target(spoon_scene.frame, "mug", config=GroundingConfig(lone_object_check=False))
    assert g.method == "single-instance"
    assert locate_target(spoon_scene.frame, "spoon")[1].method == "single-instance"


def test_a_none_class_in_the_samples_lowers_the_12_posteriors_and_is_never_a_class(spoon_objseg, tmp_path):
    """Samples fitted with ``--none`` (candidates that are not one object): the 12 class posteriors sum to
    1 minus the ``none`` posterior, and ``none`` is never reported as a class."""
    import json
    from importlib import resources

    from llm_handover.perception.grounding import BASELINE, NONE_CLASS

    base = json.loads(resources.files("llm_handover.perception").joinpath("class_priors.json").read_text())
    base["samples"][NONE_CLASS] = base["samples"]["spoon"]  # spoon-shaped clouds are "not one object" too
    path = tmp_path / "priors_none.json"
    path.write_text(json.dumps(base))
    post, _, _ = classify_cloud(spoon_objseg.points_cam, spoon_objseg.table,
                                GroundingConfig(classifier=BASELINE, priors_path=str(path)))
    assert NONE_CLASS not in post and len(post) == 12
    assert 0.2 < sum(post.values()) < 0.9  # about half of the spoon's share went to "none"
