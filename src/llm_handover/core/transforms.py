"""Rigid transforms, named the pytransform3d way.

Conventions (docs/conventions.md): 4x4 homogeneous float64 matrices at every public boundary; a
transform called ``a2b`` maps coordinates in frame ``a`` to frame ``b``; units are metres and radians.
"""

from __future__ import annotations

import numpy as np

from llm_handover.errors import InputError

_ORTHO_TOL = 1e-4
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW_TOL = 1e-6 + 1e-5 * np.abs(_LAST_ROW)  # np.allclose's atol + rtol * |b|
_EYE3 = np.eye(3)


def check_transform(a2b: object, name: str = "transform") -> np.ndarray:
    """Return ``a2b`` as a read-only float64 (4, 4) rigid transform, or raise :class:`InputError`."""
    arr = np.asarray(a2b, dtype=np.float64)
    if arr.shape != (4, 4):
        raise InputError(f"{name} must be a 4x4 homogeneous matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or inf values")
    if not (np.abs(arr[3] - _LAST_ROW) <= _LAST_ROW_TOL).all():  # np.allclose(atol=1e-6), without its overhead
        raise InputError(f"{name} last row must be [0, 0, 0, 1], got {arr[3].tolist()}")
    _check_rotation_block(arr[:3, :3], f"{name} rotation block")
    out = arr.copy()
    out.setflags(write=False)
    return out


def check_rotation(R: object, name: str = "rotation") -> np.ndarray:
    """Return ``R`` as a float64 (3, 3) proper rotation matrix, or raise :class:`InputError`."""
    arr = np.asarray(R, dtype=np.float64)
    if arr.shape != (3, 3):
        raise InputError(f"{name} must be 3x3, got shape {arr.shape}")
    _check_rotation_block(arr, name)
    return arr


def _check_rotation_block(arr: np.ndarray, name: str) -> None:
    """:func:`check_rotation`'s tests on a float64 (3, 3) array: orthonormal within ``_ORTHO_TOL``, det > 0
    (the determinant of an orthonormal matrix is +-1, so its sign is exact from the rows' triple product)."""
    err = float(np.abs(arr @ arr.T - _EYE3).max())
    if err > _ORTHO_TOL:
        raise InputError(f"{name} is not orthonormal (max |R R^T - I| = {err:.2e}); re-orthonormalise it")
    (a, b, c), (d, e, f), (g, h, i) = arr.tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if det < 0:
        raise InputError(f"{name} is a reflection (det = {det:.3f}), expected a proper rotation (det = +1)")


def check_points(points: object, name: str = "points") -> np.ndarray:
    """Return ``points`` as a float64 (N, 3) array with finite values, or raise :class:`InputError`."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or inf values")
    return arr


def transform_from(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Build a 4x4 transform from a rotation matrix and a translation vector."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def invert_transform(a2b: np.ndarray) -> np.ndarray:
    """Return ``b2a`` for a rigid ``a2b`` (closed form, no general matrix inverse)."""
    R = a2b[:3, :3]
    p = a2b[:3, 3]
    b2a = np.eye(4)
    b2a[:3, :3] = R.T
    b2a[:3, 3] = -R.T @ p
    return b2a


def transform_points(a2b: np.ndarray, points_a: np.ndarray) -> np.ndarray:
    """Map (N, 3) points from frame a to frame b."""
    pts = np.asarray(points_a, dtype=np.float64)
    return pts @ a2b[:3, :3].T + a2b[:3, 3]


def rotate_vectors(a2b: np.ndarray, vectors_a: np.ndarray) -> np.ndarray:
    """Rotate (N, 3) direction vectors from frame a to frame b (no translation)."""
    return np.asarray(vectors_a, dtype=np.float64) @ a2b[:3, :3].T


def matrix_from_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation matrix of ``angle_rad`` about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(a)
    if n < 1e-12:
        return np.eye(3)
    x, y, z = a / n
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def matrices_from_axis_angle(axes: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """:func:`matrix_from_axis_angle` for many axes (n, 3) and angles (n,):
    (n, 3, 3); an axis shorter than 1e-12 gives the identity."""
    axes = np.asarray(axes, float).reshape(-1, 3)
    angles = np.broadcast_to(np.asarray(angles_rad, float), (len(axes),))
    n = np.linalg.norm(axes, axis=1)
    ok = n >= 1e-12
    x, y, z = (axes / np.where(ok, n, 1.0)[:, None]).T
    c, s = np.cos(angles), np.sin(angles)
    C = 1.0 - c
    R = np.stack([
        np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], axis=-1),
        np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], axis=-1),
        np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], axis=-1),
    ], axis=1)
    R[~ok] = np.eye(3)
    return R


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation that maps unit direction ``a`` onto unit direction ``b``."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-9:
        if c > 0:
            return np.eye(3)
        # 180 degrees about any axis perpendicular to a
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return matrix_from_axis_angle(perp, np.pi)
    return matrix_from_axis_angle(v, np.arctan2(np.linalg.norm(v), c))


def rotations_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`rotation_between` from each row of ``a`` (n, 3) to the one direction ``b``: (n, 3, 3)."""
    a = np.asarray(a, float).reshape(-1, 3)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v = np.cross(a, b)
    nv = np.linalg.norm(v, axis=1)
    out = matrices_from_axis_angle(v, np.arctan2(nv, a @ b))
    for i in np.flatnonzero(nv < 1e-9):  # parallel (identity) or opposite (a half turn)
        out[i] = rotation_between(a[i], b)
    return out


def orthonormal_frame_from_z_y(z_axis: np.ndarray, y_hint: np.ndarray) -> np.ndarray:
    """Rotation whose +z is ``z_axis`` and whose +y is ``y_hint`` made orthogonal to it (x = y x z)."""
    z = np.asarray(z_axis, float)
    z = z / np.linalg.norm(z)
    y = np.asarray(y_hint, float) - np.dot(y_hint, z) * z
    ny = np.linalg.norm(y)
    if ny < 1e-9:
        raise InputError("y_hint is parallel to z_axis; cannot build a frame")
    y = y / ny
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``cam2world`` of an OpenCV camera (x right, y down, z forward) at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return transform_from(np.column_stack([x, y, z]), eye)


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two direction vectors, in degrees."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of the rotation ``R`` (3x3, or the rotation block of a 4x4), degrees."""
    R = np.asarray(R, float)[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
