"""Turn a user mesh with part labels into an :class:`ObjectModel`, rendered like the synthetic objects.

Two ways to say which surface belongs to which part:

* ``parts_from="submeshes"`` — the file holds one sub-mesh per part (an OBJ with ``o``/``g`` groups, a
  GLB/PLY scene, ...) named after the part (case-insensitive; ``_``/``-`` count as spaces; a suffix such
  as ``handle.001`` or ``handle_2`` is allowed) or mapped by ``part_map`` {sub-mesh name: part};
* ``parts_from="face-labels:FILE"`` (or ``face_labels=``) — one label per face of the (single) mesh, as a
  part name or an index into the class's catalog part list (-1 = unlabelled, dropped); FILE is a .npy,
  a .txt (one label per line) or a .json (a list, or {"labels": [...]}, or {part: [face indices]}).

Textured or vertex-coloured meshes keep their colours (sampled to vertices); others get a plain
per-part material. Coordinates times ``scale`` must be metres; the model's frame is the file's frame.
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import trimesh

from llm_handover.core.progress import progress as progress_bar
from llm_handover.core.catalog import CLASS_PARTS
from llm_handover.datasets.shapes import Material, ObjectModel, Piece
from llm_handover.errors import InputError, SceneIOError

log = logging.getLogger(__name__)

_DEFAULT_RGB = [(0.80, 0.25, 0.20), (0.25, 0.55, 0.80), (0.85, 0.75, 0.30), (0.40, 0.70, 0.40)]


def _norm(name: str) -> str:
    return re.sub(r"[\s_\-]+", " ", name.strip().lower())


def _match_part(name: str, parts: Sequence[str], part_map: Mapping[str, str] | None) -> str | None:
    if part_map and name in part_map:
        return part_map[name]
    n = _norm(name)
    for p in sorted(parts, key=len, reverse=True):
        pn = _norm(p)
        if n == pn or re.fullmatch(re.escape(pn) + r"([ .]?\d+)?", n):
            return p
    return None


def _vertex_colors(mesh: trimesh.Trimesh) -> np.ndarray | None:
    vis = getattr(mesh, "visual", None)
    if vis is None:
        return None
    try:
        if vis.kind == "texture":
            vis = vis.to_color()
        if vis.kind == "vertex":
            c = np.asarray(vis.vertex_colors, float)[:, :3] / 255.0
            return c if len(c) == len(mesh.vertices) else None
        if vis.kind == "face":  # spread face colours to vertices
            fc = np.asarray(vis.face_colors, float)[:, :3] / 255.0
            out = np.zeros((len(mesh.vertices), 3))
            cnt = np.zeros(len(mesh.vertices))
            for k in range(3):
                np.add.at(out, mesh.faces[:, k], fc)
                np.add.at(cnt, mesh.faces[:, k], 1)
            return out / np.maximum(cnt, 1)[:, None]
    except Exception as e:  # noqa: BLE001 - a broken texture must not stop the import
        log.warning("could not read colours of the mesh (%s); using plain materials", e)
    return None


def _check_units(meshes: list[trimesh.Trimesh], path: object, scale: float) -> None:
    v = np.vstack([m.vertices for m in meshes])
    ext = float(np.ptp(v, axis=0).max())
    if ext > 2.0:
        raise InputError(f"mesh {path} is {ext:.3g} units across after scale {scale}; objects here are metres "
                         f"(< 2 m): pass --scale 0.001 for millimetres or 0.01 for centimetres")
    if ext < 0.01:
        raise InputError(f"mesh {path} is only {ext:.3g} units across after scale {scale}; pass --scale to "
                         "convert it to metres")


def read_face_labels(path: str | os.PathLike, n_faces: int, parts: Sequence[str]) -> np.ndarray:
    """Per-face part indices (-1 = unlabelled) from a .npy / .txt / .json file."""
    p = Path(path)
    if not p.exists():
        raise SceneIOError("face-label file not found", p)
    if p.suffix == ".npy":
        raw = np.load(p, allow_pickle=False).tolist()
    elif p.suffix == ".json":
        obj = json.loads(p.read_text())
        if isinstance(obj, dict) and "labels" in obj:
            raw = obj["labels"]
        elif isinstance(obj, dict):
            raw = [-1] * n_faces
            for part, idx in obj.items():
                for i in idx:
                    if not 0 <= int(i) < n_faces:
                        raise InputError(f"{p}: face index {i} of part {part!r} is outside 0..{n_faces - 1}")
                    raw[int(i)] = part
        else:
            raw = obj
    else:
        raw = [ln.strip() for ln in p.read_text().splitlines() if ln.strip()]
    if len(raw) != n_faces:
        raise InputError(f"{p} has {len(raw)} face labels but the mesh has {n_faces} faces; give one label per face")
    out = np.empty(n_faces, np.int64)
    for i, lab in enumerate(raw):
        if isinstance(lab, str) and not re.fullmatch(r"-?\d+", lab):
            m = _match_part(lab, parts, None)
            if m is None:
                raise InputError(f"{p}: face {i} has label {lab!r}, not a part of this class {list(parts)}")
            out[i] = parts.index(m)
        else:
            k = int(lab)
            if k < -1 or k >= len(parts):
                raise InputError(f"{p}: face {i} has label {k}; use -1 or 0..{len(parts) - 1} for {list(parts)}")
            out[i] = k
    return out


def model_from_face_labels(mesh: trimesh.Trimesh, labels: np.ndarray, object_class: str, source: str,
                           colors: np.ndarray | None = None, params: dict | None = None) -> ObjectModel:
    """Split ``mesh`` into one piece per part by per-face indices into the class's part list."""
    parts = CLASS_PARTS[object_class]
    if colors is None:
        colors = _vertex_colors(mesh)
    out: dict[str, list[Piece]] = {}
    for k, name in enumerate(parts):
        idx = np.flatnonzero(labels == k)
        if len(idx) == 0:
            raise InputError(f"no face of {source} is labelled {name!r}; every part of a {object_class} needs faces")
        used, inv = np.unique(mesh.faces[idx], return_inverse=True)
        sub = trimesh.Trimesh(mesh.vertices[used], inv.reshape(-1, 3), process=False)
        vc = colors[used] if colors is not None else None
        out[name] = [Piece(sub, Material("plastic", _DEFAULT_RGB[k % 4], 0.25, 20.0, 1000.0), vc)]
    return ObjectModel(object_class, out, dict(params or {}), source=source)


def import_mesh(path: str | os.PathLike, object_class: str, parts_from: str = "submeshes", scale: float = 1.0,
                part_map: Mapping[str, str] | None = None, face_labels: np.ndarray | str | None = None) -> ObjectModel:
    """Load a part-labelled mesh as an :class:`ObjectModel` (see the module docstring)."""
    if object_class not in CLASS_PARTS:
        raise InputError(f"unknown object class {object_class!r}; choose one of {', '.join(CLASS_PARTS)}")
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"scale must be a positive number, got {scale}")
    p = Path(path)
    if not p.exists():
        raise SceneIOError("mesh file not found", p)
    parts = CLASS_PARTS[object_class]
    if parts_from.startswith("face-labels") or face_labels is not None:
        if face_labels is None:
            _, _, fname = parts_from.partition(":")
            if not fname:
                raise InputError("--parts-from face-labels needs a file: face-labels:labels.txt")
            face_labels = fname
        try:
            mesh = trimesh.load(p, force="mesh", process=False)
        except Exception as e:  # noqa: BLE001 - trimesh raises many types on bad files
            raise SceneIOError(f"is not a readable mesh ({e})", p) from None
        mesh.apply_scale(scale)
        _check_units([mesh], p, scale)
        labels = (read_face_labels(face_labels, len(mesh.faces), parts) if isinstance(face_labels, (str, os.PathLike))
                  else np.asarray(face_labels, np.int64))
        if labels.shape != (len(mesh.faces),):
            raise InputError(f"face_labels has shape {labels.shape}; the mesh has {len(mesh.faces)} faces")
        return model_from_face_labels(mesh, labels, object_class, str(p), params={"scale": scale})
    if parts_from != "submeshes":
        raise InputError(f"parts_from must be 'submeshes' or 'face-labels:FILE', got {parts_from!r}")
    if p.suffix.lower() == ".obj":
        return _import_obj_groups(p, object_class, scale, part_map)
    try:
        scene = trimesh.load(p, force="scene", split_object=True, group_material=False, process=False)
    except TypeError:
        scene = trimesh.load(p, force="scene", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many types on bad files
        raise SceneIOError(f"is not a readable mesh ({e})", p) from None
    pieces: dict[str, list[Piece]] = {n: [] for n in parts}
    unmatched = []
    for node in scene.graph.nodes_geometry:
        T, gname = scene.graph[node]
        geom = scene.geometry[gname]
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        part = _match_part(str(node), parts, part_map) or _match_part(str(gname), parts, part_map)
        if part is None:
            unmatched.append(str(gname))
            continue
        m = geom.copy()
        m.apply_transform(T)
        m.apply_scale(scale)
        k = parts.index(part)
        pieces[part].append(Piece(m, Material("plastic", _DEFAULT_RGB[k % 4], 0.25, 20.0, 1000.0), _vertex_colors(m)))
    missing = [n for n, v in pieces.items() if not v]
    if missing:
        raise InputError(
            f"{p}: no sub-mesh for part(s) {missing} of a {object_class}; sub-meshes are named {unmatched or 'as parts'}. "
            f"Name each sub-mesh after its part ({', '.join(parts)}), pass part_map, or use face-labels:FILE"
        )
    if unmatched:
        log.warning("%s: sub-meshes %s match no part of a %s and are ignored", p, unmatched, object_class)
    _check_units([pc.mesh for v in pieces.values() for pc in v], p, scale)
    return ObjectModel(object_class, pieces, {"scale": scale}, source=str(p))


def _obj_face_groups(path: Path) -> tuple[list[str], list[int]]:
    """Group name of every (fan-triangulated) face of an OBJ file, in file order."""
    names: list[str] = []
    face_group: list[int] = []
    current = -1
    with open(path, "r", errors="replace") as fh:
        for line in fh:
            if line.startswith(("o ", "g ")):
                name = line[2:].strip() or f"group{len(names)}"
                if name in names:
                    current = names.index(name)
                else:
                    names.append(name)
                    current = len(names) - 1
            elif line.startswith("f "):
                n = len(line.split()) - 1
                face_group.extend([current] * max(n - 2, 0))
    return names, face_group


def _import_obj_groups(p: Path, object_class: str, scale: float, part_map: Mapping[str, str] | None) -> ObjectModel:
    parts = CLASS_PARTS[object_class]
    names, groups = _obj_face_groups(p)
    try:
        mesh = trimesh.load(p, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many types on bad files
        raise SceneIOError(f"is not a readable mesh ({e})", p) from None
    if len(groups) != len(mesh.faces):
        raise SceneIOError(f"has {len(groups)} faces in its text but trimesh read {len(mesh.faces)}; export the parts "
                           "as a .glb/.ply scene or use face-labels:FILE", p)
    mesh.apply_scale(scale)
    _check_units([mesh], p, scale)
    g2p = np.array([parts.index(m) if (m := _match_part(n, parts, part_map)) else -1 for n in names] + [-1])
    labels = g2p[np.asarray(groups)]  # group -1 (faces before any o/g) -> last entry, -1
    unmatched = [n for n, k in zip(names, g2p) if k < 0]
    if unmatched:
        log.warning("%s: groups %s match no part of a %s and are ignored", p, unmatched, object_class)
    missing = [parts[k] for k in range(len(parts)) if not (labels == k).any()]
    if missing:
        raise InputError(f"{p}: no o/g group for part(s) {missing} of a {object_class}; groups are {names}. "
                         f"Name each group after its part ({', '.join(parts)}), pass part_map, or use face-labels:FILE")
    return model_from_face_labels(mesh, labels, object_class, str(p), params={"scale": scale})


def generate_from_mesh(mesh_path: str | os.PathLike, object_class: str | None, out_dir: str | os.PathLike,
                       parts_from: str = "submeshes", poses: int = 3, seed: int = 0, scale: float = 1.0) -> list[Path]:
    """Render ``poses`` scenes of an imported mesh into ``out_dir`` (+ index.json)."""
    from llm_handover.datasets.generator import render_model, write_generated_scene
    from llm_handover.io.scene import write_dataset_index

    if not object_class:
        raise InputError("--mesh needs --object CLASS (e.g. --object mug) to know its part names")
    model = import_mesh(mesh_path, object_class, parts_from=parts_from, scale=scale)
    out = Path(out_dir)
    stem = Path(mesh_path).stem
    rels = []
    for k in progress_bar(range(poses), total=poses, desc="dataset generate --mesh", unit="pose"):
        rel = f"{object_class.replace(' ', '_')}_{stem}_p{k}"
        gs = render_model(model, pose=k, seed=seed, instance=stem, scene_name=rel)
        write_generated_scene(gs, out / rel)
        rels.append(rel)
    write_dataset_index(out, rels, {"source": str(mesh_path), "object": object_class, "poses": poses, "seed": seed})
    return [out / r for r in rels]
