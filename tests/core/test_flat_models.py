"""Flat tree models: the packaged arrays answer exactly as the scikit-learn estimators fitted on the
packaged samples, they are up to date with those samples, and a stale file is not used."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core import flat_models as FM


def _rows(S: np.ndarray, rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Rows of ``S`` and perturbed ones that land in other leaves."""
    R = S[rng.integers(0, len(S), n)] + rng.normal(0, 0.3, (n, S.shape[1])) * S.std(0)
    return np.vstack([S[:: max(len(S) // n, 1)], R])


def test_the_packaged_flat_models_match_their_samples():
    """Both packaged files were flattened from the samples now in the package (else: run
    ``python3 scripts/flatten_models.py``)."""
    from importlib import resources

    pkg = resources.files("llm_handover.perception")
    for npz, samples in (("class_priors_forest.npz", "class_priors.json"), ("merge_model.npz", "merge_pairs.json"),
                         ("class_priors_net_forest.npz", "class_priors_net.json")):
        hit = FM.load_matching(npz, pkg.joinpath(samples).read_text())
        assert hit is not None, f"{npz} is stale: run python3 scripts/flatten_models.py"
        assert hit[1]["samples"] == samples


def test_the_packaged_grounding_trees_answer_bit_for_bit_as_the_fitted_forest():
    from llm_handover.perception.grounding import _flat_trees, _trees, load_priors

    flat, clf = _flat_trees(None), _trees(None)
    S = np.vstack([v[:, :5] for v in load_priors(None)["samples"].values() if len(v)])
    X = _rows(S, np.random.default_rng(0))
    assert np.array_equal(clf.predict_proba(X), flat.predict_proba(X))
    assert np.array_equal(clf.predict_proba(X[:1]), flat.predict_proba(X[:1]))
    assert list(flat.classes_) == list(clf.classes_)


def test_the_packaged_shape_net_trees_answer_bit_for_bit_as_the_fitted_forest():
    from llm_handover.perception.grounding import NET_TREES, _columns, _flat_trees, _trees, load_priors

    pri = load_priors(None, NET_TREES)
    flat, clf = _flat_trees(None, NET_TREES), _trees(None, NET_TREES)
    cols = _columns(pri, NET_TREES)
    assert len(cols) == 17
    S = np.vstack([v[:, cols] for v in pri["samples"].values() if len(v)])
    X = _rows(S, np.random.default_rng(3))
    assert np.array_equal(clf.predict_proba(X), flat.predict_proba(X))


def test_the_packaged_merge_model_answers_bit_for_bit_as_the_fitted_one():
    import json
    from importlib import resources

    from llm_handover.perception.instances import _merge_forest, fit_merge_classifier

    text = resources.files("llm_handover.perception").joinpath("merge_pairs.json").read_text()
    clf, columns, _ = fit_merge_classifier(text)
    model = _merge_forest(None)
    assert model.columns == columns
    S = np.asarray(json.loads(text)["X"], float)
    X = _rows(S, np.random.default_rng(1))
    assert np.array_equal(clf.predict_proba(X), model.clf.predict_proba(X))


def test_flat_boosting_with_missing_values_and_a_round_trip(tmp_path):
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(2)
    X = rng.normal(size=(600, 4))
    y = (X[:, 0] + 0.5 * X[:, 1] ** 2 > 0.3).astype(int)
    X[rng.random(X.shape) < 0.1] = np.nan  # missing values go where each split learned to send them
    clf = HistGradientBoostingClassifier(max_iter=40, random_state=0).fit(X, y)
    flat = FM.flatten(clf)
    Xt = rng.normal(size=(300, 4))
    Xt[rng.random(Xt.shape) < 0.1] = np.nan
    assert np.array_equal(clf.predict_proba(Xt), flat.predict_proba(Xt))
    path = FM.save_flat(tmp_path / "m.npz", flat, "samples v1", note="test")
    back, info = FM.load_flat(path.read_bytes())
    assert info["kind"] == "boosting" and info["note"] == "test" and info["source_sha256"] == FM.sha256_text("samples v1")
    assert np.array_equal(back.predict_proba(Xt), flat.predict_proba(Xt))


def test_a_stale_packaged_model_is_not_used():
    assert FM.load_matching("merge_model.npz", "other samples") is None
    assert FM.load_matching("no_such_model.npz", "") is None


def test_other_estimators_are_refused():
    from sklearn.linear_model import LogisticRegression

    with pytest.raises(Exception, match="cannot flatten"):
        FM.flatten(LogisticRegression())
