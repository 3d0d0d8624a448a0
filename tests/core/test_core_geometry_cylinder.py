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


def test_cylinder_axis_with_an_end_face_in_view():
    """A lying mug seen from its bottom: a third of the normals are the flat bottom's, which swamps the
    plain estimate; the end-face-aware one finds the axis and reports the face's share."""
    from llm_handover.core.geometry import cylinder_axis_from_normals, cylinder_axis_with_end_faces

    rng = np.random.default_rng(1)
    a = np.array([0.5, 0.85, 0.15]) / np.linalg.norm([0.5, 0.85, 0.15])
    u = np.cross(a, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    phi = rng.uniform(0.3, 1.6, 400)  # a narrow strip of wall, as a camera near the axis sees it
    wall = np.outer(np.cos(phi), u) + np.outer(np.sin(phi), v)
    bottom = np.tile(-a, (250, 1)) + rng.normal(0, 0.03, (250, 3))
    N = np.vstack([wall, bottom]) + rng.normal(0, 0.02, (650, 3))
    plain, *_ = cylinder_axis_from_normals(N)
    assert abs(plain @ a) < 0.5  # the plain estimate is wrong here
    axis, wall_frac, ratio, end = cylinder_axis_with_end_faces(N)
    assert abs(axis @ a) > 0.99
    assert end == pytest.approx(250 / 650, abs=0.05) and wall_frac > 0.9
    # without an end face it agrees with the plain estimate
    axis2, *_ = cylinder_axis_with_end_faces(wall)
    assert abs(axis2 @ cylinder_axis_from_normals(wall)[0]) > 0.999
    with pytest.raises(InputError, match="at least 3"):
        cylinder_axis_with_end_faces(N[:2])
