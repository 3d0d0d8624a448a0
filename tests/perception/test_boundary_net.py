"""The instance-boundary net (perception/boundary_net.py): its inputs and targets, the numpy forward pass
against torch's, determinism, a tiny overfit, and its pair feature on a synthetic scene of touching boxes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from llm_handover.perception.boundary_net import (
    INPUT_CHANNELS,
    BoundaryNet,
    boundary_inputs,
    boundary_map,
    boundary_targets,
    load_boundary_net,
)
from llm_handover.perception.object_segmentation import DepthSegmenter

from perception_scenes import Prim, render

REPO = Path(__file__).resolve().parents[2]


def _train_module():
    spec = importlib.util.spec_from_file_location("train_boundary_net", REPO / "scripts" / "train_boundary_net.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _two_boxes(gap_m: float = 0.0, colours=((180, 60, 60), (180, 60, 60))):
    """Two boxes of different heights side by side (touching at ``gap_m`` 0), object ids 0 and 1."""
    a = Prim("box", (0.08, 0.10, 0.05), (-0.04 - gap_m / 2, 0.0, 0.025), colours[0], "a", obj=0)
    b = Prim("box", (0.08, 0.10, 0.035), (0.04 + gap_m / 2, 0.0, 0.0175), colours[1], "b", obj=1)
    sc = render([a, b], eye=(0.0, -0.3, 0.45), noise_m=0.0005, seed=1)
    return sc


def test_inputs_targets_and_map_have_the_documented_shapes():
    sc = _two_boxes()
    cl = DepthSegmenter().clusters(sc.frame)
    x = boundary_inputs(sc.frame, cl)
    assert x.shape == (len(INPUT_CHANNELS),) + cl.labels.shape and x.dtype == np.float32
    assert np.isfinite(x).all()
    g = np.zeros((6, 8), np.int32)
    g[1:5, 1:4], g[1:5, 4:7] = 1, 2
    y, w = boundary_targets(g, g > 0)
    assert y.shape == w.shape == (1, 6, 8)
    assert y[0, 2, 2:6].all() and not y[0, 2, 1] and not y[0, 2, 6]  # a band of 2 px on each side
    b = boundary_map(sc.frame, cl)
    assert b.shape == cl.labels.shape and 0.0 <= b.min() and b.max() <= 1.0
    np.testing.assert_array_equal(b, boundary_map(sc.frame, cl))  # deterministic


def test_numpy_forward_equals_torch():
    torch = pytest.importorskip("torch")
    mod = _train_module()
    torch.manual_seed(3)
    model = mod.build_model(8)
    net = mod.to_numpy_net(model)
    x = np.random.default_rng(0).normal(size=(1, len(INPUT_CHANNELS), 37, 45)).astype(np.float32)
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()[0]
    np.testing.assert_allclose(net.logits(x[0]), ref, atol=2e-5)
    assert net.radius_px == sum(mod.DILATIONS)


def test_the_shipped_net_round_trips_and_a_wrong_shape_is_a_typed_error(tmp_path):
    from llm_handover.errors import InputError

    net = load_boundary_net()
    f = tmp_path / "n.npz"
    net.save(f, "test")
    x = np.random.default_rng(1).normal(size=(len(INPUT_CHANNELS), 20, 24)).astype(np.float32)
    np.testing.assert_array_equal(BoundaryNet.load(f).logits(x), net.logits(x))
    with pytest.raises(InputError, match="retrain"):
        BoundaryNet([(np.zeros((4, 3, 3, 3)), np.zeros(4), 1)])


def test_a_tiny_net_overfits_two_scenes_of_touching_boxes():
    """The training recipe learns the boundary band of two scenes: 8 channels, 150 steps (the band is
    4 % of the pixels; the tiny net finds all of it, about twice as wide)."""
    torch = pytest.importorskip("torch")
    mod = _train_module()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    data = []
    for gap, cols in ((0.0, ((180, 60, 60), (180, 60, 60))), (0.0, ((60, 60, 180), (60, 60, 180)))):
        sc = _two_boxes(gap, cols)
        cl = DepthSegmenter().clusters(sc.frame)
        above = cl.labels > 0
        obj = sc.object_mask.data[::2, ::2][: above.shape[0], : above.shape[1]]
        x = boundary_inputs(sc.frame, cl)
        y, w = boundary_targets(np.where(above, np.where(obj, 1, 2), 0), above)  # box a 1, box b 2
        data.append((x, y, w))
    model = mod.build_model(8)
    mod.train_steps(model, data, np.random.default_rng(0), 150, 4, 40, lr=5e-3, pos_weight=5.0)
    s = mod.edge_scores(mod.to_numpy_net(model), data)
    assert s["positives"] > 400 and s["recall"] > 0.85 and s["precision"] > 0.35 and s["accuracy"] > 0.94, s


def test_the_net_feature_is_higher_on_a_border_between_objects_than_inside_one():
    """Two same-coloured boxes touching: along their true border the boundary net's mean is higher than
    along a cut through the middle of one box (the pair feature ``net_boundary_mean``)."""
    from llm_handover.perception.instances import PAIR_FEATURES, _segment_clouds, _segment_pairs, InstanceConfig, pair_features

    sc = _two_boxes()
    cl = DepthSegmenter().clusters(sc.frame)
    b = boundary_map(sc.frame, cl)
    above = cl.labels > 0
    obj = sc.object_mask.data[::2, ::2][: above.shape[0], : above.shape[1]]
    seg = np.where(above, np.where(obj, 1, 2), 0).astype(np.int32)
    cols = np.nonzero(obj.any(axis=0))[0]
    mid = int(np.median(cols))
    seg[:, :mid][seg[:, :mid] == 1] = 3  # box a cut in two along its middle column
    cfg = InstanceConfig(merge="learned")
    direct, pairs = _segment_pairs(sc.frame, cl, seg, cfg)
    f = pair_features(sc.frame, cl, seg, 3, pairs, direct, _segment_clouds(sc.frame, cl, seg), boundary=b)
    k = PAIR_FEATURES.index("net_boundary_mean")
    assert (1, 2) in f and (1, 3) in f
    # (measured with the shipped net: 0.07 against 0.009 -- these flat-coloured boxes are unlike the
    # generator's scenes it was trained on, so the absolute level is low; the order is what counts)
    assert f[(1, 2)][k] > 3 * f[(1, 3)][k] and f[(1, 2)][k] > 0.03, (f[(1, 2)][k], f[(1, 3)][k])
    assert pair_features(sc.frame, cl, seg, 3, pairs, direct, _segment_clouds(sc.frame, cl, seg))[(1, 2)][k] == -1.0
