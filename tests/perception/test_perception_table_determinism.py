"""The table plane is reproducible: open3d's threaded RANSAC is not, the refit's fixed point is."""

from __future__ import annotations

import numpy as np

from llm_handover.perception.table import fit_table_plane


def test_refit_gives_the_same_plane_from_different_ransac_seeds():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.4, 0.4, size=(6000, 2))
    n_true = np.array([0.02, -0.74, -0.67])
    n_true /= np.linalg.norm(n_true)
    # a plane 0.6 m from the camera with 2 mm noise, plus clutter above it
    basis = np.linalg.svd(n_true[None])[2][1:]
    table = xy @ basis + (-0.6) * n_true[None] * -1 + rng.normal(0, 0.002, size=(6000, 1)) * n_true
    clutter = rng.uniform(-0.1, 0.1, size=(800, 3)) + 0.55 * n_true * -1 + 0.05 * n_true
    pts = np.vstack([table, clutter])
    fits = [fit_table_plane(pts, seed=s) for s in range(4)]
    for f in fits[1:]:
        assert np.array_equal(f.plane.normal, fits[0].plane.normal) and f.plane.offset == fits[0].plane.offset
    assert abs(abs(fits[0].plane.normal @ n_true) - 1) < 1e-4
