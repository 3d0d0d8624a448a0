"""core.geometry.extrude_along_view: the conservative hidden side of a single-view surface."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.geometry import extrude_along_view
from llm_handover.core.types import TablePlane
from llm_handover.errors import InputError


def test_points_repeat_along_their_rays_up_to_the_depth():
    P = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5]])
    Q = extrude_along_view(P, 0.03, step_m=0.01, voxel_m=0)
    assert len(Q) == 8
    for p in P:  # every copy lies on p's ray, beyond p, at most 3 cm behind it
        d = p / np.linalg.norm(p)
        on = [q for q in Q if np.linalg.norm(np.cross(q, d)) < 1e-9]
        t = sorted(float(np.linalg.norm(q) - np.linalg.norm(p)) for q in on)
        assert t == pytest.approx([0.0, 0.01, 0.02, 0.03])


def test_table_clips_and_voxels_merge():
    # camera looking down +z at a table 0.52 m away (normal toward the camera)
    table = TablePlane(np.array([0.0, 0.0, -1.0]), 0.52, "cam")
    P = np.array([[0.0, 0.0, 0.5]])
    Q = extrude_along_view(P, 0.05, step_m=0.005, table=table, voxel_m=0)
    assert Q[:, 2].max() <= 0.52 + 1e-9 and len(Q) == 5
    dense = np.column_stack([np.linspace(0, 0.002, 50), np.zeros(50), np.full(50, 0.5)])
    assert len(extrude_along_view(dense, 0.0, voxel_m=0.003)) == 50  # depth 0: unchanged
    assert len(extrude_along_view(dense, 0.006, step_m=0.003, voxel_m=0.003)) <= 9


def test_bad_arguments():
    with pytest.raises(InputError):
        extrude_along_view(np.zeros((3, 3)), -1.0)
    with pytest.raises(InputError):
        extrude_along_view(np.zeros((3, 2)), 0.01)


def test_the_shell_gives_the_same_distances_from_outside_as_the_whole_volume():
    from scipy.spatial import cKDTree

    g = np.arange(-0.03, 0.03 + 1e-9, 0.002)
    X, Y = np.meshgrid(g, g)
    P = np.column_stack([X.ravel(), Y.ravel(), 0.5 + 0.2 * X.ravel() ** 2 * 10])  # a curved patch
    full = extrude_along_view(P, 0.04, shell_only=False)
    shell = extrude_along_view(P, 0.04)
    assert len(shell) < 0.5 * len(full)
    rng = np.random.default_rng(0)
    probe = np.column_stack([rng.uniform(-0.08, 0.08, 300), rng.uniform(-0.08, 0.08, 300), rng.uniform(0.42, 0.6, 300)])
    inside_box = (np.abs(probe[:, 0]) < 0.035) & (np.abs(probe[:, 1]) < 0.035) & (probe[:, 2] > 0.49) & (probe[:, 2] < 0.55)
    probe = probe[~inside_box]
    d_full = cKDTree(full).query(probe)[0]
    d_shell = cKDTree(shell).query(probe)[0]
    assert np.max(np.abs(d_shell - d_full)) < 0.004  # voxel means differ by a fraction of a voxel


def test_an_extrusion_thinner_than_one_step_is_one_layer_at_its_depth():
    # a part whose width is below step_m (seen as an IndexError in an evaluation): one back layer, no crash
    import numpy as np

    from llm_handover.core.geometry import extrude_along_view

    xs, ys = np.meshgrid(np.linspace(-0.02, 0.02, 9), np.linspace(-0.02, 0.02, 9))
    P = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.5)])
    for shell_only in (True, False):
        Q = extrude_along_view(P, depth_m=0.001, step_m=0.003, voxel_m=0.0, shell_only=shell_only)
        assert len(Q) == 2 * len(P)
        assert np.isclose(np.linalg.norm(Q, axis=1).max() - np.linalg.norm(P, axis=1).max(), 0.001, atol=1e-6)
