"""The circle fit on the partial arcs one view sees (90-120 deg of a 4 cm mug), against the true radius."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.geometry import _kasa_circle, fit_circle, robust_circle
from llm_handover.errors import InputError

R_TRUE = 0.04


def _arc(rng, span_deg: float, noise_m: float, n: int = 300) -> np.ndarray:
    th = np.radians(rng.uniform(0, 360) + np.linspace(0, span_deg, n))
    centre = rng.uniform(-0.3, 0.3, 2)
    return centre + R_TRUE * np.column_stack([np.cos(th), np.sin(th)]) + rng.normal(0, noise_m, (n, 2))


@pytest.mark.parametrize("span_deg", [90, 105, 120])
def test_fit_circle_radius_on_partial_arcs(span_deg):
    rng = np.random.default_rng(span_deg)
    arcs = [_arc(rng, span_deg, noise_m=0.0015) for _ in range(40)]  # RealSense-like 1.5 mm depth noise
    taubin = np.array([fit_circle(a)[1] for a in arcs]) - R_TRUE
    kasa = np.array([_kasa_circle(a)[1] for a in arcs]) - R_TRUE
    assert abs(np.median(taubin)) < 0.0005, f"Taubin radius off by {np.median(taubin) * 1e3:.2f} mm"
    # the old Kasa fit under-estimates the radius here by millimetres (what the switch fixed)
    assert np.median(kasa) < -0.0015 if span_deg <= 105 else np.median(kasa) < -0.0008


def test_fit_circle_exact_points_and_degenerate_input():
    th = np.radians(np.linspace(10, 110, 7))
    c, r = fit_circle(np.column_stack([1.0 + 0.05 * np.cos(th), -2.0 + 0.05 * np.sin(th)]))
    assert np.allclose(c, [1.0, -2.0], atol=1e-9) and abs(r - 0.05) < 1e-9
    with pytest.raises(InputError, match="at least 3 points"):
        fit_circle(np.zeros((2, 2)))
    c, r = fit_circle(np.column_stack([np.linspace(0, 1, 10), np.zeros(10)]))  # collinear: finite answer
    assert np.all(np.isfinite(c)) and np.isfinite(r)


def test_robust_circle_ignores_a_handle():
    rng = np.random.default_rng(3)
    th = np.radians(np.linspace(0, 200, 300))
    body = R_TRUE * np.column_stack([np.cos(th), np.sin(th)]) + rng.normal(0, 0.0005, (300, 2))
    handle = np.column_stack([rng.uniform(0.045, 0.065, 40), rng.uniform(-0.01, 0.01, 40)])  # beside the body
    c, r, kept = robust_circle(np.vstack([body, handle]))
    assert abs(r - R_TRUE) < 0.001 and np.linalg.norm(c) < 0.001 and kept[:len(body)].mean() > 0.95 and kept[len(body):].mean() < 0.1
