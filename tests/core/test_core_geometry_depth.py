"""core.geometry: reading the depth image at camera-frame points."""

from __future__ import annotations

import numpy as np


def test_observed_depth_at_reads_each_points_pixel_and_zero_where_unseen():
    from llm_handover.core.geometry import observed_depth_at
    from llm_handover.core.types import CameraIntrinsics

    K = CameraIntrinsics(fx=100.0, fy=100.0, cx=2.0, cy=1.0, width=5, height=3)
    D = np.arange(15, dtype=float).reshape(3, 5) / 10.0
    P = np.array([[0.0, 0.0, 1.0],     # the principal point: row 1, col 2
                  [0.01, 0.01, 1.0],   # one pixel right and down: row 2, col 3
                  [0.0, 0.0, -1.0],    # behind the camera
                  [1.0, 0.0, 1.0]])    # outside the image
    d, row, col = observed_depth_at(P, D, K)
    assert d.tolist() == [D[1, 2], D[2, 3], 0.0, 0.0]
    assert (row[:2].tolist(), col[:2].tolist()) == ([1, 2], [2, 3])
