"""Issue 7: the cross-section the part reasoning reads (``width`` / ``thickness``) ignores a few stray
points, so a flat blade stays flat to the layout's "a blade is far thinner than wide" cue. A knife's blade
seen with mixed-depth silhouette pixels had a full extent of 12.6 mm across its plane -- as thick as its
handle -- and the labelling named the blade the handle."""

from __future__ import annotations

import numpy as np
from part_reasoning_scenes import render

from llm_handover.core.types import Mask, RGBDFrame
from llm_handover.part_reasoning.cloud import ObjectCloud
from llm_handover.part_reasoning.config import PartReasoningConfig

KNIFE = (("handle", -0.10, 0.0, 0.009, "cyl", 0.0), ("blade", 0.0, 0.15, 0.012, "flat", 0.0))


def test_a_flat_blade_with_stray_edge_pixels_stays_flat():
    sc = render(KNIFE)
    depth = sc.frame.depth_m.copy()
    blade = sc.gt["blade"].data
    rows, cols = np.nonzero(blade)
    # 1 % of the blade's pixels (on its long edges) read 9 mm nearer: mixed depth at the silhouette
    edge = np.flatnonzero(np.abs(rows - rows.mean()) >= np.abs(rows - rows.mean()).max() - 0.5)
    pick = edge[:: max(1, len(edge) // max(1, len(rows) // 100))]
    depth[rows[pick], cols[pick]] -= 0.009
    frame = RGBDFrame(color=sc.frame.color, depth_m=depth, intrinsics=sc.frame.intrinsics, cam2world=sc.frame.cam2world)
    cloud = ObjectCloud(frame, Mask(sc.object_mask.data, "object"), None, PartReasoningConfig())
    d_blade = cloud.describe(cloud.indices(blade), "blade")
    d_handle = cloud.describe(cloud.indices(sc.gt["handle"].data), "handle")
    full = cloud.part_geometry(cloud.indices(blade), "blade").obb_extent[2]
    assert full > 0.008  # the stray pixels set the full extent
    assert d_blade["thickness"] < 0.003 and d_blade["width"] > 0.02
    assert d_handle["thickness"] > 0.004  # a round handle keeps its section
