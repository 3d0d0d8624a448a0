"""extend_arms: a two-armed tool's handles begin where the object forks."""

from __future__ import annotations

import numpy as np

from llm_handover.part_reasoning.arms import extend_arms


def _strip(x0, x1, yc, width, rng, n=400, yslope=0.0):
    x = rng.uniform(x0, x1, n)
    y = yc + yslope * (x - x0) + rng.uniform(-width / 2, width / 2, n)
    return np.column_stack([x, y, np.full(n, 0.008)])


def _pliers(rng, label_at=0.09):
    """Jaws x in [0, 0.04], pivot disc up to 0.055, two arms diverging to x = 0.20; everything metal
    (x < label_at) labelled "jaws" as an appearance segmenter would, the rubber grips "handles"."""
    jaws = _strip(0.0, 0.04, 0.0, 0.010, rng)
    pivot = _strip(0.04, 0.055, 0.0, 0.020, rng, 200)
    arm_a = _strip(0.055, 0.20, 0.006, 0.010, rng, 800, yslope=0.15)
    arm_b = _strip(0.055, 0.20, -0.006, 0.010, rng, 800, yslope=-0.15)
    P = np.vstack([jaws, pivot, arm_a, arm_b])
    return {"jaws": P[P[:, 0] < label_at], "handles": P[P[:, 0] >= label_at]}


def test_shanks_labelled_as_jaws_go_to_the_handles():
    rng = np.random.default_rng(0)
    parts = _pliers(rng)
    out, dec = extend_arms(parts, "handles", np.array([0.0, 0.0, 1.0]))
    assert dec.applied and dec.moved and dec.moved["jaws"] > 100
    # every point on the arms (beyond the pivot, plus a slice of margin) is now the handles'
    assert out["jaws"][:, 0].max() < 0.066
    assert np.all(out["handles"][:, 0] > 0.045)
    # the jaws and the pivot stay with the jaws
    assert np.sum(out["jaws"][:, 0] < 0.05) == np.sum(parts["jaws"][:, 0] < 0.05)
    assert len(out["jaws"]) + len(out["handles"]) == sum(len(v) for v in parts.values())
    # the frame does not matter: the same cloud rotated, with the table normal rotated with it
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    _, dec_r = extend_arms({k: v @ R.T for k, v in parts.items()}, "handles", R @ np.array([0.0, 0.0, 1.0]))
    assert dec_r.moved == dec.moved


def test_no_fork_or_no_arms_part_leaves_the_parts_alone():
    rng = np.random.default_rng(1)
    up = np.array([0.0, 0.0, 1.0])
    # a knife: one strip, the human part is a singular handle -> not a two-armed grip
    knife = {"blade": _strip(0.0, 0.12, 0.0, 0.02, rng), "handle": _strip(0.12, 0.22, 0.0, 0.02, rng)}
    out, dec = extend_arms(knife, "handle", up)
    assert not dec.applied and all(np.array_equal(out[k], knife[k]) for k in knife)
    # "handles" named, but the arms touch all along (no gap across the axis): no fork
    closed = {"jaws": _strip(0.0, 0.09, 0.0, 0.012, rng), "handles": _strip(0.09, 0.2, 0.0, 0.02, rng)}
    out, dec = extend_arms(closed, "handles", up)
    assert not dec.applied and "no fork" in dec.reason
    assert all(np.array_equal(out[k], closed[k]) for k in closed)
