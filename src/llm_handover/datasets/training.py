"""Training-set builder for the learned part segmenter: many shape families, many views, compact shards.

The scene generator (:mod:`llm_handover.datasets.generator`) renders 5 instances per class for the
evaluation sets. A learned part segmenter needs far more shape variation, and only the object's own
points with their part labels. This module adds:

* **shape families** per class (:data:`FAMILIES`): a builder style of :mod:`shapes` (claw / ball-peen /
  sledge hammer heads, Phillips / flat screwdriver tips, needle / combination plier jaws) and label-
  preserving deformations of the built meshes — a part's axial stretch (the parts beyond it move with it:
  a long bottle neck, a stubby screwdriver), a part's anisotropic scale about an anchor (a chef knife's
  deep blade, a thick mug handle, a mallet head), a square cross-section warp (square mugs and bottles) and
  a whole-object scale (cups, teaspoons), and builder variants (closed staplers: ``("builder", {...})``
  passes keyword options to the class's builder). Random proportions inside each family's ranges.
* **views** (:func:`render_training_view`): a resting pose, a camera 0.35-1.0 m away at 20-75 deg
  elevation, 0-2 box/cylinder distractors beside the object (partly occluding it in some views), the
  D455 depth model of :func:`render.realsense_depth`, plus depth lost on shiny metal and black plastic
  (blobs covering 0-70 % of such a piece, strength drawn per instance). No colour is rendered (the
  networks read geometry only), which is what makes a view cheap.
* **shards** (:func:`build_training_set`): per view the object's valid-depth points (camera frame), the
  normals computed as :mod:`perception.object_segmentation` computes them (3 mm voxels, k = 12), the part
  label of every point from the noise-free label render, the table plane, the class, family and instance.

Everything is seeded: the same (seed, split) gives the same shards. :data:`HELDOUT_FAMILIES` holds one
family per class out of the "train" split; the "heldout" split renders only those (evaluation 5a).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from llm_handover.core.catalog import CLASSES
from llm_handover.core.geometry import backproject
from llm_handover.core.transforms import look_at
from llm_handover.datasets import generator as G
from llm_handover.datasets import poses as P
from llm_handover.datasets import render as R
from llm_handover.datasets.shapes import ObjectModel, Piece
from llm_handover.errors import InputError

log = logging.getLogger(__name__)

#: Labels of real scans used only as extra training shapes (never in the ``--real-scans`` evaluation set).
TRAINING_SCANS_FILE = Path(__file__).with_name("training_scans.json")

# ------------------------------------------------------------------------------------------------ families
# An op is a tuple:
#   ("style", param, value)            rebuild until model.params[param] == value (a builder style)
#   ("stretch", axis, part, lo, hi)    stretch the axial interval only ``part`` occupies by U(lo, hi);
#                                      everything beyond it moves with it
#   ("scale", part, (lo, hi) x 3, anchors)  scale the part's vertices per axis about an anchor per axis:
#                                      "c" bbox centre, "min"/"max" bbox side, "0" the origin
#   ("square", lo, hi)                 squarify the cross-section about z (superellipse warp, strength)
#   ("global", (lo, hi) x 3)           scale the whole object per axis
#   ("builder", {option: value})       build with the class builder's keyword options (a builder variant:
#                                      ``closed`` staplers, the arm resting on the base)
#   ("collar", lo, hi)                 a bottle neck as a band as wide as the cap: the neck's cross-section
#                                      scaled to U(lo, hi) x the cap's radius (the PartNet bottle's collar)
#   ("shoulder-neck", lo, hi)          a bottle without a neck cylinder: the cap sits on the shoulder, and the
#                                      neck is the top U(lo, hi) of the shoulder's height (the band where the
#                                      body narrows to the cap, as on a mustard bottle)
#   ("boss", part, (r_lo, r_hi), (h_lo, h_hi))  the part (a pivot) as a flattened ball: in-plane radius
#                                      U(r_lo, r_hi), half height U(h_lo, h_hi), at the part's centre (a
#                                      scissor's screw head / joint boss)
Op = tuple


FAMILIES: dict[str, dict[str, list[Op]]] = {
    "hammer": {
        "claw": [("style", "head_style", "claw"), ("stretch", 0, "handle", 0.85, 1.15)],
        "ball-peen": [("style", "head_style", "peen"), ("stretch", 0, "handle", 0.8, 1.1)],
        "mallet": [("style", "head_style", "sledge"), ("scale", "head", ((1.3, 1.7), (0.75, 1.0), (1.4, 1.9)), "c0c")],
        "stubby": [("stretch", 0, "handle", 0.55, 0.75), ("scale", "handle", ((1, 1), (1.1, 1.35), (1.1, 1.35)), "c00")],
    },
    "knife": {
        "chef": [("scale", "blade", ((1, 1), (1.2, 1.6), (1, 1.2)), "c" + "max" + "c"), ("stretch", 0, "blade", 1.0, 1.25)],
        "paring": [("stretch", 0, "blade", 0.45, 0.7), ("scale", "blade", ((1, 1), (0.6, 0.9), (1, 1)), "cmaxc")],
        "bread": [("stretch", 0, "blade", 1.1, 1.35), ("scale", "blade", ((1, 1), (0.7, 0.9), (1, 1)), "cmaxc")],
        "table": [("stretch", 0, "blade", 0.8, 1.0), ("scale", "blade", ((1, 1), (0.45, 0.7), (1, 1)), "cmaxc"),
                  ("scale", "handle", ((1, 1), (0.8, 1.0), (0.8, 1.0)), "c00")],
        "utility": [],
    },
    "mug": {
        "round": [],
        "square": [("square", 0.35, 0.7)],
        "thin-handle": [("scale", "handle", ((0.9, 1.1), (0.5, 0.75), (1, 1)), "minc" + "c")],
        "thick-handle": [("scale", "handle", ((1.1, 1.3), (1.5, 1.9), (1, 1.1)), "minc" + "c")],
        "cup": [("global", ((1.05, 1.25), (1.05, 1.25), (0.55, 0.8)))],
        "tall": [("global", ((0.8, 0.92), (0.8, 0.92), (1.15, 1.35)))],
    },
    "pan": {
        "skillet": [],
        "deep": [("global", ((0.85, 1.0), (0.85, 1.0), (1.3, 1.7)))],
        "long-handle": [("stretch", 0, "handle", 1.15, 1.4)],
        "small": [("global", ((0.7, 0.85), (0.7, 0.85), (0.8, 1.0))), ("stretch", 0, "handle", 0.7, 0.9)],
    },
    "plier": {
        "needle-nose": [("style", "needle_nose", "True")],
        "combination": [("style", "needle_nose", "False")],
        "long-handle": [("stretch", 0, "handles", 1.2, 1.45)],
        "short-jaw": [("stretch", 0, "jaws", 0.6, 0.8), ("scale", "handles", ((1, 1), (1.1, 1.4), (1, 1)), "c0c")],
    },
    "scissor": {
        "office": [],
        "long-blade": [("stretch", 0, "blades", 1.2, 1.45)],
        "big-loops": [("scale", "handles", ((1.15, 1.4), (1.2, 1.45), (1, 1)), "max0c")],
        "short": [("global", ((0.7, 0.85), (0.9, 1.05), (1, 1))), ("stretch", 0, "blades", 0.7, 0.9)],
        "ball-pivot": [("boss", "pivot", (0.0055, 0.0085), (0.0035, 0.0055))],
    },
    "screwdriver": {
        "flat": [("style", "tip", "flat")],
        "phillips": [("style", "tip", "phillips")],
        "stubby": [("stretch", 0, "handle", 0.55, 0.7), ("stretch", 0, "shaft", 0.3, 0.5),
                   ("scale", "handle", ((1, 1), (1.1, 1.3), (1.1, 1.3)), "c00")],
        "thin-handle": [("scale", "handle", ((1, 1), (0.65, 0.85), (0.65, 0.85)), "c00"), ("stretch", 0, "shaft", 1.0, 1.3)],
    },
    "spoon": {
        "table": [],
        "teaspoon": [("global", ((0.62, 0.8), (0.62, 0.8), (0.8, 1.0)))],
        "deep-bowl": [("scale", "bowl", ((1.05, 1.2), (1.0, 1.2), (1.4, 1.8)), "minc" + "max")],
        "long-handle": [("stretch", 0, "handle", 1.2, 1.45)],
    },
    "spraying bottle": {
        "round": [],
        "square": [("square", 0.35, 0.7)],
        "tall": [("global", ((0.85, 0.95), (0.85, 0.95), (1.15, 1.35)))],
        "squat": [("global", ((1.05, 1.2), (1.05, 1.2), (0.75, 0.9)))],
    },
    "stapler": {
        "desk": [],
        "long": [("global", ((1.15, 1.3), (0.95, 1.05), (1, 1.1)))],
        "tall-arm": [("scale", "upper arm", ((1, 1), (1, 1.1), (1.3, 1.6)), "ccmin")],
        "mini": [("global", ((0.7, 0.85), (0.8, 0.9), (0.85, 1.0)))],
        "compact": [("global", ((0.4, 0.55), (0.65, 0.85), (1.0, 1.25)))],
        # the arm resting on the base (gap 0-1.5 mm), 0.85-1.0 x the base's width, 0-6 mm front overhang, the
        # base 15-30 % of the height (shapes.build_stapler(closed=True)); scaled from mini (the 63 x 28 x 43 mm
        # OCRTOC stapler: x0.4 long, x0.7 wide, x1.3 tall) to desk size
        "closed": [("builder", {"closed": True}), ("global", ((0.4, 1.05), (0.65, 1.0), (0.95, 1.3)))],
    },
    "toothbrush": {
        "manual": [],
        "big-head": [("scale", "brush head", ((1.15, 1.4), (1.1, 1.35), (1.0, 1.3)), "minc" + "min")],
        "thick-handle": [("scale", "handle", ((1, 1), (1.3, 1.6), (1.3, 1.7)), "c00")],
        "kids": [("global", ((0.72, 0.85), (0.9, 1.1), (0.9, 1.1)))],
    },
    "bottle": {
        "standard": [],
        "long-neck": [("stretch", 2, "neck", 2.0, 3.2)],
        "short-neck": [("stretch", 2, "neck", 0.35, 0.6), ("global", ((1.0, 1.15), (1.0, 1.15), (0.9, 1.0)))],
        "square": [("square", 0.35, 0.7)],
        "flask": [("global", ((1.15, 1.35), (0.6, 0.75), (0.75, 0.95))), ("stretch", 2, "neck", 1.0, 1.6)],
        "capped-can": [("global", ((1.1, 1.3), (1.1, 1.3), (0.5, 0.7))), ("stretch", 2, "neck", 0.3, 0.5)],
        "collar-neck": [("collar", 0.92, 1.05), ("stretch", 2, "neck", 0.6, 1.2)],
        "shoulder-neck": [("shoulder-neck", 0.3, 0.6), ("global", ((1.0, 1.3), (0.65, 1.0), (0.85, 1.05)))],
    },
}

#: One family per class never used for training: the generated evaluation set (5a) renders only these.
HELDOUT_FAMILIES: dict[str, str] = {
    "hammer": "mallet", "knife": "bread", "mug": "thick-handle", "pan": "long-handle", "plier": "long-handle",
    "scissor": "big-loops", "screwdriver": "stubby", "spoon": "deep-bowl", "spraying bottle": "tall",
    "stapler": "tall-arm", "toothbrush": "thick-handle", "bottle": "capped-can",
}


def families_for(object_class: str, split: str) -> list[str]:
    """The families of ``object_class`` in ``split`` ("train": all but the held-out one; "heldout"; "all")."""
    fams = list(FAMILIES[object_class])
    if split == "train":
        return [f for f in fams if f != HELDOUT_FAMILIES[object_class]]
    if split == "heldout":
        return [HELDOUT_FAMILIES[object_class]]
    if split == "all":
        return fams
    raise InputError(f"unknown split {split!r}; choose train, heldout or all")


def _anchor(v: np.ndarray, how: str) -> float:
    if how == "c":
        return float((v.min() + v.max()) / 2)
    if how == "min":
        return float(v.min())
    if how == "max":
        return float(v.max())
    return 0.0


def _split_anchors(code: str) -> list[str]:
    out, i = [], 0
    while i < len(code):
        for tok in ("min", "max", "c", "0"):
            if code.startswith(tok, i):
                out.append(tok)
                i += len(tok)
                break
        else:
            raise ValueError(f"bad anchor code {code!r}")
    if len(out) != 3:
        raise ValueError(f"anchor code {code!r} must name 3 anchors")
    return out


def _map_vertices(model: ObjectModel, fn: Callable[[str, np.ndarray], np.ndarray]) -> ObjectModel:
    parts = {}
    for name, pieces in model.parts.items():
        new = []
        for p in pieces:
            v = fn(name, np.asarray(p.mesh.vertices, float).copy())
            new.append(Piece(trimesh.Trimesh(v, np.asarray(p.mesh.faces), process=False), p.material, p.vertex_colors))
        parts[name] = new
    return ObjectModel(model.object_class, parts, dict(model.params), model.source)


def _part_vertices(model: ObjectModel, part: str) -> np.ndarray:
    return np.vstack([p.mesh.vertices for p in model.parts[part]])


def apply_op(model: ObjectModel, op: Op, rng: np.random.Generator) -> ObjectModel:
    """One label-preserving deformation (see :data:`FAMILIES`)."""
    kind = op[0]
    if kind == "stretch":
        _, axis, part, lo, hi = op
        s = float(rng.uniform(lo, hi))
        own = _part_vertices(model, part)[:, axis]
        a0, a1 = float(own.min()), float(own.max())
        # the sub-interval only this part occupies (parts overlap where they join)
        for other in model.parts:
            if other == part:
                continue
            ov = _part_vertices(model, other)[:, axis]
            o0, o1 = float(ov.min()), float(ov.max())
            if o1 <= a0 or o0 >= a1:
                continue
            if o0 <= a0 and o1 < a1:
                a0 = o1
            elif o1 >= a1 and o0 > a0:
                a1 = o0
        if a1 - a0 < 1e-4:
            return model
        # the side away from the object's centre is the free end: stretch toward it
        allv = model.all_vertices()[:, axis]
        centre = float(np.median(allv))
        toward_max = (a0 + a1) / 2 >= centre

        def fn(_n, v):
            x = v[:, axis]
            if toward_max:
                v[:, axis] = x + (s - 1) * np.clip(x - a0, 0, a1 - a0)
            else:
                v[:, axis] = x - (s - 1) * np.clip(a1 - x, 0, a1 - a0)
            return v

        model = _map_vertices(model, fn)
        model.params[f"stretch_{part}"] = s
        return model
    if kind == "scale":
        _, part, ranges, code = op
        s = np.array([rng.uniform(lo, hi) for lo, hi in ranges])
        pv = _part_vertices(model, part)
        anchors = np.array([_anchor(pv[:, k], a) for k, a in enumerate(_split_anchors(code))])

        def fn(n, v):
            return anchors + (v - anchors) * s if n == part else v

        model = _map_vertices(model, fn)
        model.params[f"scale_{part}"] = ",".join(f"{x:.3f}" for x in s)
        return model
    if kind == "square":
        _, lo, hi = op
        a = float(rng.uniform(lo, hi))

        def fn(_n, v):
            th = np.arctan2(v[:, 1], v[:, 0])
            m = np.maximum(np.abs(np.cos(th)), np.abs(np.sin(th)))  # 1 on the axes, 0.707 on the diagonals
            f = (1.0 / m) ** a
            f = f / np.sqrt(2.0) ** (a * 0.5)  # keep the mean size about the same
            v[:, 0] *= f
            v[:, 1] *= f
            return v

        model = _map_vertices(model, fn)
        model.params["square"] = a
        return model
    if kind == "global":
        _, ranges = op
        s = np.array([rng.uniform(lo, hi) for lo, hi in ranges])
        model = _map_vertices(model, lambda _n, v: v * s)
        model.params["global_scale"] = ",".join(f"{x:.3f}" for x in s)
        return model
    if kind in _SHAPE_OPS:
        return _SHAPE_OPS[kind](model, op, rng)
    raise ValueError(f"unknown op {kind!r}")


def _radius_xy(v: np.ndarray) -> np.ndarray:
    return np.hypot(v[:, 0], v[:, 1])


def _collar(model: ObjectModel, op: Op, rng: np.random.Generator) -> ObjectModel:
    """The neck's cross-section scaled about the bottle's axis to U(lo, hi) x the cap's radius."""
    _, lo, hi = op
    target = float(rng.uniform(lo, hi)) * float(_radius_xy(_part_vertices(model, "cap")).max())
    f = target / max(float(_radius_xy(_part_vertices(model, "neck")).max()), 1e-6)

    def fn(n, v):
        if n == "neck":
            v[:, :2] *= f
        return v

    model = _map_vertices(model, fn)
    model.params["collar_scale"] = round(f, 3)
    return model


def _shoulder_neck(model: ObjectModel, op: Op, rng: np.random.Generator) -> ObjectModel:
    """No neck cylinder: the cap drops onto the body's top and the top U(lo, hi) of the shoulder (from where
    the body's radius first falls under 95 % of its largest, up to the top) is cut off the body as the neck."""
    from trimesh.intersections import slice_mesh_plane

    _, lo, hi = op
    body = model.parts["body"][0]
    v = np.asarray(body.mesh.vertices)
    r, z = _radius_xy(v), v[:, 2]
    z_top = float(z.max())
    wide = z[r >= 0.95 * r.max()]
    z_sh = float(wide.max()) if len(wide) else float(z.min())
    z_cut = z_top - float(rng.uniform(lo, hi)) * (z_top - z_sh)
    lower = slice_mesh_plane(body.mesh, (0, 0, -1), (0, 0, z_cut))
    upper = slice_mesh_plane(body.mesh, (0, 0, 1), (0, 0, z_cut))
    drop = float(_part_vertices(model, "cap")[:, 2].min()) - (z_top - 0.0015)
    cap = []
    for p in model.parts["cap"]:
        m = p.mesh.copy()
        m.apply_translation((0, 0, -drop))
        cap.append(Piece(m, p.material, p.vertex_colors))
    parts = {"cap": cap, "neck": [Piece(upper, body.material)],
             "body": [Piece(lower, body.material)] + list(model.parts["body"][1:])}
    params = dict(model.params, shoulder_neck_m=round(z_top - z_cut, 4))
    return ObjectModel(model.object_class, {k: parts[k] for k in model.parts}, params, model.source)


def _boss(model: ObjectModel, op: Op, rng: np.random.Generator) -> ObjectModel:
    """The part replaced by a flattened ball at its bounding-box centre."""
    _, part, (r_lo, r_hi), (h_lo, h_hi) = op
    pv = _part_vertices(model, part)
    c = (pv.min(0) + pv.max(0)) / 2
    rad, half_h = float(rng.uniform(r_lo, r_hi)), float(rng.uniform(h_lo, h_hi))
    ball = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    ball.apply_scale((rad, rad, half_h))
    ball.apply_translation(c)
    first = model.parts[part][0]
    parts = dict(model.parts)
    parts[part] = [Piece(ball, first.material)]
    return ObjectModel(model.object_class, parts, dict(model.params, boss_radius_m=round(rad, 4)), model.source)


_SHAPE_OPS: dict[str, Callable[[ObjectModel, Op, np.random.Generator], ObjectModel]] = {
    "collar": _collar, "shoulder-neck": _shoulder_neck, "boss": _boss,
}


def build_family_model(object_class: str, family: str, rng: np.random.Generator) -> ObjectModel:
    """One instance of ``family`` of ``object_class``: a builder instance (in the family's style) deformed
    by the family's ops with proportions drawn from ``rng``."""
    if family not in FAMILIES.get(object_class, {}):
        raise InputError(f"unknown family {family!r} of {object_class!r}; known: {sorted(FAMILIES.get(object_class, {}))}")
    ops = FAMILIES[object_class][family]
    styles = [op for op in ops if op[0] == "style"]
    variant = {k: v for op in ops if op[0] == "builder" for k, v in op[1].items()}
    from llm_handover.datasets.shapes import build_model

    for _ in range(40):
        model = build_model(object_class, rng, **variant)
        if all(str(model.params.get(p)) == str(v) for _, p, v in styles):
            break
    for op in ops:
        if op[0] not in ("style", "builder"):
            model = apply_op(model, op, rng)
    model.params["family"] = family
    return model


# ------------------------------------------------------------------------------------------------ views
#: Material kinds whose depth a D4xx camera often loses (specular metal); dark plastic/rubber too.
SHINY_KINDS = ("metal", "brushed")


def _drops_depth(piece: Piece) -> bool:
    return piece.material.kind in SHINY_KINDS or (piece.material.kind in ("plastic", "rubber") and float(np.mean(piece.material.rgb)) < 0.16)


def _camera(verts_w: np.ndarray, intr, rng: np.random.Generator, dist_range=(0.35, 1.0), elev_range=(20.0, 75.0)):
    lo, hi = verts_w.min(0), verts_w.max(0)
    center = (lo + hi) / 2
    size = float(np.linalg.norm(hi - lo))
    el = np.radians(rng.uniform(*elev_range))
    az = rng.uniform(0, 2 * np.pi)
    target = center + np.array([*(rng.uniform(-0.1, 0.1, 2) * size), 0.0])
    dist = float(rng.uniform(*dist_range))
    view = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    cam2world = look_at(target + dist * view, target)
    for _ in range(25):
        cam2world = look_at(target + dist * view, target)
        pc = (verts_w - cam2world[:3, 3]) @ cam2world[:3, :3]
        uv = intr.project(pc)
        if (pc[:, 2] > 0.1).all() and uv[:, 0].min() >= 8 and uv[:, 0].max() <= intr.width - 9 \
                and uv[:, 1].min() >= 8 and uv[:, 1].max() <= intr.height - 9:
            break
        dist *= 1.08
        target = center
    return cam2world, float(dist), float(np.degrees(el))


def _distractors(verts_w: np.ndarray, rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    lo, hi = verts_w.min(0), verts_w.max(0)
    c = (lo + hi) / 2
    r = float(np.linalg.norm((hi - lo)[:2])) / 2
    out = []
    for _ in range(n):
        ang = rng.uniform(0, 2 * np.pi)
        d = r * rng.uniform(0.6, 1.4) + 0.03
        pos = c[:2] + d * np.array([np.cos(ang), np.sin(ang)])
        if rng.random() < 0.5:
            ext = rng.uniform([0.03, 0.03, 0.03], [0.12, 0.10, 0.16])
            m = trimesh.creation.box(ext)
            m.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, np.pi), (0, 0, 1)))
            m.apply_translation((pos[0], pos[1], ext[2] / 2))
        else:
            rad, h = rng.uniform(0.02, 0.05), rng.uniform(0.04, 0.18)
            m = trimesh.creation.cylinder(rad, h, sections=20)
            m.apply_translation((pos[0], pos[1], h / 2))
        out.append((np.asarray(m.vertices), np.asarray(m.faces)))
    return out


@dataclass(frozen=True)
class TrainingView:
    """One view of one object: its valid-depth points and their labels (see module docstring)."""

    points_cam: np.ndarray  # (N, 3) float32
    normals_cam: np.ndarray  # (N, 3) float32, toward the camera
    labels: np.ndarray  # (N,) int8, index into CLASS_PARTS[object_class]
    table_normal_cam: np.ndarray  # (3,) up, toward the camera
    table_offset: float  # plane n . x + d = 0 in the camera frame
    object_class: str
    distance_m: float
    elevation_deg: float
    occluded_share: float  # share of the object's unoccluded pixels hidden by distractors


def render_training_view(model: ObjectModel, rng: np.random.Generator, max_distractors: int = 2,
                         drop_strength: float = 0.0, intrinsics=R.D455_INTRINSICS) -> TrainingView | None:
    """Render one training view of ``model`` (None when fewer than 60 object points have depth)."""
    from llm_handover.perception.cloud import estimate_normals

    with R.single_threaded_blas():
        rest = G._model_poses(model)
        group = int(rng.integers(len(rest)))
        verts = model.all_vertices()
        object2world = P.place_on_table(rest[group], verts, rng.uniform(0, 2 * np.pi), rng.uniform(-0.05, 0.05, 2))
        verts_w = verts @ object2world[:3, :3].T + object2world[:3, 3]
        cam2world, dist, elev = _camera(verts_w, intrinsics, rng)
        part_names = tuple(model.parts)
        geoms, geom_part, geom_drop = [], [], []
        for pi, name in enumerate(part_names):
            for piece in model.parts[name]:
                geoms.append((piece.mesh.vertices @ object2world[:3, :3].T + object2world[:3, 3], piece.mesh.faces))
                geom_part.append(pi)
                geom_drop.append(_drops_depth(piece))
        n_obj_geoms = len(geoms)
        nd = int(rng.integers(0, max_distractors + 1))
        geoms += _distractors(verts_w, rng, nd)
        geom_part += [-2] * nd
        geom_drop += [False] * nd
        rc = R.raycast(geoms, intrinsics, cam2world)
        lut = np.array([-1, -1] + geom_part, np.int32)
        part_img = lut[rc.label + 1]
        depth = R.realsense_depth(rc, intrinsics, rng)
        obj = part_img >= 0
        if drop_strength > 0:
            dropl = np.array([False, False] + geom_drop)
            shiny = dropl[rc.label + 1] & obj
            if shiny.any():
                H, W = depth.shape
                cell = int(rng.integers(3, 9))
                coarse = rng.random((H // cell + 1, W // cell + 1))
                field = np.repeat(np.repeat(coarse, cell, 0), cell, 1)[:H, :W]
                depth = np.where(shiny & (field < drop_strength), np.float32(0.0), depth)
        occl = 0.0
        if nd:
            rc0 = R.raycast(geoms[:n_obj_geoms], intrinsics, cam2world)
            full = rc0.label >= 1
            occl = float(1.0 - obj.sum() / max(full.sum(), 1))
        sel = obj & (depth > 0)
        if sel.sum() < 60:
            return None
        pts, px = backproject(depth, intrinsics, sel)
        labels = part_img[px[:, 0], px[:, 1]].astype(np.int8)
        normals = estimate_normals(pts, 0.003, 12)
    world2cam = np.linalg.inv(cam2world)
    n_cam = world2cam[:3, :3] @ np.array([0.0, 0.0, 1.0])
    o_cam = world2cam[:3, 3]  # the world origin (on the table) in the camera frame
    return TrainingView(pts.astype(np.float32), normals.astype(np.float32), labels, n_cam.astype(np.float32),
                        float(-n_cam @ o_cam), model.object_class, dist, elev, occl)


# ------------------------------------------------------------------------------------------------ shards
def _key(text: str) -> int:
    return zlib.crc32(text.encode("utf-8")) & 0x7FFFFFFF


def _instance_views(args: tuple) -> list[dict[str, Any]]:
    cls, family, inst, views, seed, max_points = args
    rng = np.random.default_rng([int(seed), _key(cls), _key(family), int(inst), 19])
    model = build_family_model(cls, family, rng)
    return _model_views(model, rng, views, max_points, CLASSES.index(cls), family, inst)


def _model_views(model: Any, rng: np.random.Generator, views: int, max_points: int, cls_index: int,
                 family: str, instance: int) -> list[dict[str, Any]]:
    """``views`` training records of one object model: a depth-dropout strength drawn once for the model
    (when it has parts that drop depth), then per view a render and at most ``max_points`` of its points."""
    has_drop = any(_drops_depth(p) for ps in model.parts.values() for p in ps)
    drop = float(rng.uniform(0.0, 0.7)) if has_drop and rng.random() < 0.6 else 0.0
    out = []
    for v in range(views):
        tv = render_training_view(model, rng, drop_strength=drop)
        if tv is None:
            continue
        keep = np.arange(len(tv.points_cam))
        if len(keep) > max_points:
            keep = np.sort(rng.choice(len(keep), max_points, replace=False))
        out.append({"points": tv.points_cam[keep], "normals": tv.normals_cam[keep].astype(np.float16),
                    "labels": tv.labels[keep], "table": np.r_[tv.table_normal_cam, tv.table_offset].astype(np.float32),
                    "cls": cls_index, "family": family, "instance": instance, "view": v,
                    "distance": tv.distance_m, "elevation": tv.elevation_deg, "occluded": tv.occluded_share,
                    "n_valid": len(tv.points_cam)})
    return out


def _write_shard(path: Path, views: list[dict[str, Any]]) -> None:
    n = np.array([len(v["points"]) for v in views], np.int64)
    np.savez_compressed(
        path,
        points=np.concatenate([v["points"] for v in views]),
        normals=np.concatenate([v["normals"] for v in views]),
        labels=np.concatenate([v["labels"] for v in views]),
        offsets=np.r_[0, np.cumsum(n)],
        table=np.stack([v["table"] for v in views]),
        cls=np.array([v["cls"] for v in views], np.int16),
        family=np.array([v["family"] for v in views]),
        instance=np.array([v["instance"] for v in views], np.int32),
        distance=np.array([v["distance"] for v in views], np.float32),
        elevation=np.array([v["elevation"] for v in views], np.float32),
        occluded=np.array([v["occluded"] for v in views], np.float32),
    )


def build_training_set(out_dir: str | Path, instances_per_class: int = 200, views: int = 3, seed: int = 1,
                       split: str = "train", classes: list[str] | None = None, workers: int = 1,
                       max_points: int = 2048, shard_size: int = 400, families: list[str] | None = None) -> dict[str, Any]:
    """Render ``instances_per_class`` instances per class (families of ``split`` in turn, only those named in
    ``families`` when given; classes with none of them are skipped) x ``views`` and write ``shard_<k>.npz``
    files to ``out_dir``; returns a summary (counts, seconds)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    classes = list(classes or CLASSES)
    jobs = []
    for cls in classes:
        fams = [f for f in families_for(cls, split) if families is None or f in families]
        for i in range(instances_per_class if fams else 0):
            jobs.append((cls, fams[i % len(fams)], i, views, seed, max_points))
    if not jobs:
        raise InputError(f"no family of {classes} in split {split!r} is among {families}")
    # interleave classes so every shard holds all of them
    order = np.random.default_rng(seed).permutation(len(jobs))
    jobs = [jobs[i] for i in order]
    t0 = time.time()
    R.warm_caches()
    buf: list[dict[str, Any]] = []
    k = n_views = 0
    ctx = mp.get_context("fork")
    pool = ctx.Pool(workers) if workers > 1 else None
    try:
        it = pool.imap(_instance_views, jobs, chunksize=4) if pool else map(_instance_views, jobs)
        for res in it:
            buf.extend(res)
            if len(buf) >= shard_size:
                _write_shard(out / f"shard_{k:03d}.npz", buf)
                n_views += len(buf)
                k += 1
                buf = []
                log.info("%d views in %.0f s", n_views, time.time() - t0)
        if buf:
            _write_shard(out / f"shard_{k:03d}.npz", buf)
            n_views += len(buf)
            k += 1
    finally:
        if pool:
            pool.close()
            pool.join()
    return {"instances": len(jobs), "views": n_views, "shards": k, "seconds": round(time.time() - t0, 1),
            "seed": seed, "split": split}


def _scan_views(args: tuple) -> list[dict[str, Any]]:
    name, shared_ext, label_file, n_copies, views, seed, max_points = args
    from llm_handover.datasets.real_scans import load_label_specs, load_real_scan

    base = load_real_scan(name, shared_ext, load_label_specs(label_file))
    out = []
    for c in range(n_copies):
        rng = np.random.default_rng([int(seed), _key(name), int(c), 21])
        # a label-preserving size jitter per copy (real objects of one kind differ by about this much)
        model = apply_op(base, ("global", ((0.9, 1.1), (0.9, 1.1), (0.9, 1.1))), rng)
        out += _model_views(model, rng, views, max_points, CLASSES.index(model.object_class), name, c)
    return out


def build_scan_shards(shared_ext: str | Path, out_dir: str | Path, names: list[str] | None = None,
                      label_files: list[str | Path] | None = None, copies: int = 40, views: int = 3, seed: int = 1,
                      workers: int = 1, max_points: int = 2048) -> dict[str, Any]:
    """Training views of the part-labelled real scans: per scan ``copies`` size-jittered copies (0.9-1.1 per
    axis) x ``views`` random views (:func:`render_training_view`: camera, distractors, depth model and
    dropout as for the generated shapes), one ``scan_<name>.npz`` per scan (its ``family`` field is the scan
    name), so a leave-one-mesh-out training can leave any scan's shard out. ``label_files``: label specs
    (default: ``real_scans.json`` and ``training_scans.json``)."""
    from llm_handover.datasets.real_scans import LABELS_FILE, load_label_specs

    files = [Path(f) for f in (label_files or [LABELS_FILE, TRAINING_SCANS_FILE])]
    jobs = []
    for f in files:
        for name in load_label_specs(f):
            if names is None or name in names:
                jobs.append((name, str(shared_ext), str(f), copies, views, seed, max_points))
    if not jobs:
        raise InputError(f"no labelled scans named {names} in {[str(f) for f in files]}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    R.warm_caches()
    counts = {}
    ctx = mp.get_context("fork")
    pool = ctx.Pool(workers) if workers > 1 else None
    try:
        it = pool.imap(_scan_views, jobs) if pool else map(_scan_views, jobs)
        for job, res in zip(jobs, it):
            _write_shard(out / f"scan_{job[0]}.npz", res)
            counts[job[0]] = len(res)
            log.info("scan %s: %d views (%.0f s)", job[0], len(res), time.time() - t0)
    finally:
        if pool:
            pool.close()
            pool.join()
    return {"scans": counts, "views": int(sum(counts.values())), "seconds": round(time.time() - t0, 1), "seed": seed}


def generate_family_scenes(out_dir: str | Path, split: str = "heldout", instances: int = 3, poses: int = 3,
                           seed: int = 202, classes: list[str] | None = None) -> list[Path]:
    """Scene folders (the evaluation layout of :func:`generator.generate_dataset`, rendered by the same
    generator with colour and its camera) of instances of the ``split`` families, for ``eval parts`` /
    ``eval handover`` on shapes never trained on (evaluation 5a)."""
    from llm_handover.io.scene import write_dataset_index

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    classes = list(classes or CLASSES)
    R.warm_caches()
    rels, stats = [], {}
    for cls in classes:
        fams = families_for(cls, split)
        for i in range(instances):
            fam = fams[i % len(fams)]
            rng = np.random.default_rng([int(seed), _key(cls), _key(fam), int(i), 20])
            model = build_family_model(cls, fam, rng)
            for p in range(poses):
                rel = G.scene_id(cls, i, p)
                gs = G.render_model(model, pose=p, seed=seed, instance=i, scene_name=rel)
                G.write_generated_scene(gs, out / rel)
                m = gs.scene.meta
                rels.append(rel)
                stats[rel] = {"object": cls, "object_pixels": m["object_pixels"], "visible_parts": m["visible_parts"],
                              "parts": m["parts"], "part_visibility": m["part_visibility"], "family": fam}
    write_dataset_index(out, rels, {"generator": f"llm_handover.datasets.training ({split} families)", "seed": int(seed),
                                    "classes": classes, "instances": int(instances), "poses": int(poses),
                                    "n_scenes": len(rels), "source": "synthetic", "scene_stats": stats})
    return [out / r for r in rels]


def load_shards(paths: list[str | Path]) -> dict[str, Any]:
    """Concatenate shards into flat arrays (points, normals, labels, offsets, table, cls, family, instance)."""
    parts: dict[str, list] = {k: [] for k in ("points", "normals", "labels", "table", "cls", "family", "instance",
                                               "distance", "elevation", "occluded")}
    offs = [np.zeros(1, np.int64)]
    base = 0
    for p in paths:
        z = np.load(p)
        for k, acc in parts.items():
            acc.append(z[k])
        offs.append(z["offsets"][1:] + base)
        base += int(z["offsets"][-1])
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["offsets"] = np.concatenate(offs)
    return out


__all__ = ["FAMILIES", "HELDOUT_FAMILIES", "TRAINING_SCANS_FILE", "TrainingView", "apply_op", "build_family_model", "build_scan_shards", "build_training_set",
           "families_for", "generate_family_scenes", "load_shards", "render_training_view"]
