"""Procedural, parameterised 3D models of the paper's 12 classes, one mesh (or a few pieces) per part.

``build_model(object_class, rng)`` returns an :class:`ObjectModel` whose parts carry the catalog's exact
part names (:data:`llm_handover.core.catalog.CLASS_PARTS`). Each class draws its shape parameters from
real-world ranges (a hammer 25-35 cm long, a mug 8-12 cm tall with a closed handle loop, scissors with two
finger loops, a spray bottle whose trigger hangs under its nozzle, ...); the drawn values are kept in
``ObjectModel.params``. Models live in their own object frame (metres); the pose generator places them.

Every part is a list of :class:`Piece` (mesh + material), so a part can have several materials (a
plier handle = steel core + rubber grip) and still carry one label.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import QhullError

from llm_handover.core.catalog import CLASS_PARTS
from llm_handover.datasets import meshkit as mk


# ------------------------------------------------------------------------------------------------ materials
@dataclass(frozen=True)
class Material:
    """Surface appearance: ``kind`` selects the procedural texture (plastic, rubber, metal, brushed,
    wood, ceramic, label, bristle); ``rgb`` in [0, 1]; ``specular`` strength and ``shininess``;
    ``density`` in kg/m^3 for the centre of mass (resting poses)."""

    kind: str
    rgb: tuple[float, float, float]
    specular: float = 0.2
    shininess: float = 20.0
    density: float = 1000.0


def _hex(h: str) -> tuple[float, float, float]:
    h = h.lstrip("#")
    return tuple(int(h[i : i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]


def _jitter(rng: np.random.Generator, rgb: tuple[float, float, float], amount: float = 0.05):
    c = np.clip(np.asarray(rgb) * (1 + rng.uniform(-amount, amount)) + rng.uniform(-amount, amount, 3) * 0.5, 0, 1)
    return tuple(float(x) for x in c)


def plastic(rng, colors, spec=0.35, shin=30.0) -> Material:
    return Material("plastic", _jitter(rng, _hex(colors[rng.integers(len(colors))])), spec, shin, 1100.0)


def rubber(rng, colors) -> Material:
    return Material("rubber", _jitter(rng, _hex(colors[rng.integers(len(colors))])), 0.08, 8.0, 1200.0)


def metal(rng, shade: str | None = None, brushed: bool = False) -> Material:
    shades = ["#b8bcc2", "#9ea3aa", "#c9ccd0", "#7d8289"]
    c = shade or shades[rng.integers(len(shades))]
    return Material("brushed" if brushed else "metal", _jitter(rng, _hex(c), 0.03), 0.9, 60.0, 7800.0)


def wood(rng) -> Material:
    return Material("wood", _jitter(rng, _hex(["#b07a45", "#c58f56", "#9a6533", "#d2a56c"][rng.integers(4)])), 0.12, 10.0, 700.0)


def ceramic(rng, colors) -> Material:
    return Material("ceramic", _jitter(rng, _hex(colors[rng.integers(len(colors))]), 0.03), 0.55, 45.0, 2300.0)


# ------------------------------------------------------------------------------------------------ model
@dataclass(frozen=True)
class Piece:
    """One mesh of a part with its material. ``vertex_colors`` (V, 3) in [0, 1], optional, overrides
    the material colour (imported textured scans)."""

    mesh: trimesh.Trimesh
    material: Material
    vertex_colors: np.ndarray | None = None


@dataclass
class ObjectModel:
    """A part-labelled object in its own frame. ``parts``: part name -> pieces (in catalog order)."""

    object_class: str
    parts: dict[str, list[Piece]]
    params: dict[str, float | str] = field(default_factory=dict)
    source: str = "synthetic"

    def part_mesh(self, name: str) -> trimesh.Trimesh:
        return mk.concat([p.mesh for p in self.parts[name]])

    def part_meshes(self) -> dict[str, trimesh.Trimesh]:
        return {n: self.part_mesh(n) for n in self.parts}

    def all_vertices(self) -> np.ndarray:
        return np.vstack([p.mesh.vertices for ps in self.parts.values() for p in ps])

    def center_of_mass(self) -> np.ndarray:
        """Density-weighted centre of the pieces' convex hulls (robust for open or overlapping meshes)."""
        cs, ws = [], []
        for ps in self.parts.values():
            for p in ps:
                try:
                    hull = p.mesh.convex_hull
                    vol = max(float(hull.volume), 1e-9)
                    c = hull.center_mass
                except (QhullError, ValueError):  # degenerate (flat) piece
                    vol, c = 1e-9, p.mesh.vertices.mean(0)
                if p.material.kind == "ceramic" or p.mesh.is_watertight is False:
                    vol *= 0.35  # hollow / shell pieces weigh less than their hull
                cs.append(c)
                ws.append(vol * p.material.density)
        w = np.asarray(ws)
        return (np.asarray(cs) * w[:, None]).sum(0) / w.sum()


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


# ------------------------------------------------------------------------------------------------ classes
def build_hammer(rng: np.random.Generator) -> ObjectModel:
    L = _u(rng, 0.25, 0.35)
    hx = _u(rng, 0.024, 0.032)  # head size along the handle axis
    hz = _u(rng, 0.020, 0.028)  # head thickness
    hlen = _u(rng, 0.095, 0.13)  # head length across the handle
    style = ["claw", "claw", "peen", "sledge"][rng.integers(4)]
    hw, hh = _u(rng, 0.013, 0.017), _u(rng, 0.010, 0.013)  # handle half-sizes (y, z)
    n = 40
    x = np.linspace(0.0, L - hx * 0.5, n)
    s = x / x[-1]
    prof = 1.0 + 0.12 * np.exp(-(((s - 0.18) / 0.16) ** 2)) - 0.22 * np.clip((s - 0.6) / 0.4, 0, 1)
    cap = mk.rounded_ends(n, 1.0, 0.05, 0.35)
    cap[s > 0.5] = 1.0
    path = np.column_stack([x, np.zeros(n), np.zeros(n)])
    handle_mat = [wood(rng), rubber(rng, ["#202020", "#c0392b", "#e67e22", "#1f4e99", "#f1c40f"])][rng.integers(2)]
    handle = [Piece(mk.tube(path, hw * prof * cap, hh * prof * cap, sections=24, power=2.4), handle_mat)]
    if handle_mat.kind == "rubber" and rng.random() < 0.7:  # fibreglass core visible near the head
        core = mk.tube(path[n // 2 :], hw * 0.8, hh * 0.8, sections=20)
        handle.append(Piece(core, plastic(rng, ["#f1c40f", "#e8e8e8", "#202020"])))
    head_mat = metal(rng, ["#5f6469", "#7d8289", "#3c3f43", "#9ea3aa"][rng.integers(4)])
    xc = L - hx / 2
    pieces = [mk.box((hx, hlen * 0.34, hz), (xc, 0.0, 0.0))]
    # striking face: a short lathe along -y
    rf = hx * 0.56
    face_len = hlen * 0.36
    face = mk.lathe([[0, 0], [rf * 0.85, 0], [rf, 0.003], [rf, face_len * 0.55], [rf * 0.8, face_len]], 28)
    pieces.append(mk.transformed(face, mk.translate(xc, -hlen * 0.5, 0) @ mk.rot_x(-np.pi / 2)))
    if style == "claw":
        t = np.linspace(0, 1, 14)
        cp = np.column_stack([xc - hx * 0.9 * t**2, hlen * 0.14 + hlen * 0.5 * t, np.zeros_like(t)])
        for zs in (-1, 1):
            p = cp.copy()
            p[:, 2] = zs * hz * 0.24
            pieces.append(mk.tube(p, hx * 0.45 * (1 - 0.75 * t), hz * 0.24 * (1 - 0.4 * t), sections=14))
    elif style == "peen":
        ball = trimesh.creation.icosphere(2, radius=hx * 0.55)
        ball.apply_translation((xc, hlen * 0.42, 0))
        pieces.append(ball)
        pieces.append(mk.cylinder(hx * 0.35, (xc, hlen * 0.15, 0), (xc, hlen * 0.42, 0), 20))
    else:
        pieces.append(mk.transformed(face, mk.translate(xc, hlen * 0.5, 0) @ mk.rot_x(np.pi / 2)))
    head = [Piece(mk.concat(pieces), head_mat)]
    return ObjectModel("hammer", {"handle": handle, "head": head},
                       {"length": L, "head_length": hlen, "head_style": style, "handle_width": 2 * hw})


def build_knife(rng: np.random.Generator) -> ObjectModel:
    bl = _u(rng, 0.10, 0.20)
    bw = _u(rng, 0.020, 0.045)
    hl = _u(rng, 0.09, 0.13)
    hw, hh = _u(rng, 0.010, 0.013), _u(rng, 0.007, 0.009)
    n = 30
    x = np.linspace(0, hl, n)
    s = x / hl
    prof = (1.0 + 0.08 * np.sin(np.pi * s)) * mk.rounded_ends(n, 1.0, 0.08, 0.4)
    prof[s > 0.5] = np.maximum(prof[s > 0.5], 0.9)
    path = np.column_stack([x, np.zeros(n), np.zeros(n)])
    hmat = [wood(rng), plastic(rng, ["#151515", "#2b2b2b", "#7a1f1f", "#1f3a7a", "#e8e8e8"], 0.3)][rng.integers(2)]
    handle = [Piece(mk.tube(path, hw * prof, hh * prof, sections=22, power=2.6), hmat)]
    if hmat.kind == "wood":  # rivets
        riv = mk.concat([mk.cylinder(0.0025, (hl * f, 0, -hh * 1.02), (hl * f, 0, hh * 1.02), 12) for f in (0.25, 0.6)])
        handle.append(Piece(riv, metal(rng)))
    # blade outline in x-y: spine at +y, cutting edge at -y curving up to the tip
    x0, x1 = hl - 0.004, hl + bl
    spine = hw * 0.6
    tt = np.linspace(0, 1, 40)
    edge_y = spine - bw + (bw - 0.002) * np.clip((tt - 0.55) / 0.45, 0, 1) ** 2.2
    edge = np.column_stack([x0 + 0.008 + (x1 - x0 - 0.008) * tt, edge_y])
    top = np.column_stack([np.linspace(x1 - 0.002, x0, 30), np.full(30, spine)])
    top[:6, 1] -= np.linspace(0.0015, 0, 6) * 0
    outline = np.vstack([[[x0, spine - bw * 0.6]], edge, [[x1, spine - 0.001]], top])
    bevel = lambda xy: 0.25 + 0.75 * np.clip((xy[:, 1] - (spine - bw)) / bw, 0, 1) ** 0.6
    blade = [Piece(mk.slab(outline, _u(rng, 0.0016, 0.0024), thickness_fn=bevel), metal(rng, brushed=True))]
    bolster = mk.tube(np.array([[hl - 0.006, 0, 0], [hl + 0.002, 0, 0]]), hw * 0.95, hh * 0.8, sections=18)
    blade.append(Piece(bolster, metal(rng)))
    return ObjectModel("knife", {"handle": handle, "blade": blade},
                       {"blade_length": bl, "blade_width": bw, "handle_length": hl, "length": hl + bl})


def build_mug(rng: np.random.Generator) -> ObjectModel:
    H = _u(rng, 0.08, 0.12)
    R = _u(rng, 0.036, 0.048)
    Rb = R * _u(rng, 0.82, 1.0)
    t = _u(rng, 0.004, 0.006)
    band = 0.007
    zr = H - band
    belly = _u(rng, 0.0, 0.06)
    zs = np.linspace(0.006, zr, 12)
    rs = Rb + (R - Rb) * (zs / zr) + belly * R * np.sin(np.pi * zs / zr)
    outer = [[0, 0], [Rb - 0.005, 0], [Rb - 0.001, 0.002]] + [[r, z] for r, z in zip(rs, zs)]
    inner = [[r - t, z] for r, z in zip(rs[::-1], zs[::-1])][:-1] + [[Rb - t - 0.004, 0.009], [0, 0.009]]
    body_mesh = mk.lathe(np.array(outer + inner), 56)
    cer = ceramic(rng, ["#f4f4f0", "#2a5d9f", "#c0392b", "#2e8b57", "#f0c808", "#333333", "#e9d8c4", "#7f4f9f"])
    rim_prof = [[rs[-1], zr], [R, H - 0.0015], [R - 0.0015, H], [R - t + 0.0015, H], [R - t, H - 0.0015], [rs[-1] - t, zr]]
    rim_mesh = mk.lathe(np.array(rim_prof), 56)
    rim_mat = cer if rng.random() < 0.7 else ceramic(rng, ["#f4f4f0", "#333333", "#c9a227"])
    # D-shaped handle loop in the x-z plane, both ends sunk into the wall
    w = _u(rng, 0.022, 0.034)
    zt, zb = H * _u(rng, 0.72, 0.82), H * _u(rng, 0.18, 0.3)
    phi = np.linspace(np.pi / 2, -np.pi / 2, 36)
    c = np.cos(phi)
    xa = np.interp([zt, zb], zs, rs).mean() - t * 0.6
    hx = xa + w * np.sign(c) * np.abs(c) ** 0.55
    hz = (zt + zb) / 2 + (zt - zb) / 2 * np.sin(phi)
    path = np.column_stack([hx, np.zeros_like(hx), hz])
    handle_mesh = mk.tube(path, _u(rng, 0.004, 0.0055), _u(rng, 0.006, 0.008), sections=18, up=(0, 1, 0))
    return ObjectModel("mug", {"body": [Piece(body_mesh, cer)], "handle": [Piece(handle_mesh, cer)],
                               "rim": [Piece(rim_mesh, rim_mat)]},
                       {"height": H, "radius": R, "bottom_radius": Rb, "handle_width": w})


def build_pan(rng: np.random.Generator) -> ObjectModel:
    D = _u(rng, 0.20, 0.28)
    Rt, Rb = D / 2, D / 2 * _u(rng, 0.72, 0.82)
    H = _u(rng, 0.035, 0.055)
    t = 0.004
    zs = np.linspace(0.012, H, 8)
    rs = Rb + (Rt - Rb) * ((zs - 0.012) / (H - 0.012)) ** 1.3
    outer = [[0, 0], [Rb - 0.012, 0], [Rb - 0.003, 0.003]] + [[r, z] for r, z in zip(rs, zs)] + [[Rt - t * 0.5, H + 0.001]]
    inner = [[Rt - t * 0.5, H + 0.001]] + [[r - t, z] for r, z in zip(rs[::-1], zs[::-1])] + [[Rb - t - 0.01, t], [0, t]]
    out_mat = [plastic(rng, ["#1a1a1a", "#8b1e1e", "#2f4f4f"], 0.4), metal(rng, "#b8bcc2", brushed=True)][rng.integers(2)]
    in_mat = Material("plastic", _jitter(rng, _hex("#242424")), 0.35, 25.0, 2700.0) if rng.random() < 0.7 else out_mat
    body = [Piece(mk.lathe(np.array(outer), 64), out_mat), Piece(mk.lathe(np.array(inner), 64), in_mat)]
    Lh = _u(rng, 0.15, 0.22)
    ang = np.radians(_u(rng, 8, 20))
    n = 30
    s = np.linspace(0, 1, n)
    z0 = H * 0.72
    path = np.column_stack([Rt - 0.012 + Lh * s * np.cos(ang), np.zeros(n), z0 + Lh * s * np.sin(ang)])
    rw = 0.011 * (1 + 0.35 * s) * mk.rounded_ends(n, 1.0, 0.06, 0.5)
    rw[s < 0.5] = 0.011 * (1 + 0.35 * s[s < 0.5])
    hmat = [plastic(rng, ["#111111", "#3a2a1a"], 0.25), wood(rng), metal(rng, brushed=True)][rng.integers(3)]
    handle = [Piece(mk.tube(path, rw, rw * 0.55, sections=20, power=2.6), hmat)]
    bracket = mk.box((0.03, 0.024, 0.014), (Rt + 0.002, 0, z0 - 0.002))
    handle.append(Piece(bracket, metal(rng)))
    return ObjectModel("pan", {"handle": handle, "body": body},
                       {"diameter": D, "height": H, "handle_length": Lh, "handle_angle_deg": float(np.degrees(ang))})


def build_plier(rng: np.random.Generator) -> ObjectModel:
    L = _u(rng, 0.15, 0.22)
    jl = L * _u(rng, 0.24, 0.34)
    th = _u(rng, 0.009, 0.012)
    w0 = _u(rng, 0.018, 0.026)
    needle = rng.random() < 0.5
    wt = 0.0035 if needle else _u(rng, 0.008, 0.012)
    steel = metal(rng, ["#7d8289", "#9ea3aa", "#5f6469"][rng.integers(3)])
    tt = np.linspace(0, 1, 20)
    half = []
    for side in (1, -1):
        wy = (w0 / 2 + (wt / 2 - w0 / 2) * tt**0.8) * side
        xs = -0.004 + (jl + 0.004) * tt
        gap = 0.0006 * side
        outline = np.vstack([np.column_stack([xs, wy]), np.column_stack([xs[::-1], np.full(20, gap)])])
        half.append(mk.slab(outline, th * 0.8))
    jaws = [Piece(mk.concat(half), steel)]
    pr = w0 * 0.55
    pivot_mesh = mk.concat([mk.cylinder(pr, (0, 0, -th * 0.5), (0, 0, th * 0.5), 28),
                            mk.cylinder(pr * 0.45, (0, 0, -th * 0.62), (0, 0, th * 0.62), 20)])
    pivot = [Piece(pivot_mesh, metal(rng, "#c9ccd0"))]
    lh = L - jl
    spread = _u(rng, 0.018, 0.03)
    grip = rubber(rng, ["#c0392b", "#1f4e99", "#e67e22", "#f1c40f", "#202020", "#27ae60"])
    handles = []
    n = 26
    s = np.linspace(0, 1, n)
    for side in (1, -1):
        px = -0.002 - lh * s
        py = side * (0.004 + spread * np.sin(np.pi / 2 * s) ** 1.2 - 0.004 * s**3)
        path = np.column_stack([px, py, np.zeros(n)])
        handles.append(Piece(mk.tube(path[: n // 3 + 2], 0.0055, th * 0.42, sections=16, power=3), steel))
        gs = s[n // 3 :]
        gr = mk.rounded_ends(len(gs), 1.0, 0.08, 0.6)
        gr[: len(gs) // 2] = 1.0
        handles.append(Piece(mk.tube(path[n // 3 :], 0.0075 * gr, th * 0.52 * gr, sections=18), grip))
    return ObjectModel("plier", {"handles": handles, "pivot": pivot, "jaws": jaws},
                       {"length": L, "jaw_length": jl, "needle_nose": str(needle), "thickness": th})


def build_scissor(rng: np.random.Generator) -> ObjectModel:
    L = _u(rng, 0.15, 0.22)
    bl = L * _u(rng, 0.50, 0.58)
    bw = _u(rng, 0.011, 0.017)
    open_ang = np.radians(_u(rng, 2.0, 14.0))
    bt = 0.0022
    steel = metal(rng, brushed=True)
    tt = np.linspace(0, 1, 30)
    blades = []
    handles = []
    col = plastic(rng, ["#e67e22", "#c0392b", "#1f4e99", "#111111", "#27ae60", "#8e44ad"], 0.3)
    lh = L - bl
    for k, side in enumerate((1, -1)):
        xs = -0.012 + (bl + 0.012) * tt
        back = side * bw * (1 - tt**1.6) ** 0.8
        edge = -side * 0.0015 * (1 - tt)
        outline = np.vstack([np.column_stack([xs, edge]), np.column_stack([xs[::-1], back[::-1]])])
        z = bt * 0.55 * side
        blade = mk.slab(outline, bt, thickness_fn=None)
        blade.apply_translation((0, 0, z))
        # finger loop on the opposite side, joined to the pivot by a shank
        big = k == 1
        la, lb = (_u(rng, 0.022, 0.03), _u(rng, 0.012, 0.016)) if big else (_u(rng, 0.014, 0.018), _u(rng, 0.011, 0.014))
        cx, cy = -lh + la + 0.004, -side * (lb + 0.006)
        t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
        loop = np.column_stack([cx + la * np.cos(t), cy + lb * np.sin(t), np.full(40, z)])
        loop_mesh = mk.tube(loop, 0.0035, 0.0042, closed=True, sections=14)
        sh = np.linspace(0, 1, 10)
        shank = np.column_stack([-0.008 + (cx + la * 0.7 + 0.008) * sh, -side * (0.002 + (abs(cy) - lb * 0.7) * sh**1.5) , np.full(10, z)])
        shank_mesh = mk.tube(shank, 0.0045, 0.0035, sections=14)
        R = mk.rot_z(side * open_ang / 2)
        blades.append(Piece(mk.transformed(blade, R), steel))
        handles.append(Piece(mk.transformed(mk.concat([loop_mesh, shank_mesh]), R), col))
    pivot = [Piece(mk.concat([mk.cylinder(0.0042, (0, 0, -bt * 1.7), (0, 0, bt * 1.7), 20)]), metal(rng, "#c9ccd0"))]
    return ObjectModel("scissor", {"handles": handles, "pivot": pivot, "blades": blades},
                       {"length": L, "blade_length": bl, "opening_deg": float(np.degrees(open_ang))})


def build_screwdriver(rng: np.random.Generator) -> ObjectModel:
    hl = _u(rng, 0.08, 0.12)
    hr = _u(rng, 0.011, 0.017)
    sl = _u(rng, 0.07, 0.15)
    sr = _u(rng, 0.0022, 0.0038)
    tl = _u(rng, 0.009, 0.013)
    phillips = rng.random() < 0.5
    sec = 60
    th = np.linspace(0, 2 * np.pi, sec, endpoint=False)
    flutes = 1 - 0.09 * np.clip(np.cos(6 * th), 0, 1) ** 2
    prof = [[0, 0], [hr * 0.72, 0], [hr * 0.93, 0.004], [hr, hl * 0.2], [hr * 1.02, hl * 0.45], [hr * 0.94, hl * 0.75],
            [hr * 0.78, hl * 0.9], [hr * 0.55, hl * 0.97], [sr * 2.2, hl], [0, hl]]
    handle_mat = plastic(rng, ["#c0392b", "#f1c40f", "#1f4e99", "#111111", "#e67e22", "#27ae60"], 0.45, 40)
    handle = [Piece(mk.lathe(np.array(prof), sec, flutes), handle_mat)]
    if rng.random() < 0.5:  # rubber grip band
        band = mk.lathe(np.array([[hr * 0.98, hl * 0.25], [hr * 1.05, hl * 0.3], [hr * 1.06, hl * 0.62], [hr * 0.97, hl * 0.68]]), sec, flutes)
        handle.append(Piece(band, rubber(rng, ["#111111", "#333333", "#f1c40f"])))
    steel = metal(rng, "#c9ccd0")
    shaft = [Piece(mk.lathe(np.array([[0, hl - 0.01], [sr, hl - 0.01], [sr, hl + sl], [0, hl + sl]]), 20), steel)]
    z0 = hl + sl
    if phillips:
        ts = np.linspace(0, 1, 6)
        tp = [[0, z0 - 0.001]] + [[sr * (1 - 0.85 * s), z0 + tl * s] for s in ts] + [[0, z0 + tl]]
        grooves = 1 - 0.4 * np.clip(np.cos(4 * np.linspace(0, 2 * np.pi, 32, endpoint=False) + np.pi / 4), 0, 1) ** 6
        tip_mesh = mk.lathe(np.array(tp), 32, grooves)
    else:
        tp = [[0, z0 - 0.001], [sr, z0 - 0.001], [sr, z0 + tl * 0.9], [sr * 0.9, z0 + tl], [0, z0 + tl]]
        tip_mesh = mk.lathe(np.array(tp), 24)
        v = tip_mesh.vertices
        s = np.clip((v[:, 2] - z0) / tl, 0, 1)
        v[:, 0] *= 1 + 0.45 * s
        v[:, 1] *= 1 - 0.72 * s
        tip_mesh.vertices = v
    tip = [Piece(tip_mesh, metal(rng, "#8a8f96"))]
    R = mk.rot_y(np.pi / 2)  # axis z -> x
    parts = {"handle": handle, "shaft": shaft, "tip": tip}
    parts = {k: [Piece(mk.transformed(p.mesh, R), p.material) for p in v] for k, v in parts.items()}
    return ObjectModel("screwdriver", parts, {"handle_length": hl, "handle_radius": hr, "shaft_length": sl,
                                              "tip": "phillips" if phillips else "flat", "length": hl + sl + tl})


def _bowl(a: float, b: float, d: float, t: float, cx: float) -> trimesh.Trimesh:
    nr, nphi = 10, 36
    rho = np.linspace(0, 1, nr)
    phi = np.linspace(0, 2 * np.pi, nphi, endpoint=False)
    P, R = np.meshgrid(phi, rho)
    egg = 1 + 0.12 * np.cos(P)
    X = cx + a * R * np.cos(P)
    Y = b * R * np.sin(P) * egg
    Zi = -d * (1 - R**2)
    Zo = Zi - t
    vi = np.stack([X, Y, Zi], -1).reshape(-1, 3)
    vo = np.stack([X, Y, Zo], -1).reshape(-1, 3)
    v = np.vstack([vi, vo])
    faces = []
    off = nr * nphi
    for i in range(nr - 1):
        for j in range(nphi):
            a0, a1 = i * nphi + j, i * nphi + (j + 1) % nphi
            b0, b1 = a0 + nphi, a1 + nphi
            faces += [[a0, b0, b1], [a0, b1, a1], [off + a0, off + b1, off + b0], [off + a0, off + a1, off + b1]]
    i = nr - 1
    for j in range(nphi):
        a0, a1 = i * nphi + j, i * nphi + (j + 1) % nphi
        faces += [[a0, a1, off + a1], [a0, off + a1, off + a0]]
    return trimesh.Trimesh(v, np.array(faces), process=False)


def build_spoon(rng: np.random.Generator) -> ObjectModel:
    L = _u(rng, 0.15, 0.20)
    a = _u(rng, 0.022, 0.033)
    b = _u(rng, 0.015, 0.021)
    d = _u(rng, 0.008, 0.013)
    is_wood = rng.random() < 0.2
    t = 0.004 if is_wood else 0.0016
    mat = wood(rng) if is_wood else (metal(rng, "#c9ccd0") if rng.random() < 0.8 else plastic(rng, ["#f4f4f0", "#111111", "#c0392b"]))
    cx = L - a
    bowl = _bowl(a, b, d, t, cx)
    xe = cx - a * 0.9  # where the handle meets the bowl
    n = 40
    s = np.linspace(0, 1, n)  # 0 at the bowl, 1 at the handle end
    we = _u(rng, 0.006, 0.010)
    half_w = 0.0028 + (we - 0.0028) * np.clip((s - 0.25) / 0.6, 0, 1) ** 0.8
    half_w *= mk.rounded_ends(n, 1.0, 0.03, 0.45) ** 0.5
    half_w[s < 0.5] = np.maximum(half_w[s < 0.5], 0.0028)
    rise = _u(rng, 0.012, 0.025)
    x = xe - (xe + 0.002) * s
    z = rise * (1 - np.cos(np.pi * np.minimum(s / 0.45, 1.0))) / 2 - t * 0.5
    ht = (0.0045 if is_wood else 0.0022) / 2
    handle = mk.tube(np.column_stack([x, np.zeros(n), z]), half_w, np.full(n, ht), sections=16, power=4.0)
    return ObjectModel("spoon", {"handle": [Piece(handle, mat)], "bowl": [Piece(bowl, mat)]},
                       {"length": L, "bowl_length": 2 * a, "bowl_width": 2 * b, "bowl_depth": d})


def build_spraying_bottle(rng: np.random.Generator) -> ObjectModel:
    R = _u(rng, 0.035, 0.05)
    oval = _u(rng, 0.6, 1.0)
    Hb = _u(rng, 0.15, 0.22)
    rn = _u(rng, 0.013, 0.016)
    zs = np.linspace(0.006, Hb * 0.72, 8)
    prof = [[0, 0], [R * 0.93, 0], [R, 0.006]] + [[R * (1 - 0.04 * np.sin(np.pi * z / zs[-1])), z] for z in zs[1:]]
    sh = np.linspace(0, 1, 8)[1:]
    prof += [[rn + (R - rn) * np.cos(np.pi / 2 * s), Hb * 0.72 + (Hb * 0.28) * s] for s in sh]
    prof += [[rn, Hb + 0.012], [0, Hb + 0.012]]
    bottle = mk.lathe(np.array(prof), 48)
    bottle.vertices[:, 1] *= np.where(bottle.vertices[:, 2] < Hb * 0.9, oval, 1.0)
    bmat = plastic(rng, ["#3b82c4", "#2ecc71", "#f4f4f0", "#f1c40f", "#9b59b6", "#e74c3c", "#1abc9c"], 0.55, 50)
    hmat = plastic(rng, ["#f4f4f0", "#111111", "#1f4e99", "#c0392b", "#7f8c8d"], 0.3)
    collar = mk.lathe(np.array([[0, Hb], [rn + 0.004, Hb], [rn + 0.004, Hb + 0.02], [0, Hb + 0.02]]), 36)
    hh = _u(rng, 0.03, 0.045)
    fl = _u(rng, 0.03, 0.045)
    zb = Hb + 0.02
    # sprayer shroud: a rounded box lofted front to back, tall over the collar, its underside rising
    # toward the front so the trigger hangs beneath it
    m = 20
    s = np.linspace(0, 1, m)
    xs = -0.018 + (fl + 0.018) * s
    top = zb + hh * (1.0 - 0.12 * s**2)
    bot = zb + hh * 0.55 * np.clip((s - 0.35) / 0.65, 0, 1) ** 1.5
    cap_r = mk.rounded_ends(m, 1.0, 0.06, 0.7)
    shroud = mk.tube(np.column_stack([xs, np.zeros(m), (top + bot) / 2]), 0.0135 * (1 - 0.2 * s) * cap_r,
                     (top - bot) / 2 * cap_r, sections=24, power=3.0)
    body = [Piece(bottle, bmat), Piece(mk.concat([collar, shroud]), hmat)]
    nz = zb + hh * 0.75
    nl = _u(rng, 0.012, 0.018)
    nozzle_mesh = mk.concat([mk.cylinder(0.0055, (fl - 0.004, 0, nz), (fl + nl, 0, nz), 20),
                             mk.box((0.006, 0.013, 0.013), (fl + nl + 0.002, 0, nz))])
    nmat = plastic(rng, ["#111111", "#f4f4f0", "#c0392b", "#1f4e99"], 0.3)
    tl = _u(rng, 0.035, 0.05)
    ts = np.linspace(0, 1, 16)
    tx = fl * 0.72 + 0.006 * np.sin(np.pi * ts) - 0.004 * ts
    tz = zb + hh * 0.25 - tl * ts
    trig = mk.tube(np.column_stack([tx, np.zeros_like(ts), tz]), 0.004, 0.008 * mk.rounded_ends(16, 1, 0.1, 0.6), sections=14,
                   up=(0, 1, 0), power=3)
    trig_mat = hmat if rng.random() < 0.5 else plastic(rng, ["#f4f4f0", "#111111", "#e67e22", "#1f4e99"], 0.3)
    return ObjectModel("spraying bottle", {"nozzle": [Piece(nozzle_mesh, nmat)], "trigger": [Piece(trig, trig_mat)],
                                           "body": body},
                       {"radius": R, "bottle_height": Hb, "head_height": hh, "head_reach": fl, "trigger_length": tl})


def build_stapler(rng: np.random.Generator, closed: bool = False) -> ObjectModel:
    """A desk stapler: a base slab with a hinge post and an anvil, an arm above it with an open gap, the base
    sticking out in front. ``closed``: the arm resting on the base (gap 0-1.5 mm), as wide as the base
    (0.85-1.0 x), its nose from 4 mm short of the base's front to 4 mm beyond it, the arm a wedge in most
    (its thickness falling 0-45 % from the hinge to the nose), the base 15-30 % of the height (the closed
    mini / desk staplers the training family ``closed`` of :mod:`training` draws); the default output is
    unchanged by the option."""
    L = _u(rng, 0.13, 0.18)
    W = _u(rng, 0.034, 0.045)
    if not closed:
        bh = _u(rng, 0.007, 0.010)
        gap = _u(rng, 0.005, 0.008)
        at = _u(rng, 0.014, 0.02)  # arm thickness
        return _stapler(rng, L, W, bh, gap, at, arm_hw=0.4, front=(0.012, 0.02), rear_lift=0.002)
    gap = _u(rng, 0.0, 0.0015)
    at = _u(rng, 0.014, 0.024)
    share = _u(rng, 0.15, 0.30)  # base height / total height
    bh = float(np.clip(share / (1 - share) * (gap + 1.18 * at), 0.004, 0.014))
    arm_w = _u(rng, 0.85, 1.0)
    slope = _u(rng, 0.0, 0.45) if rng.random() < 0.75 else 0.0
    model = _stapler(rng, L, W, bh, gap, at, arm_hw=arm_w / 2, front=(-0.004, 0.004), rear_lift=0.0, slope=slope)
    model.params.update(base_height=bh, gap=gap, arm_width=arm_w, arm_slope=slope)
    return model


def _stapler(rng: np.random.Generator, L: float, W: float, bh: float, gap: float, at: float, arm_hw: float,
             front: tuple[float, float], rear_lift: float, slope: float = 0.0) -> ObjectModel:
    bmat = plastic(rng, ["#111111", "#3a3a3a", "#7f8c8d"], 0.3)
    amat = plastic(rng, ["#c0392b", "#1f4e99", "#7f8c8d", "#27ae60", "#e8e8e8", "#111111", "#e67e22"], 0.45, 40)
    base_outline = np.vstack([mk.ellipse_pts(W / 2, W / 2, 24, L - W / 2, 0)[np.r_[18:24, 0:7]],
                              mk.ellipse_pts(W / 2, W / 2, 24, W / 2, 0)[6:19]])
    base = mk.slab(base_outline, bh, z0=0.0)
    post_h = bh + gap + at * 0.9
    post = mk.tube(np.array([[0.006, 0, bh - 0.001], [0.006, 0, post_h]]), 0.012, W * 0.36, sections=20, up=(0, 1, 0), power=3)
    anvil = mk.box((0.024, W * 0.4, 0.0012), (L - 0.022, 0, bh + 0.0006))
    base_p = [Piece(mk.concat([base, post]), bmat), Piece(anvil, metal(rng))]
    n = 36
    s = np.linspace(0, 1, n)
    front = _u(rng, *front)  # the base sticks out in front of the arm (< 0: the arm's nose beyond it)
    x = 0.002 + (L - front - 0.002) * s
    nose = np.clip((s - 0.8) / 0.2, 0, 1)
    nose = nose * nose * (3 - 2 * nose)
    bottom = bh + gap * (1 - 0.75 * nose) + rear_lift * (1 - s) ** 2
    top = bh + gap + at * (1.0 + 0.18 * np.sin(np.pi * s)) - 0.002 * nose
    if slope:  # a wedge: the arm thins toward the nose
        top = bh + gap + at * (1.0 + 0.18 * np.sin(np.pi * s)) * (1.0 - slope * s) - 0.002 * nose
    zc, hz = (top + bottom) / 2, (top - bottom) / 2 * mk.rounded_ends(n, 1, 0.04, 0.6)
    hw = W * arm_hw * (1 - 0.1 * s**3) * mk.rounded_ends(n, 1, 0.03, 0.75)
    arm = mk.tube(np.column_stack([x, np.zeros(n), zc]), hw, hz, sections=24, power=3.2)
    arm_p = [Piece(arm, amat)]
    if rng.random() < 0.6:  # metal top plate
        strip = mk.box((L * 0.45, W * 0.45, 0.0012), (L * 0.5, 0, float(np.interp(L * 0.5, x, zc + hz)) + 0.0002))
        arm_p.append(Piece(strip, metal(rng, "#9ea3aa")))
    return ObjectModel("stapler", {"base": base_p, "upper arm": arm_p},
                       {"length": L, "width": W, "height": float((zc + hz).max())})


def build_toothbrush(rng: np.random.Generator) -> ObjectModel:
    L = _u(rng, 0.16, 0.19)
    w = _u(rng, 0.0055, 0.008)
    t = _u(rng, 0.0035, 0.005)
    hlen = _u(rng, 0.022, 0.03)
    xh = L - hlen
    n = 40
    s = np.linspace(0, 1, n)
    x = xh * s
    wprof = w * (1 - 0.45 * np.exp(-(((s - 0.88) / 0.12) ** 2))) * mk.rounded_ends(n, 1, 0.04, 0.5)
    wprof[s > 0.5] = np.maximum(wprof[s > 0.5], w * 0.5)
    z = 0.003 * np.sin(np.pi * s) + 0.002 * s**2
    col = plastic(rng, ["#1f4e99", "#27ae60", "#c0392b", "#f4f4f0", "#8e44ad", "#f1c40f", "#1abc9c"], 0.5, 40)
    handle = [Piece(mk.tube(np.column_stack([x, np.zeros(n), z]), wprof, t * mk.rounded_ends(n, 1, 0.04, 0.5), sections=20, power=2.5), col)]
    if rng.random() < 0.6:
        gs = slice(int(n * 0.1), int(n * 0.55))
        grip = mk.tube(np.column_stack([x[gs], np.zeros(n)[gs], z[gs]]), wprof[gs] * 1.06, t * 1.1 * mk.rounded_ends(len(x[gs]), 1, 0.1, 0.3),
                       sections=20, power=2.5)
        handle.append(Piece(grip, rubber(rng, ["#f4f4f0", "#a7d8f0", "#111111", "#f5b7b1"])))
    hw = _u(rng, 0.0055, 0.0065)
    m = 12
    hs = np.linspace(0, 1, m)
    hp = np.column_stack([xh - 0.003 + (hlen + 0.003) * hs, np.zeros(m), np.full(m, z[-1] + 0.0005)])
    plate = mk.tube(hp, hw * mk.rounded_ends(m, 1, 0.18, 0.4), np.full(m, 0.0025), sections=18, power=2.5)
    bh = _u(rng, 0.009, 0.012)
    tufts_a, tufts_b = [], []
    for i, xi in enumerate(np.linspace(xh + 0.002, L - 0.003, 8)):
        for j, yj in enumerate((-0.0032, 0.0, 0.0032)):
            c = mk.cylinder(0.0011, (xi, yj, z[-1] + 0.002), (xi, yj, z[-1] + 0.002 + bh * (0.9 + 0.1 * (j == 1))), 8)
            (tufts_a if (i + j) % 3 else tufts_b).append(c)
    bmat = Material("bristle", (0.95, 0.95, 0.95), 0.1, 5.0, 900.0)
    bmat2 = Material("bristle", _jitter(rng, _hex(["#3b82c4", "#e74c3c", "#2ecc71", "#f4f4f0"][rng.integers(4)])), 0.1, 5.0, 900.0)
    head = [Piece(plate, col), Piece(mk.concat(tufts_a), bmat), Piece(mk.concat(tufts_b), bmat2)]
    return ObjectModel("toothbrush", {"handle": handle, "brush head": head}, {"length": L, "head_length": hlen, "bristle_height": bh})


def build_bottle(rng: np.random.Generator) -> ObjectModel:
    R = _u(rng, 0.03, 0.045)
    H = _u(rng, 0.16, 0.26)
    rn = _u(rng, 0.011, 0.016)
    nl = _u(rng, 0.015, 0.035)
    sh = _u(rng, 0.03, 0.065)
    ch = _u(rng, 0.015, 0.025)
    Hb = H - nl - ch
    waist = _u(rng, 0.0, 0.08)
    zs = np.linspace(0.008, Hb - sh, 10)
    prof = [[0, 0], [R * 0.9, 0], [R, 0.008]] + [[R * (1 - waist * np.sin(np.pi * (z / zs[-1]))), z] for z in zs[1:]]
    ss = np.linspace(0, 1, 9)[1:]
    prof += [[rn + (R - rn) * (1 - s**1.8) ** 0.6, Hb - sh + sh * s] for s in ss]
    prof += [[0, Hb]]
    bmat = plastic(rng, ["#7fb3d5", "#2ecc71", "#f4f4f0", "#8b5a2b", "#1abc9c", "#d35400", "#5d6d7e"], 0.7, 70)
    body = [Piece(mk.lathe(np.array(prof), 48), bmat)]
    if rng.random() < 0.75:
        z0, z1 = Hb * _u(rng, 0.15, 0.3), Hb * _u(rng, 0.5, 0.65)
        lz = np.linspace(z0, z1, 6)
        rr = np.interp(lz, [p[1] for p in prof], [p[0] for p in prof]) + 0.0006
        label = mk.lathe(np.column_stack([rr, lz]), 48)
        body.append(Piece(label, Material("label", _jitter(rng, _hex(["#f4f4f0", "#f1c40f", "#c0392b", "#1f4e99", "#111111"][rng.integers(5)])), 0.15, 10, 1000)))
    neck_prof = [[0, Hb - 0.003], [rn, Hb - 0.003], [rn, Hb + nl * 0.55], [rn * 1.18, Hb + nl * 0.6], [rn * 1.18, Hb + nl * 0.72],
                 [rn, Hb + nl * 0.76], [rn, Hb + nl], [0, Hb + nl]]
    neck = [Piece(mk.lathe(np.array(neck_prof), 36), bmat)]
    rc = rn * 1.12 + 0.0015
    sec = 72
    knurl = 1 + 0.035 * np.cos(np.linspace(0, 2 * np.pi, sec, endpoint=False) * 36)
    cap_prof = [[0, Hb + nl * 0.75], [rc, Hb + nl * 0.75], [rc, H - 0.0015], [rc * 0.94, H], [0, H]]
    cmat = plastic(rng, ["#f4f4f0", "#1f4e99", "#c0392b", "#111111", "#27ae60", "#f1c40f"], 0.35)
    cap = [Piece(mk.lathe(np.array(cap_prof), sec, knurl), cmat)]
    return ObjectModel("bottle", {"cap": cap, "neck": neck, "body": body},
                       {"height": H, "radius": R, "neck_radius": rn, "neck_length": nl, "cap_height": ch})


BUILDERS: dict[str, Callable[[np.random.Generator], ObjectModel]] = {
    "bottle": build_bottle,
    "hammer": build_hammer,
    "knife": build_knife,
    "mug": build_mug,
    "pan": build_pan,
    "plier": build_plier,
    "scissor": build_scissor,
    "screwdriver": build_screwdriver,
    "spoon": build_spoon,
    "spraying bottle": build_spraying_bottle,
    "stapler": build_stapler,
    "toothbrush": build_toothbrush,
}


def build_model(object_class: str, rng: np.random.Generator, **variant: Any) -> ObjectModel:
    """Build one instance of ``object_class``; parts in catalog order, params rounded for meta.json.
    ``variant``: keyword options of the class's builder (e.g. ``closed=True`` for :func:`build_stapler`)."""
    model = BUILDERS[object_class](rng, **variant)
    order = CLASS_PARTS[object_class]
    model.parts = {p: model.parts[p] for p in order}
    model.params = {k: (round(float(v), 4) if not isinstance(v, str) else v) for k, v in model.params.items()}
    return model
