"""Where a part the camera did not see probably is: the part's layout on its object (class knowledge)
kept only where the depth image does not contradict it.

A mug's handle behind its body leaves no pixel to segment, yet the person needs it: the grasp must keep
clear of it and the handover must turn it toward them. What is known without seeing it: a handle sticks
out radially from the body's wall over most of its height, and it is hidden -- so it lies where the view
has no free space. :func:`hypothesize_hidden_part` turns that into points:

1. the body's cylinder from the perceived body points and the container's up axis: its centre line (a
   circle fitted in the plane across the axis, :func:`~llm_handover.core.geometry.robust_circle`), radius and axial extent (down to the
   table for a standing container);
2. the part's template (:class:`RadialAppendage`) at each azimuth around the axis;
3. free-space carving: a template point is contradicted when the camera sees something farther away
   along the ray through it (the ray passed through empty space there) or when it is below the table;
   azimuths with at most ``max_contradicted`` of their points contradicted are consistent;
4. the largest run of consistent azimuths is the hypothesis: its middle azimuth gives the part's most
   likely points (where the handover presents it), the union over the run the region a grasp keeps
   clear of. A run wider than ``max_sector_deg`` says too little and gives no hypothesis.

A part that is in view but merged into a neighbour has a second kind of layout, :class:`UnderAnchor`
(a spray bottle's trigger under its nozzle): placed from a perceived anchor part without carving, and
only kept clear of, not presented (``HiddenPart.present``).

This is a geometric prior, not perception: the result is reported as a hypothesis
(``PipelineResult.hidden_part``) and the evaluation still counts the part as not segmented.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from llm_handover.core.geometry import observed_depth_at, plane_basis, robust_circle
from llm_handover.core.types import CameraIntrinsics, TablePlane
from llm_handover.errors import InputError


@dataclass(frozen=True)
class RadialAppendage:
    """A part that sticks out radially from a cylindrical body's wall (a mug's handle), in units of the
    body: ``protrusion_m`` beyond the wall, over ``axial_fraction`` of the body's height measured from its
    bottom, ``half_width_m`` to either side of its mid-plane. Typical mugs: the YCB and ContactDB mugs'
    handles reach 31-36 mm beyond walls of radius 35-36 mm, the synthetic mugs' 24 mm beyond 45 mm, over
    20-90 % of the height, 15 mm wide."""

    body_parts: tuple[str, ...]
    present: bool = True  # the handover turns the placed part to the person
    protrusion_m: float = 0.03
    axial_fraction: tuple[float, float] = (0.2, 0.9)
    half_width_m: float = 0.0075
    n_radial: int = 4
    n_axial: int = 8
    n_across: int = 3

    def template(self, radius_m: float, height_m: float) -> np.ndarray:
        """(N, 3) template points as (radial distance, height above the bottom, across) for the body's
        radius and height."""
        r = np.linspace(radius_m, radius_m + self.protrusion_m, self.n_radial)
        t = np.linspace(self.axial_fraction[0] * height_m, self.axial_fraction[1] * height_m, self.n_axial)
        s = np.linspace(-self.half_width_m, self.half_width_m, self.n_across)
        R, T, S = np.meshgrid(r, t, s, indexing="ij")
        return np.column_stack([R.ravel(), T.ravel(), S.ravel()])


@dataclass(frozen=True)
class UnderAnchor:
    """A part that hangs below another, toward the object's bottom, between the anchor and the object's
    axis (a spray bottle's trigger under its nozzle): ``axial_m`` along the long axis from the anchor's
    centre (negative: toward the bottom), from ``inward_m`` nearer the axis out to the anchor, and
    ``half_width_m`` to either side. A trigger is often visible but merged into the body (it hangs
    inside the sprayer head's profile), so the view is not carved: this region is only kept clear of
    (``present=False``), the handover does not turn it to the person."""

    anchor: str
    axial_m: tuple[float, float] = (-0.065, -0.005)
    inward_m: float = 0.045
    half_width_m: float = 0.015
    present: bool = False
    n_axial: int = 7
    n_radial: int = 4
    n_across: int = 3


#: (class, part) -> the part's layout on its object; only parts whose place follows from the body
HIDDEN_PART_LAYOUTS: dict[tuple[str, str], RadialAppendage | UnderAnchor] = {
    ("mug", "handle"): RadialAppendage(body_parts=("body", "rim")),
    ("spraying bottle", "trigger"): UnderAnchor(anchor="nozzle"),
}


@dataclass(frozen=True)
class HiddenPartConfig:
    n_azimuths: int = 72
    free_space_margin_m: float = 0.01  # the observed depth must exceed a point's by this to contradict it
    below_table_m: float = 0.005  # template points this far below the table are contradicted
    max_contradicted: float = 0.1  # share of a template's points that may be contradicted
    max_sector_deg: float = 200.0  # a wider consistent run says too little
    region_step_deg: float = 10.0  # azimuth step of the region (union over the run)
    min_body_points: int = 60
    radius_range_m: tuple[float, float] = (0.015, 0.15)


@dataclass(frozen=True)
class HiddenPart:
    """A hypothesis for a part the camera did not see (camera frame, metres)."""

    name: str
    points_cam: np.ndarray  # the template at the most likely azimuth
    region_cam: np.ndarray  # the union of the templates over the consistent azimuths
    direction_cam: np.ndarray  # unit radial direction of the most likely azimuth
    axis_cam: np.ndarray  # the body's axis (unit)
    center_line_cam: np.ndarray  # a point on the body's axis: its bottom (under an anchor: the anchor's level)
    radius_m: float  # the body's fitted radius
    height_m: float  # the body's height (0 when not measured)
    sector_deg: float  # width of the consistent run of azimuths (0: not carved)
    n_consistent: int
    reason: str
    present: bool = True  # whether the handover should turn it to the person

    def to_dict(self) -> dict[str, Any]:
        def r(v: np.ndarray) -> list[float]:
            return [round(float(x), 4) for x in v]

        return {"name": self.name, "direction_cam": r(self.direction_cam), "axis_cam": r(self.axis_cam),
                "center_cam": r(self.points_cam.mean(axis=0)), "radius_m": round(self.radius_m, 4),
                "height_m": round(self.height_m, 4), "sector_deg": round(self.sector_deg, 1),
                "n_region_points": len(self.region_cam), "presented": self.present, "reason": self.reason}


def free_space_contradicted(points_cam: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                            margin_m: float) -> np.ndarray:
    """(N,) True where the camera sees a surface more than ``margin_m`` behind the point along its pixel's
    ray (so the ray passed through the point's place). Points outside the image, behind the camera or on
    invalid depth are not contradicted."""
    P = np.asarray(points_cam, float).reshape(-1, 3)
    seen, _, _ = observed_depth_at(P, depth_m, intrinsics)
    return (seen > 0) & (seen > P[:, 2] + margin_m)


def _largest_circular_run(ok: np.ndarray) -> tuple[int, int] | None:
    """(start, length) of the longest run of True in a circular boolean array; None when all False."""
    n = len(ok)
    if not ok.any():
        return None
    if ok.all():
        return 0, n
    start0 = int(np.flatnonzero(~ok)[0]) + 1  # begin just after a False so no run wraps
    best, cur_s, cur_l = (0, 0), 0, 0
    for k in range(n):
        i = (start0 + k) % n
        if ok[i]:
            if cur_l == 0:
                cur_s = i
            cur_l += 1
            if cur_l > best[1]:
                best = (cur_s, cur_l)
        else:
            cur_l = 0
    return best


def body_points(part_points_cam: Mapping[str, np.ndarray], body_parts: Sequence[str]) -> np.ndarray:
    """The perceived points of the parts that make up the body (merged labels like "body+rim" count)."""
    chunks = [np.asarray(p, float).reshape(-1, 3) for name, p in part_points_cam.items()
              if any(b in name.split("+") for b in body_parts) and len(p)]
    return np.vstack(chunks) if chunks else np.zeros((0, 3))


def hypothesize_hidden_part(
    object_name: str,
    part: str,
    part_points_cam: Mapping[str, np.ndarray],
    axis_cam: np.ndarray | None,
    depth_m: np.ndarray,
    intrinsics: CameraIntrinsics,
    table: TablePlane | None = None,
    config: HiddenPartConfig | None = None,
) -> tuple[HiddenPart | None, str]:
    """A hypothesis for ``part`` of ``object_name`` that was not perceived (see the module docstring):
    ``(HiddenPart, reason)``, or ``(None, why not)`` when the class has no layout for the part, the body,
    its axis (``axis_cam``, needed by a :class:`RadialAppendage`) or the anchor is missing, or the view
    does not narrow the part's place down."""
    cfg = config or HiddenPartConfig()
    layout = HIDDEN_PART_LAYOUTS.get((object_name, part))
    if layout is None:
        return None, f"no layout known for the {object_name}'s {part}"
    if isinstance(layout, UnderAnchor):
        return _under_anchor(object_name, part, layout, part_points_cam, cfg)
    return _radial_appendage(object_name, part, layout, part_points_cam, axis_cam, depth_m, intrinsics, table, cfg)


def needs_body_axis(object_name: str, part: str) -> bool:
    """Whether the hidden ``part``'s layout is placed around the body's axis (pass ``axis_cam`` then)."""
    return isinstance(HIDDEN_PART_LAYOUTS.get((object_name, part)), RadialAppendage)


def _radial_appendage(object_name: str, part: str, layout: RadialAppendage, part_points_cam: Mapping[str, np.ndarray],
                      axis_cam: np.ndarray | None, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                      table: TablePlane | None, cfg: HiddenPartConfig) -> tuple[HiddenPart | None, str]:
    """:class:`RadialAppendage`: the body's cylinder, the template at every azimuth carved against the
    view, the largest consistent run (steps 1-4 of the module docstring)."""
    if axis_cam is None or not np.all(np.isfinite(axis_cam)) or np.linalg.norm(axis_cam) < 1e-9:
        return None, f"the {object_name}'s axis was not perceived"
    a = np.asarray(axis_cam, float) / np.linalg.norm(axis_cam)
    B = body_points(part_points_cam, layout.body_parts)
    if len(B) < cfg.min_body_points:
        return None, f"too few body points ({len(B)}) to place the {part}"
    e1, e2 = plane_basis(a)
    c2, radius, _ = robust_circle(np.column_stack([B @ e1, B @ e2]))
    if not cfg.radius_range_m[0] <= radius <= cfg.radius_range_m[1]:
        return None, f"the body's fitted radius {radius * 1000:.0f} mm is implausible"
    t = B @ a
    t0, t1 = float(np.min(t)), float(np.max(t))
    base = c2[0] * e1 + c2[1] * e2  # the centre line's point at t = 0
    if table is not None:
        n = np.asarray(table.normal, float)
        along = float(n @ a)
        if abs(along) >= np.cos(np.radians(30.0)):  # standing (or upside down): the bottom is at the table
            t_table = -float(table.signed_distance(base[None])[0]) / along
            if along > 0:
                t0 = min(t0, t_table)
            else:
                t1 = max(t1, t_table)
    height = t1 - t0
    if height <= 0.01:
        return None, f"the body's height {height * 1000:.0f} mm is implausible"
    bottom = base + t0 * a
    tmpl = layout.template(radius, height)  # (radial, along, across)

    def at(phi: float) -> np.ndarray:
        u = np.cos(phi) * e1 + np.sin(phi) * e2
        w = np.cross(a, u)
        return bottom + tmpl[:, :1] * u + tmpl[:, 1:2] * a + tmpl[:, 2:3] * w

    phis = np.arange(cfg.n_azimuths) * (2 * np.pi / cfg.n_azimuths)
    frac = np.empty(len(phis))
    for k, phi in enumerate(phis):
        X = at(phi)
        bad = free_space_contradicted(X, depth_m, intrinsics, cfg.free_space_margin_m)
        if table is not None:
            bad |= table.signed_distance(X) < -cfg.below_table_m
        frac[k] = bad.mean()
    ok = frac <= cfg.max_contradicted
    run = _largest_circular_run(ok)
    step_deg = 360.0 / cfg.n_azimuths
    if run is None:
        return None, f"every place around the body contradicts the view (least {frac.min():.0%} contradicted)"
    start, length = run
    sector = length * step_deg
    if sector > cfg.max_sector_deg:
        return None, f"the view leaves {sector:.0f} deg around the body open for the {part}; too wide to place it"
    mid = phis[start] + 0.5 * (length - 1) * (2 * np.pi / cfg.n_azimuths)
    pts = at(mid)
    n_region = max(1, int(np.ceil(sector / cfg.region_step_deg)) + 1)
    span = (length - 1) * (2 * np.pi / cfg.n_azimuths)
    region = np.vstack([at(phis[start] + s) for s in np.linspace(0.0, span, n_region)])
    u = np.cos(mid) * e1 + np.sin(mid) * e2
    reason = (f"the {part} was not seen: the {object_name}'s {part} sticks out of its body (radius "
              f"{radius * 1000:.0f} mm, height {height * 1000:.0f} mm), and only a {sector:.0f} deg sector around "
              f"the body is hidden from the camera; placed in its middle")
    return HiddenPart(part, pts, region, u, a, bottom, float(radius), float(height), float(sector),
                      int(length), reason), reason


def _under_anchor(object_name: str, part: str, layout: UnderAnchor, part_points_cam: Mapping[str, np.ndarray],
                  cfg: HiddenPartConfig) -> tuple[HiddenPart | None, str]:
    """:class:`UnderAnchor`: the object's long axis (principal axis of all perceived points, signed
    toward the anchor), its centre line across it (:func:`~llm_handover.core.geometry.robust_circle` on the points that are not the
    anchor), then the template below the anchor's centre, between it and the axis."""
    from llm_handover.core.geometry import pca_axes

    A = np.asarray(part_points_cam.get(layout.anchor, np.zeros((0, 3))), float).reshape(-1, 3)
    rest = [np.asarray(p, float).reshape(-1, 3) for n, p in part_points_cam.items() if n != layout.anchor and len(p)]
    if len(A) < 10 or not rest:
        return None, f"the {object_name}'s {layout.anchor} was not perceived, so the {part} cannot be placed under it"
    B = np.vstack(rest)
    if len(B) < cfg.min_body_points:
        return None, f"too few body points ({len(B)}) to place the {part}"
    R, _ = pca_axes(np.vstack([A, B]))
    a = R[:, 0] / np.linalg.norm(R[:, 0])
    if float((A.mean(axis=0) - B.mean(axis=0)) @ a) < 0:
        a = -a  # toward the anchor (the top)
    e1, e2 = plane_basis(a)
    c2, radius, _ = robust_circle(np.column_stack([B @ e1, B @ e2]))
    base = c2[0] * e1 + c2[1] * e2
    n = A.mean(axis=0)
    t_n = float((n - base) @ a)
    radial = (n - base) - t_n * a
    rho = float(np.linalg.norm(radial))
    if rho < 1e-3:
        return None, f"the {layout.anchor} lies on the {object_name}'s axis; the {part}'s side is unknown"
    u = radial / rho
    w = np.cross(a, u)
    t = np.linspace(t_n + layout.axial_m[0], t_n + layout.axial_m[1], layout.n_axial)
    r = np.linspace(max(0.0, rho - layout.inward_m), rho, layout.n_radial)
    sw = np.linspace(-layout.half_width_m, layout.half_width_m, layout.n_across)
    T, Rr, S = np.meshgrid(t, r, sw, indexing="ij")
    pts = base + T.reshape(-1, 1) * a + Rr.reshape(-1, 1) * u + S.reshape(-1, 1) * w
    reason = (f"the {part} was not segmented: a {object_name}'s {part} hangs under its {layout.anchor}, toward the "
              f"bottom, so the region {-layout.axial_m[1] * 1000:.0f}-{-layout.axial_m[0] * 1000:.0f} mm below the "
              f"{layout.anchor}'s centre is kept clear (not turned to the person: its place is a guess)")
    return HiddenPart(part, pts, pts, u, a, base + t_n * a, float(radius), 0.0, 0.0, 0, reason,
                      present=layout.present), reason
