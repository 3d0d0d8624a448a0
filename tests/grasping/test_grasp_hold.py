"""grasping.hold: the perceived-geometry features of a grasp's hold, and the logistic hold model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import ConfigError, InputError
from llm_handover.grasping.gripper import PANDA
from llm_handover.grasping.hold import FEATURES, HoldModel, hold_features, hold_probabilities

from _shapes import bar_surface


def _top_down(x, z=0.01, width=0.02):
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # x along the bar, closing across, down
    T[:3, 3] = [x, 0.0, z]
    return Grasp(pose=T, width=width, score=0.4, frame="world")


@pytest.fixture()
def bar():
    """A 20 cm bar along x (2 cm wide, 2 cm tall) on a z-up table, with its side normals."""
    P, N = bar_surface(-0.10, 0.10, 0.01, 0.0, 0.02)
    return P, N, TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, "world")


def test_features_of_a_middle_and_an_end_grasp(bar):
    P, N, table = bar
    F = hold_features([_top_down(0.0), _top_down(0.10), _top_down(0.05)], P, N, table)
    assert F.shape == (3, len(FEATURES))
    f = {name: F[:, k] for k, name in enumerate(FEATURES)}
    # the pads are filled in the middle, half of them hangs over the bar's end
    assert f["cover_x"][0] >= 0.85  # 16 of 17.6 mm on the 1 mm grid
    assert 0.4 <= f["cover_x"][1] <= 0.6
    assert f["cover_z"][0] == pytest.approx(1.0, abs=0.1)
    # the pads press the side faces: normals along the closing axis
    assert f["normal_y"][0] > 0.6 and f["normal_x"][0] < 0.05
    assert f["approach_down"] == pytest.approx([1, 1, 1]) and f["closing_vertical"] == pytest.approx([0, 0, 0])
    assert f["width"][0] == pytest.approx(0.02 / PANDA.max_width)
    # the weight (at the centroid, near x = 0) twists the end grasp about its closing axis by ~10 cm
    assert f["torque_arm_y_m"][1] == pytest.approx(0.10, abs=0.01) and f["torque_arm_y_m"][0] < 0.005
    assert f["torque_arm_y_m"][2] == pytest.approx(0.05, abs=0.01)
    assert f["com_distance_rel"][1] == pytest.approx(0.5, abs=0.05)
    assert f["object_length_m"][0] == pytest.approx(0.20, abs=0.01)
    assert f["grasp_height_m"][0] == pytest.approx(0.01) and f["score"][0] == pytest.approx(0.4)
    # without normals the normal features are neutral
    assert np.allclose(hold_features([_top_down(0.0)], P, None, table)[0, 2:5], 0.5)


def test_features_reject_bad_input(bar):
    P, N, table = bar
    with pytest.raises(InputError):
        hold_features([_top_down(0.0)], np.zeros((0, 3)), None, table)
    with pytest.raises(InputError):
        hold_features([_top_down(0.0)], P, N[:10], table)


def _model(coef_cover=2.0):
    n = len(FEATURES)
    coef = np.zeros(n)
    coef[FEATURES.index("cover_x")] = coef_cover
    return HoldModel(tuple(FEATURES), np.full(n, 0.5), np.ones(n), coef, 0.5, {"note": "test"})


def test_model_predicts_and_round_trips(bar, tmp_path):
    P, N, table = bar
    m = _model()
    p = hold_probabilities([_top_down(0.0), _top_down(0.10)], P, N, table, model=m)
    assert 0.0 < p[1] < p[0] < 1.0  # fuller pads, likelier to hold under this model
    path = tmp_path / "m.json"
    path.write_text(json.dumps(m.to_dict()))
    m2 = HoldModel.load(path)
    F = hold_features([_top_down(0.03)], P, N, table)
    assert m2.predict(F) == pytest.approx(m.predict(F))
    with pytest.raises(InputError):
        m.predict(np.zeros((1, 3)))


def test_bad_model_files_are_config_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        HoldModel.load(bad)
    with pytest.raises(ConfigError, match="not found"):
        HoldModel.load(tmp_path / "missing.json")
    d = _model().to_dict()
    d["coef"] = d["coef"][:3]
    bad.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="coef"):
        HoldModel.load(bad)
    d = _model().to_dict()
    d["features"][0] = "colour"
    bad.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="unknown feature"):
        HoldModel.load(bad)
    bad.write_text(json.dumps({"mean": []}))
    with pytest.raises(ConfigError, match="not a hold model"):
        HoldModel.load(bad)


def test_shipped_model_loads_and_prefers_the_full_middle_grasp(bar):
    """The shipped model (fitted by benchmarks/train_hold_model.py on simulated trials) gives the pads
    full in the middle of a bar a better chance than the ones hanging over its end."""
    P, N, table = bar
    m = HoldModel.load()
    assert set(FEATURES) <= set(m.features) and m.info.get("n_trials", 0) > 500
    for cls in (None, "bottle", "hammer"):
        p = hold_probabilities([_top_down(0.0), _top_down(0.10)], P, N, table, object_name=cls)
        assert np.all((p > 0) & (p < 1)) and p[0] > p[1]


def test_per_class_terms_apply_to_the_named_class_only(bar):
    """A model with ``class:<name>`` indicator features (fitted with ``train_hold_model.py fit --by-class``)
    shifts the estimate for that class only; an unknown or missing class gets none of the terms, and an
    indicator for a class outside the catalog is a configuration error."""
    P, N, table = bar
    base = _model()
    names = tuple(FEATURES) + ("class:bottle",)
    n = len(names)
    m = HoldModel(names, np.r_[base.mean, 0.0], np.r_[base.scale, 1.0], np.r_[base.coef, -2.0], 0.5, {})
    F = hold_features([_top_down(0.0)], P, N, table)
    assert m.predict(F, "bottle")[0] < m.predict(F, "hammer")[0]
    assert m.predict(F, "hammer") == pytest.approx(m.predict(F))
    assert m.predict(F) == pytest.approx(base.predict(F))
    p = hold_probabilities([_top_down(0.0)], P, N, table, model=m, object_name="bottle")
    assert p == pytest.approx(m.predict(F, "bottle"))
    with pytest.raises(ConfigError):
        HoldModel(tuple(FEATURES) + ("class:teapot",), np.zeros(n), np.ones(n), np.zeros(n), 0.0, {})


def test_per_class_slopes_scale_a_feature_for_the_named_class_only(bar):
    """``class:<name>*<feature>`` terms (``train_hold_model.py fit --class-slopes``): the feature's value
    for that class, 0 for every other; a slope on an unknown feature is a configuration error."""
    P, N, table = bar
    base = _model()
    names = tuple(FEATURES) + ("class:bottle*cover_x",)
    n = len(names)
    m = HoldModel(names, np.r_[base.mean, 0.0], np.r_[base.scale, 1.0], np.r_[base.coef, -3.0], 0.5, {})
    full, over = hold_features([_top_down(0.0), _top_down(0.10)], P, N, table)
    assert full[FEATURES.index("cover_x")] > over[FEATURES.index("cover_x")]
    F = np.vstack([full, over])
    # for a bottle the slope pulls the well-covered grasp down by more than the one over the end
    drop = np.log(m.predict(F, "hammer") / (1 - m.predict(F, "hammer"))) - np.log(
        m.predict(F, "bottle") / (1 - m.predict(F, "bottle")))
    assert drop == pytest.approx(3.0 * F[:, FEATURES.index("cover_x")])
    assert m.predict(F, "hammer") == pytest.approx(base.predict(F))
    with pytest.raises(ConfigError):
        HoldModel(tuple(FEATURES) + ("class:bottle*colour",), np.zeros(n), np.ones(n), np.zeros(n), 0.0, {})


def test_boosted_model_round_trip_and_the_shipped_ensemble(bar, tmp_path):
    """A boosted hold model (``train_hold_model.py fit-boost``) answers as the fitted scikit-learn model on
    the features plus the class indicators, survives its .npz, and the shipped estimate is the mean of the
    logistic and the boosted model; a file that is not a flat model is a configuration error."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    from llm_handover.core.catalog import CLASSES
    from llm_handover.core.flat_models import flatten, save_flat
    from llm_handover.grasping.hold import BoostedHoldModel, HoldEnsemble, load_hold_model

    rng = np.random.default_rng(0)
    X = rng.random((300, len(FEATURES) + len(CLASSES)))
    y = X[:, 0] + 0.3 * X[:, len(FEATURES)] > 0.6
    clf = HistGradientBoostingClassifier(max_iter=20, random_state=0).fit(X, y)
    path = save_flat(tmp_path / "boost.npz", flatten(clf), "test", n_trials=300)
    m = load_hold_model(path)
    assert isinstance(m, BoostedHoldModel) and m.info["n_trials"] == 300
    F = X[:5, :len(FEATURES)]
    rows = np.column_stack([F, np.tile([1.0 if c == CLASSES[0] else 0.0 for c in CLASSES], (5, 1))])
    assert np.array_equal(m.predict(F, CLASSES[0]), clf.predict_proba(rows)[:, 1])
    with pytest.raises(InputError):
        m.predict(F[:, :3])
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="not a flat model"):
        load_hold_model(bad)
    with pytest.raises(ConfigError, match="not found"):
        load_hold_model(tmp_path / "missing.npz")

    P, N, table = bar
    shipped = load_hold_model("shipped")
    assert isinstance(shipped, HoldEnsemble) and len(shipped.members) == 2
    Fb = hold_features([_top_down(0.0), _top_down(0.10)], P, N, table)
    for cls in (None, "bottle"):
        mean = np.mean([mm.predict(Fb, cls) for mm in shipped.members], axis=0)
        assert np.allclose(shipped.predict(Fb, cls), mean)
        assert np.allclose(hold_probabilities([_top_down(0.0), _top_down(0.10)], P, N, table, object_name=cls), mean)
    assert BoostedHoldModel.load().info["n_trials"] > 1000
