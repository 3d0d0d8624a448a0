"""Hand-made surface samples shared by the grasping tests."""

from __future__ import annotations

import numpy as np


def bar_surface(x0, x1, half_w, z0, z1, step=0.001) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples of an axis-aligned box x in [x0, x1], y in +-half_w, z in [z0, z1] -- its two
    side faces and its top -- and their outward unit normals."""
    xs = np.arange(x0, x1 + 1e-9, step)
    zs = np.arange(z0, z1 + 1e-9, step)
    ys = np.arange(-half_w, half_w + 1e-9, step)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    sides = [np.column_stack([X.ravel(), np.full(X.size, s * half_w), Z.ravel()]) for s in (-1, 1)]
    normals = [np.tile([0.0, s, 0.0], (X.size, 1)) for s in (-1, 1)]
    X2, Y2 = np.meshgrid(xs, ys, indexing="ij")
    top = np.column_stack([X2.ravel(), Y2.ravel(), np.full(X2.size, z1)])
    return np.vstack([*sides, top]), np.vstack([*normals, np.tile([0.0, 0.0, 1.0], (len(top), 1))])
