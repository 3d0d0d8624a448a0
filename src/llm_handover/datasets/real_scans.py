"""Part labels for real scanned meshes (``../shared/ext/meshes``) and their rendering.

The scans themselves are not in the repository; ``real_scans.json`` (next to this module) holds, per
scan, the mesh path relative to the shared folder, its class, a unit scale, and simple geometric cuts in
the mesh's own frame that assign every face to a part (face centroids are tested; the first matching
rule wins, unmatched faces get ``default``). A rule is ``{"part": name, <condition>...}`` where every
condition must hold:

* ``"axis": [x, y, z], "min": a, "max": b`` — a slab ``a <= axis . c <= b`` (either bound optional; the
  axis is normalised), e.g. "everything beyond 0.09 m along the handle axis is the head";
* ``"box": {"min": [x, y, z], "max": [x, y, z]}`` — an axis-aligned box;
* ``"sphere": {"center": [x, y, z], "radius": r}`` — a ball, e.g. around a scissor pivot;
* ``"radial": {"point": p, "axis": a, "min": r0, "max": r1}`` — distance from a line, e.g. a mug
  handle is what sticks out of the body's radius.

A scan that already comes split into parts (PartNet) gives ``"submeshes": {part: [files]}`` instead of
``mesh``/``rules``, with optional ``rotate_x_deg`` (90 turns a y-up mesh z-up) and ``scale``.

Labels were set by inspecting each mesh's extents and views and checked by rendering them
(``llm-handover dataset generate --real-scans ../shared/ext --out DIR`` then ``dataset show``).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from llm_handover.core.progress import progress as progress_bar
from llm_handover.core.catalog import CLASS_PARTS
from llm_handover.datasets.importer import _vertex_colors, model_from_face_labels
from llm_handover.datasets.shapes import ObjectModel
from llm_handover.errors import InputError, SceneIOError

log = logging.getLogger(__name__)

LABELS_FILE = Path(__file__).with_name("real_scans.json")


@lru_cache(maxsize=1)
def _load_specs_cached(path: str) -> dict[str, dict[str, Any]]:
    obj = json.loads(Path(path).read_text())
    return {k: v for k, v in obj.items() if not k.startswith("_")}


def load_label_specs(path: str | os.PathLike | None = None) -> dict[str, dict[str, Any]]:
    """Scan name -> label spec (see the module docstring)."""
    return dict(_load_specs_cached(str(path or LABELS_FILE)))


def _cond_mask(c: np.ndarray, rule: Mapping[str, Any]) -> np.ndarray:
    ok = np.ones(len(c), bool)
    if "axis" in rule:
        a = np.asarray(rule["axis"], float)
        s = c @ (a / np.linalg.norm(a))
        if "min" in rule:
            ok &= s >= float(rule["min"])
        if "max" in rule:
            ok &= s <= float(rule["max"])
    if "box" in rule:
        lo, hi = np.asarray(rule["box"]["min"], float), np.asarray(rule["box"]["max"], float)
        ok &= np.all((c >= lo) & (c <= hi), axis=1)
    if "sphere" in rule:
        ok &= np.linalg.norm(c - np.asarray(rule["sphere"]["center"], float), axis=1) <= float(rule["sphere"]["radius"])
    if "radial" in rule:
        r = rule["radial"]
        a = np.asarray(r["axis"], float)
        a /= np.linalg.norm(a)
        d = c - np.asarray(r["point"], float)
        dist = np.linalg.norm(d - np.outer(d @ a, a), axis=1)
        if "min" in r:
            ok &= dist >= float(r["min"])
        if "max" in r:
            ok &= dist <= float(r["max"])
    return ok


def face_labels_from_rules(mesh: trimesh.Trimesh, spec: Mapping[str, Any]) -> np.ndarray:
    """Per-face part index for a mesh (in the spec's mesh frame, before ``scale``)."""
    parts: Sequence[str] = CLASS_PARTS[spec["object"]]
    c = np.asarray(mesh.triangles_center)
    labels = np.full(len(c), parts.index(spec["default"]), np.int64)
    done = np.zeros(len(c), bool)
    for rule in spec.get("rules", []):
        if rule["part"] not in parts:
            raise InputError(f"label rule part {rule['part']!r} is not a part of a {spec['object']} {list(parts)}")
        m = _cond_mask(c, rule) & ~done
        labels[m] = parts.index(rule["part"])
        done |= m
    return labels


def load_real_scan(name: str, shared_ext: str | os.PathLike, specs: Mapping[str, Any] | None = None) -> ObjectModel:
    """The labelled :class:`ObjectModel` of one scan (its texture sampled to vertex colours)."""
    specs = specs or load_label_specs()
    if name not in specs:
        raise InputError(f"no part labels for scan {name!r}; labelled scans: {', '.join(sorted(specs))}")
    spec = specs[name]
    if "submeshes" in spec:
        return _load_submesh_scan(name, spec, Path(shared_ext))
    path = Path(shared_ext) / spec["mesh"]
    if not path.exists():
        raise SceneIOError(f"mesh of scan {name!r} not found; is --real-scans the shared ext folder?", path)
    mesh = trimesh.load(path, force="mesh", process=False)
    colors = _vertex_colors(mesh)
    labels = face_labels_from_rules(mesh, spec)
    scale = float(spec.get("scale", 1.0))
    if scale != 1.0:
        mesh.apply_scale(scale)
    model = model_from_face_labels(mesh, labels, spec["object"], source=str(spec["mesh"]), colors=colors,
                                   params={"scan": name, "scale": scale})
    if colors is None:  # untextured scans (ContactDB STL): a plain per-part colour
        from llm_handover.datasets.shapes import Material, Piece

        tints = spec.get("colors", {})
        for k, (pname, pieces) in enumerate(model.parts.items()):
            rgb = tuple(tints.get(pname, [(0.75, 0.72, 0.68), (0.25, 0.35, 0.6), (0.7, 0.3, 0.25)][k % 3]))
            model.parts[pname] = [Piece(p.mesh, Material("plastic", rgb, 0.3, 25.0, 1000.0)) for p in pieces]
    return model


def _spec_transform(spec: Mapping[str, Any]) -> np.ndarray:
    """4x4 from the spec's optional ``rotate_x_deg`` (e.g. 90 for a y-up mesh) and ``scale``."""
    a = np.radians(float(spec.get("rotate_x_deg", 0.0)))
    T = np.eye(4)
    T[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:3, :3] *= float(spec.get("scale", 1.0))
    return T


def _load_submesh_scan(name: str, spec: Mapping[str, Any], root: Path) -> ObjectModel:
    """A scan that already comes as one mesh file (or several) per part (PartNet)."""
    from llm_handover.datasets.shapes import Material, Piece

    parts = CLASS_PARTS[spec["object"]]
    T = _spec_transform(spec)
    out: dict[str, list] = {}
    for k, part in enumerate(parts):
        files = spec["submeshes"].get(part)
        if not files:
            raise InputError(f"scan {name!r} has no sub-mesh for part {part!r}")
        pieces = []
        for f in files:
            path = root / f
            if not path.exists():
                raise SceneIOError(f"sub-mesh of scan {name!r} not found", path)
            m = trimesh.load(path, force="mesh", process=False)
            colors = _vertex_colors(m)
            m.apply_transform(T)
            rgb = tuple(spec.get("colors", {}).get(part, (0.7, 0.7, 0.7)))
            pieces.append(Piece(m, Material("plastic", rgb, 0.4, 30.0, 1000.0), colors))
        out[part] = pieces
    return ObjectModel(spec["object"], out, {"scan": name, "scale": float(spec.get("scale", 1.0))},
                       source=str(spec["submeshes"][parts[0]][0]))


def generate_real_scans(shared_ext: str | os.PathLike, out_dir: str | os.PathLike, names: Sequence[str] | None = None,
                        poses: int = 3, seed: int = 0, workers: int | None = None) -> list[Path]:
    """Render every labelled scan (or ``names``) in ``poses`` resting poses into ``out_dir`` + index.json."""
    from llm_handover.datasets.generator import render_model, write_generated_scene
    from llm_handover.io.scene import write_dataset_index

    root = Path(shared_ext)
    if not (root / "meshes").is_dir():
        raise SceneIOError("has no meshes/ folder; pass the shared ext folder (../shared/ext)", root)
    specs = load_label_specs()
    todo = list(names) if names else sorted(specs)
    out = Path(out_dir)
    rels = []
    for name in progress_bar(todo, total=len(todo), desc="dataset generate --real-scans", unit="scan"):
        model = load_real_scan(name, root, specs)
        for k in range(poses):
            rel = f"{name}_p{k}"
            gs = render_model(model, pose=k, seed=seed, instance=name, scene_name=rel)
            write_generated_scene(gs, out / rel)
            rels.append(rel)
        log.info("rendered scan %s (%s)", name, model.object_class)
    write_dataset_index(out, rels, {"source": "real scans", "shared_ext": str(root), "labels": str(LABELS_FILE.name),
                                    "scans": todo, "poses": poses, "seed": seed})
    return [out / r for r in rels]
