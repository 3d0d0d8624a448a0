"""A learned instance-boundary net: per half-resolution pixel, P(another object lies within
:data:`BAND_PX` pixels of it) -- an object-object boundary map.

The hand-made pair features of the learned region merge (:mod:`~llm_handover.perception.instances`) see
depth steps, colour steps and heights along a border; two objects that touch at the same depth and colour
give them nothing. This net sees a neighbourhood of ~41 half-resolution pixels (~82 px full resolution)
of the channels the frame gives (:func:`boundary_inputs`) and is trained on generated cluttered scenes with
instance ground truth (``scripts/train_boundary_net.py``, torch on the CPU). Inference here is numpy only
(the weights ship as ``boundary_net.npz``; torch is the optional ``train`` extra): a stack of 3x3 dilated
convolutions with ReLU and a final 1x1 convolution to one logit per pixel. (Touching objects share
borders of a few pixels only; a band around them, not the exact edge, is what a small net can find.)

It runs only on the clutter path, on the bounding box of the above-table pixels plus the receptive
field's radius.
"""

from __future__ import annotations

import logging
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from llm_handover.core.geometry import points_at_pixels
from llm_handover.core.types import RGBDFrame
from llm_handover.errors import InputError

log = logging.getLogger(__name__)

#: the input channels, in order (all at the depth segmenter's half resolution)
INPUT_CHANNELS = ("normal_x", "normal_y", "normal_z", "height_rel", "depth_minus_smoothed", "step_right",
                  "step_down", "chroma_r", "chroma_g", "brightness", "above", "valid_depth")
#: the output: the logit of "another object lies within BAND_PX half-resolution pixels"
OUTPUTS = ("boundary",)
BAND_PX = 2


def boundary_inputs(frame: RGBDFrame, cl: Any) -> np.ndarray:
    """(C, Hs, Ws) float32 inputs of :data:`INPUT_CHANNELS` for ``frame`` and the depth segmenter's step 1
    ``cl`` (:class:`~llm_handover.perception.object_segmentation.TableClusters`): camera-frame normals
    (central differences of the point map), height above the table (/ 10 cm), depth minus its 9x9
    smoothed value (/ 1 cm, clipped to +-3), the depth step to the right / lower neighbour in pixel
    footprints (/ 3.5, clipped to 4), chromaticity r, g (minus 1/3, x4) and brightness of the 3x3-smoothed
    colour, the above-table mask and the valid-depth mask. Missing values are 0."""
    st = cl.stride
    above = cl.labels > 0
    Hs, Ws = above.shape
    z = frame.depth_m[::st, ::st][:Hs, :Ws].astype(np.float64)
    valid = z > 0
    r, c = np.nonzero(valid)
    P = np.zeros((Hs, Ws, 3))
    P[r, c] = points_at_pixels(r * st, c * st, z[r, c], frame.intrinsics)
    out = np.zeros((len(INPUT_CHANNELS), Hs, Ws), np.float32)
    # normals from central differences where the three pixels of each direction have depth
    dx = P[1:-1, 2:] - P[1:-1, :-2]
    dy = P[2:, 1:-1] - P[:-2, 1:-1]
    ok = valid[1:-1, 2:] & valid[1:-1, :-2] & valid[2:, 1:-1] & valid[:-2, 1:-1]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=2, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), 0.0)
    n = np.where(np.sum(n * P[1:-1, 1:-1], axis=2, keepdims=True) > 0, -n, n)  # towards the camera
    n[~ok] = 0.0
    out[0:3, 1:-1, 1:-1] = n.transpose(2, 0, 1)
    h = np.zeros((Hs, Ws))
    h[r, c] = cl.table.signed_distance(P[r, c])
    out[3] = np.clip(h / 0.1, -1.0, 3.0) * valid
    wsum = ndimage.uniform_filter(valid.astype(np.float64), 9)
    zs = ndimage.uniform_filter(z, 9) / np.maximum(wsum, 1e-6)
    out[4] = np.clip((z - zs) / 0.01, -3.0, 3.0) * valid
    thr = np.maximum(0.006, 3.5 * st * z / frame.intrinsics.fx)
    sr = np.zeros((Hs, Ws))
    sd = np.zeros((Hs, Ws))
    sr[:, :-1] = np.where(valid[:, :-1] & valid[:, 1:], np.abs(z[:, 1:] - z[:, :-1]) / thr[:, :-1], 4.0)
    sd[:-1, :] = np.where(valid[:-1, :] & valid[1:, :], np.abs(z[1:, :] - z[:-1, :]) / thr[:-1, :], 4.0)
    out[5] = np.minimum(sr, 4.0)
    out[6] = np.minimum(sd, 4.0)
    rgb = ndimage.uniform_filter(np.asarray(frame.color, np.float32), size=(3, 3, 1))[::st, ::st][:Hs, :Ws] / 255.0
    s = rgb.sum(axis=2) + 0.12
    out[7] = (rgb[..., 0] / s - 1 / 3) * 4
    out[8] = (rgb[..., 1] / s - 1 / 3) * 4
    out[9] = rgb.max(axis=2)
    out[10] = above
    out[11] = valid
    return out


def _conv(x: np.ndarray, w: np.ndarray, b: np.ndarray, dil: int) -> np.ndarray:
    """A zero-padded 'same' 2D convolution (cross-correlation, as torch) of (Cin, H, W) ``x`` with
    (Cout, Cin, k, k) ``w`` at dilation ``dil``: one matrix product over the stacked shifted views."""
    cout, cin, k, _ = w.shape
    H, W = x.shape[1:]
    if k == 1:
        return (w.reshape(cout, cin) @ x.reshape(cin, -1)).reshape(cout, H, W) + b[:, None, None]
    p = dil * (k // 2)
    xp = np.pad(x, ((0, 0), (p, p), (p, p)))
    cols = np.empty((cin, k, k, H, W), x.dtype)
    for i in range(k):
        for j in range(k):
            cols[:, i, j] = xp[:, i * dil: i * dil + H, j * dil: j * dil + W]
    y = w.reshape(cout, -1) @ cols.reshape(cin * k * k, H * W)
    return y.reshape(cout, H, W) + b[:, None, None]


class BoundaryNet:
    """The numpy forward pass of the boundary net from its weights (``layers``: (weight, bias, dilation)
    triples; ReLU after every layer but the last)."""

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray, int]], meta: dict | None = None):
        if not layers or layers[0][0].shape[1] != len(INPUT_CHANNELS) or layers[-1][0].shape[0] != len(OUTPUTS):
            raise InputError(f"boundary net layers take {layers[0][0].shape[1] if layers else 0} inputs and give "
                             f"{layers[-1][0].shape[0] if layers else 0} outputs; expected {len(INPUT_CHANNELS)} "
                             f"and {len(OUTPUTS)}: retrain with scripts/train_boundary_net.py")
        self.layers = [(np.asarray(w, np.float32), np.asarray(b, np.float32), int(d)) for w, b, d in layers]
        self.meta = meta or {}

    @property
    def radius_px(self) -> int:
        """Half the receptive field, in half-resolution pixels."""
        return sum(d * (w.shape[2] // 2) for w, _, d in self.layers)

    def logits(self, x: np.ndarray) -> np.ndarray:
        """(2, H, W) logits for (C, H, W) inputs."""
        h = np.asarray(x, np.float32)
        for i, (w, b, d) in enumerate(self.layers):
            h = _conv(h, w, b, d)
            if i < len(self.layers) - 1:
                np.maximum(h, 0.0, out=h)
        return h

    @classmethod
    def load(cls, path: str | Path) -> BoundaryNet:
        z = np.load(path, allow_pickle=False)
        n = int(z["n_layers"])
        layers = [(z[f"w{i}"], z[f"b{i}"], int(z[f"d{i}"])) for i in range(n)]
        meta = {"train": str(z["meta"])} if "meta" in z else {}
        return cls(layers, meta)

    def save(self, path: str | Path, meta: str = "") -> None:
        arrs: dict[str, Any] = {"n_layers": np.array(len(self.layers))}
        for i, (w, b, d) in enumerate(self.layers):
            arrs[f"w{i}"], arrs[f"b{i}"], arrs[f"d{i}"] = w.astype(np.float32), b.astype(np.float32), np.array(d)
        np.savez_compressed(path, meta=np.array(meta), **arrs)


@lru_cache(maxsize=4)
def load_boundary_net(path: str | None = None) -> BoundaryNet:
    """The shipped ``perception/boundary_net.npz`` (or ``path``), loaded once per process."""
    if path:
        return BoundaryNet.load(path)
    ref = resources.files("llm_handover.perception").joinpath("boundary_net.npz")
    with resources.as_file(ref) as p:
        return BoundaryNet.load(p)


def boundary_map(frame: RGBDFrame, cl: Any, net: BoundaryNet | None = None) -> np.ndarray:
    """(Hs, Ws) probabilities that another object lies within :data:`BAND_PX` of each half-resolution
    pixel; computed on the bounding box of the above-table pixels grown by the receptive field's radius,
    0 outside it."""
    net = net or load_boundary_net()
    x = boundary_inputs(frame, cl)
    above = cl.labels > 0
    out = np.zeros(above.shape, np.float32)
    if not above.any():
        return out
    rr, cc = np.nonzero(above)
    m = net.radius_px
    r0, r1 = max(rr.min() - m, 0), min(rr.max() + m + 1, above.shape[0])
    c0, c1 = max(cc.min() - m, 0), min(cc.max() + m + 1, above.shape[1])
    lg = net.logits(x[:, r0:r1, c0:c1])
    out[r0:r1, c0:c1] = 1.0 / (1.0 + np.exp(-np.clip(lg[0], -30, 30)))
    return out


def boundary_targets(gt_half: np.ndarray, above: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Training targets from the ground-truth instance image at half resolution: (1, Hs, Ws) labels (1:
    a pixel of another instance lies within :data:`BAND_PX`, 8-neighbourhood steps) and (1, Hs, Ws)
    weights (1 where the pixel belongs to an instance and stands above the table, else 0)."""
    g = gt_half.astype(np.int32)
    big = int(g.max()) + 1
    fp = np.ones((2 * BAND_PX + 1,) * 2, bool)
    hi = ndimage.maximum_filter(g, footprint=fp, mode="constant", cval=0)
    lo = -ndimage.maximum_filter(-np.where(g > 0, g, big), footprint=fp, mode="constant", cval=-big)
    other = (g > 0) & ((hi != g) | ((lo != g) & (lo < big)))
    return other[None].astype(np.float32), ((g > 0) & above)[None].astype(np.float32)


__all__ = ["INPUT_CHANNELS", "OUTPUTS", "BoundaryNet", "boundary_inputs", "boundary_map", "boundary_targets",
           "load_boundary_net"]
