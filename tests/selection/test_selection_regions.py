"""The lever region rule on hand-made clouds: a stapler-like arm over a base with a hinge block."""

from __future__ import annotations

import numpy as np

from llm_handover.selection.regions import human_region

UP = np.array([0.0, 0.0, 1.0])


def _box(rng, lo, hi, n):
    return rng.uniform(lo, hi, size=(n, 3))


def _stapler(rng, hinge_at_low_x=True):
    # base 0..0.14 m long, 1 cm tall, with a 3 cm hinge block at one end; arm 0.005..0.13 at 3.5 cm
    base = _box(rng, [0.0, -0.018, 0.0], [0.14, 0.018, 0.01], 800)
    x0 = 0.0 if hinge_at_low_x else 0.12
    hinge = _box(rng, [x0, -0.018, 0.0], [x0 + 0.02, 0.018, 0.031], 200)
    arm = _box(rng, [0.005, -0.02, 0.03], [0.13, 0.02, 0.037], 1500)
    # a camera above sees the hinge block's top edge beside the arm, not under it
    hinge = hinge[np.abs(hinge[:, 1]) > 0.012]
    return {"base": np.vstack([base, hinge]), "upper arm": arm}


def test_free_half_of_a_lever_is_the_human_region():
    rng = np.random.default_rng(0)
    for hinge_low in (True, False):
        parts = _stapler(rng, hinge_low)
        out, dec = human_region(parts, "upper arm", UP)
        assert dec.applied, dec.reason
        free, rest = out["upper arm"], out["upper arm (rest)"]
        assert len(free) + len(rest) == len(parts["upper arm"])
        if hinge_low:
            assert free[:, 0].mean() > rest[:, 0].mean()
        else:
            assert free[:, 0].mean() < rest[:, 0].mean()
        assert "turns about" in dec.reason


def test_part_beside_another_is_unchanged():
    rng = np.random.default_rng(1)
    body = _box(rng, [0.0, 0.0, 0.0], [0.08, 0.08, 0.10], 2000)
    handle = _box(rng, [0.08, 0.03, 0.02], [0.11, 0.05, 0.08], 300)  # a mug handle beside the body
    out, dec = human_region({"body": body, "handle": handle}, "handle", UP)
    assert not dec.applied and set(out) == {"body", "handle"}
    np.testing.assert_array_equal(out["handle"], handle)


def test_symmetric_lever_is_ambiguous():
    rng = np.random.default_rng(2)
    base = _box(rng, [0.0, -0.018, 0.0], [0.14, 0.018, 0.01], 800)
    arm = _box(rng, [0.005, -0.02, 0.03], [0.13, 0.02, 0.037], 1500)
    out, dec = human_region({"base": base, "upper arm": arm}, "upper arm", UP)
    assert not dec.applied and "neither end" in dec.reason
    assert len(out["upper arm"]) == 1500


def test_the_end_the_part_below_sticks_out_of_is_the_free_end_even_when_the_nose_dips():
    # the base (anvil) sticks out 2 cm in front of the arm; the arm's nose dips toward it, so the front
    # gap is the smaller one and the gap cue alone would call the front the joint
    rng = np.random.default_rng(3)
    for front_high in (True, False):
        base = _box(rng, [0.0, -0.018, 0.0], [0.15, 0.018, 0.01], 900)
        arm = _box(rng, [0.0, -0.02, 0.03], [0.13, 0.02, 0.037], 1500)
        nose = arm[:, 0] > 0.10
        arm[nose, 2] -= 0.012 * (arm[nose, 0] - 0.10) / 0.03
        if not front_high:
            base[:, 0], arm[:, 0] = 0.15 - base[:, 0], 0.15 - arm[:, 0]
        out, dec = human_region({"base": base, "upper arm": arm}, "upper arm", UP)
        assert dec.applied and "sticks out" in dec.reason, dec.reason
        free, rest = out["upper arm"], out["upper arm (rest)"]
        assert (free[:, 0].mean() > rest[:, 0].mean()) == front_high
