"""core.geometry: the cylinder axis from surface normals."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.errors import InputError


def test_cylinder_axis_from_normals():
    from llm_handover.core.geometry import cylinder_axis_from_normals

    phi = np.linspace(0, np.pi, 200)  # half a cylinder seen, axis along (1, 1, 0)/sqrt(2)
    a = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    u, v = np.array([0.0, 0.0, 1.0]), np.cross(a, [0.0, 0.0, 1.0])
    N = np.outer(np.cos(phi), u) + np.outer(np.sin(phi), v)
    axis, wall, ratio = cylinder_axis_from_normals(N)
    assert abs(axis @ a) > 0.999 and wall == 1.0 and ratio < 1e-6
    with pytest.raises(InputError, match="at least 3"):
        cylinder_axis_from_normals(N[:2])
    with pytest.raises(InputError, match="all zero"):
        cylinder_axis_from_normals(np.zeros((5, 3)))
