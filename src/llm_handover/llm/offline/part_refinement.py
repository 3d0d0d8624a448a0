"""Offline solver for ``part_refinement`` queries, and the general part knowledge the three part-reasoning
solvers share (``missing_parts`` and ``cluster_labelling`` import it from here).

The knowledge is stated in general terms about how hand tools and containers are built, never per
object instance or per benchmark case:

* a *grip* part (handle, handles, grip) is at one end of a tool's dominant axis; with no connector
  between it and a compact working end (a toothbrush's handle and brush head, a spoon's handle and
  bowl, a hammer's handle and head) the grip runs up to that end: a thin neck is the grip's, not the
  head's;
* a *connector* (shaft, neck, pivot, stem, shank) joins the grip end to the working end, and is thin:
  narrower than the object's widest section (a screwdriver's shaft beside its handle, a bottle's neck);
* a *working end* (tip, head, blade(s), jaws, bowl, brush head, cap, nozzle, bit) is at the far end of
  the dominant axis from the grip; a *tip* is the very end, the far end of a shaft from the handle; a
  head, bowl, brush head, cap or nozzle is a compact end piece, blades and jaws run along much of the
  length;
* a *body* or *base* is the bulk of the object: a body is opposite the handle when there is one (a pan's
  body), the bottom end when there is none (a bottle's body); a base is the lowest part, under the others
  along the object's whole length;
* a *top* part (rim, cap, nozzle, lid, upper arm) is the highest when the object stands on the table (not
  when an elongated object lies on its side: a lying bottle's cap is no higher than its body);
* a *region* part lies on another part's surface and may overlap it (a rim is a region of a body,
  bristles of a brush head); two distinct rigid parts never overlap (a handle never overlaps a cooking
  surface or a blade);
* an *actuator hung under a head* (a trigger) is below the top of a standing object: the highest point
  set of a standing spray bottle is its head, not its trigger;
* small parts (tip, pivot, trigger, cap, nozzle, rim) hold a small share of the object, bulk parts a
  large one; a two-armed tool's handles are about half of it; a blade is flat: far thinner than wide.

The layout cost of giving a label to a point set combines these cues from the geometry the query
carries: position along the object's dominant axis (``axial_center`` in [0, 1]), height above the
table, share of the object's points and horizontal distance from the object's center.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from llm_handover.llm.reasoner import OfflineContext, register_offline_solver

GRIP = frozenset({"handle", "handles", "grip"})
CONNECTOR = frozenset({"shaft", "neck", "pivot", "stem", "shank", "ferrule"})
WORKING_END = frozenset({"tip", "head", "blade", "blades", "jaws", "bowl", "brush head", "cap", "nozzle", "bit",
                         "bristles"})
BULK = frozenset({"body", "base"})
TOP = frozenset({"rim", "cap", "nozzle", "lid", "upper arm"})
BOTTOM = frozenset({"base"})
UNDER_TOP = frozenset({"trigger"})  # hangs under the object's head: never its top when it stands
SMALL = frozenset({"tip", "pivot", "trigger", "cap", "nozzle", "rim", "bit"})
FLAT = frozenset({"blade", "blades"})  # much thinner than wide
LONG_WORKING = frozenset({"blade", "blades", "jaws"})  # working parts that make up much of the length
#: region part -> the parts whose surface it belongs to (may overlap them)
REGION_OF = {"rim": frozenset({"body"}), "lip": frozenset({"body"}), "bristles": frozenset({"brush head"})}

NONE_COST = 0.55  # cost of leaving a point set without a label (the assignment's "no part" option)
#: a base segmenter's tentative name for a point set is weak evidence: it lowers that label's cost by this
TENTATIVE_PRIOR = 0.08


def words(label: str) -> tuple[str, ...]:
    return tuple(n for n in label.split("+") if n)


def may_overlap(a: str, b: str) -> bool:
    """True when one label is a region of the other, or they share a part (a merged label)."""
    wa, wb = set(words(a)), set(words(b))
    if wa & wb:
        return True
    return any(x in REGION_OF and wb & REGION_OF[x] for x in wa) or any(
        y in REGION_OF and wa & REGION_OF[y] for y in wb)


#: Where along the dominant axis (0 = grip end, 1 = working end) a part's center lies (whole part) and
#: where any piece of it may lie (fragment), by role.
_AXIAL = {
    "tip": ((0.93, 1.0), (0.85, 1.0)),
    "grip": ((0.05, 0.35), (0.0, 0.55)),
    "long grip": ((0.05, 0.35), (0.0, 0.85)),  # a thin neck before a compact working end is the grip's
    "connector": ((0.25, 0.8), (0.2, 0.9)),  # inside the object, between the grip end and the working end
    "working": ((0.8, 0.97), (0.7, 1.0)),  # a compact working end: head, bowl, brush head, cap, nozzle
    "blade": ((0.55, 0.85), (0.35, 1.0)),  # a long working part: blade(s), jaws
    "body+grip": ((0.55, 0.85), (0.35, 1.0)),
    "body": ((0.15, 0.45), (0.0, 0.75)),
}


def axial_role(word: str, has_grip: bool, long_grip: bool = False) -> str | None:
    if word in ("tip", "bit"):
        return "tip"
    if word in GRIP:
        return "long grip" if long_grip else "grip"
    if word in CONNECTOR:
        return "connector"
    if word in LONG_WORKING:
        return "blade"
    if word in WORKING_END:
        return "working"
    if word == "body":  # a body is opposite the handle, or the bottom end when there is none
        return "body+grip" if has_grip else "body"
    return None  # e.g. a base spans the object's length under the other parts


def expected_axial(label: str, has_grip: bool, whole: bool = True, long_grip: bool = False) -> tuple[float, float] | None:
    """Interval along the dominant axis (0 = grip end) where the label's center (``whole``) or any piece
    of it lies; a merged label spans its members' intervals; None when the label has no place on the axis.
    ``long_grip``: a fragment of the grip may run up to a compact working end (no connector between them;
    a whole grip's centre stays where a grip's is)."""
    ivs = [_AXIAL[r][0 if whole else 1] for r in (axial_role(w, has_grip, long_grip and not whole) for w in words(label)) if r]
    if not ivs:
        return None
    return min(lo for lo, _ in ivs), max(hi for _, hi in ivs)


def _interval_distance(s: float, iv: tuple[float, float]) -> float:
    return max(iv[0] - s, s - iv[1], 0.0)


class Layout:
    """Scores how well a label fits a described point set, given the object and its labelled parts."""

    def __init__(self, object_geometry: dict, table: dict | None, part_names: Iterable[str],
                 anchors: list[dict]):
        self.obj = object_geometry
        self.table = table
        names = set(part_names) | {w for a in anchors for w in words(a.get("name", a.get("label", "")))}
        self.has_grip = bool(names & GRIP)
        #: no connector between the grip and a compact working end: the grip runs up to that end
        self.long_grip = bool(self.has_grip and names & WORKING_END
                              and not names & (CONNECTOR | LONG_WORKING))
        width = max(float(object_geometry.get("width", 0.0)), 1e-6)
        self.elongation = float(object_geometry.get("length", 0.0)) / width
        # along-axis cues count fully on elongated objects (tools), little on compact ones (a mug)
        self.axial_weight = float(np.clip((self.elongation - 1.2) / 0.8, 0.25, 1.0))
        self.anchors = anchors
        #: an elongated object lying on the table (a bottle on its side): "top" parts are not the highest
        self.lying_elongated = bool(table and table.get("object_pose") == "lying" and self.elongation >= 1.6)
        #: True when a labelled part with a known place along the axis fixes the orientation
        self.anchored = any(expected_axial(a.get("name", a.get("label", "")), self.has_grip) is not None for a in anchors)
        self.flip = self._orientation()

    # --- orientation of the axis: which end is the grip end
    def _orientation(self) -> bool:
        costs = []
        for flip in (False, True):
            c = 0.0
            for a in self.anchors:
                e = expected_axial(a.get("name", a.get("label", "")), self.has_grip)
                if e is not None:
                    c += _interval_distance(self._s(a, flip), e)
            costs.append(c)
        if abs(costs[0] - costs[1]) > 1e-9:
            return costs[1] < costs[0]
        # no anchor decides it: the grip end of a tool is usually the thicker, the more massive end
        return False

    @staticmethod
    def _s(d: dict, flip: bool) -> float:
        t = float(d.get("axial_center", 0.5))
        return 1.0 - t if flip else t

    def _height_rank(self, d: dict, key: str) -> float | None:
        if self.table is None or "height_min" not in self.obj or key not in d:
            return None
        lo, hi = float(self.obj["height_min"]), float(self.obj["height_max"])
        if hi - lo < 1e-6:
            return None
        return float(np.clip((float(d[key]) - lo) / (hi - lo), 0.0, 1.0))

    def _radial(self, d: dict) -> float:
        c, o = np.asarray(d["center"], float), np.asarray(self.obj["center"], float)
        v = c - o
        if self.table is not None:
            up = np.asarray(self.table["normal"], float)
            v = v - (v @ up) * up
        half = 0.5 * float(np.max(np.asarray(self.obj["bounds_max"]) - np.asarray(self.obj["bounds_min"])))
        return float(np.clip(np.linalg.norm(v) / max(half, 1e-6), 0.0, 1.0))

    def grip_reaches(self, d: dict | None) -> bool:
        """Whether a grip may reach up to the working end for the point set ``d``: only with no connector
        before a compact working end (``long_grip``), and only for a set as thin as a grip (a spoon's bowl
        beside its handle is not the handle's): at most 1.25x the widest labelled grip, or half the
        object's width when no grip is labelled."""
        if not self.long_grip or d is None or not d.get("width"):
            return False
        grips = [float(a.get("width") or 0.0) for a in self.anchors
                 if set(words(a.get("name", a.get("label", "")))) & GRIP and a.get("width")]
        limit = 1.25 * max(grips) if grips else 0.5 * float(self.obj.get("width", 0.0) or 0.0)
        return float(d["width"]) <= limit

    def span_excess(self, label: str, t_min: float, t_max: float, flip: bool | None = None,
                    d: dict | None = None) -> float:
        """How far an axial span [t_min, t_max] (object-axis fractions) reaches outside where any piece of
        ``label`` may lie (0 when inside or when the label has no place on the axis); ``d``: the point set
        that would extend the label (see :meth:`grip_reaches`)."""
        flip = self.flip if flip is None else flip
        iv = expected_axial(label, self.has_grip, whole=False, long_grip=self.grip_reaches(d))
        if iv is None:
            return 0.0
        lo, hi = (1.0 - t_max, 1.0 - t_min) if flip else (t_min, t_max)
        return max(iv[0] - lo, 0.0) + max(hi - iv[1], 0.0)

    def cost(self, label: str, d: dict, flip: bool | None = None, whole: bool = True) -> float:
        """Mismatch in [0, ~1] between ``label`` and the point set ``d``; lower is a better fit.
        ``whole``: ``d`` is a whole part (size cues apply), not a fragment of one."""
        flip = self.flip if flip is None else flip
        ws = set(words(label))
        total, weight = 0.0, 0.0
        e = expected_axial(label, self.has_grip, whole, long_grip=not whole and self.grip_reaches(d))
        if e is not None:
            total += self.axial_weight * min(1.0, 2.0 * _interval_distance(self._s(d, flip), e))
            weight += self.axial_weight
        frac = float(d.get("fraction_of_object", 0.0))
        if not whole:
            pass
        elif "handles" in ws:  # a two-armed tool's handles (pliers, scissors) are about half of it
            total += 0.5 * (1.0 - min(1.0, frac / 0.4))
            weight += 0.5
        elif ws & BULK:
            total += 0.5 * (1.0 - min(1.0, frac / 0.35))
            weight += 0.5
        elif ws and ws <= SMALL:  # a small part: a third of the object is already implausible
            total += 0.5 * min(1.0, frac / 0.3) + (1.0 if frac > 0.35 else 0.0)
            weight += 0.5
        elif ws and ws <= CONNECTOR:  # a connector joins two parts: never the bulk of the object
            total += 0.5 * min(1.0, max(0.0, frac - 0.25) / 0.25)
            weight += 0.5
            # ... and thin: a set about as wide as the object is not one (a penalty only, so a thin set's
            # other cues keep their weight)
            obj_w = float(self.obj.get("width", 0.0) or 0.0)
            wide = float(np.clip((float(d["width"]) / obj_w - 0.5) / 0.3, 0.0, 1.0)) if d.get("width") and obj_w > 0 else 0.0
            if wide > 0:
                total += 0.5 * wide
                weight += 0.5
        if ws & FLAT and d.get("width") and d.get("thickness") is not None:
            flatness = float(d["thickness"]) / max(float(d["width"]), 1e-6)
            total += 0.6 * min(1.0, flatness / 0.5)
            weight += 0.6
        if ws & TOP and not self.lying_elongated:  # a lying bottle's cap is no higher than its body
            r = self._height_rank(d, "height_max")
            if r is not None:
                total += 0.7 * (1.0 - r)
                weight += 0.7
        if ws & UNDER_TOP and not ws & TOP and not self.lying_elongated:
            r = self._height_rank(d, "height_max")
            if r is not None:  # reaching the very top (the last tenth of the height) does not fit
                total += 0.7 * float(np.clip((r - 0.9) / 0.1, 0.0, 1.0))
                weight += 0.7
        if ws & BOTTOM:
            r = self._height_rank(d, "height_center")
            if r is not None:
                total += 0.7 * r
                weight += 0.7
        if ws & GRIP and self.axial_weight < 1.0:
            w = 0.7 * (1.0 - self.axial_weight)
            total += w * (1.0 - self._radial(d))  # a mug's handle sticks out sideways
            weight += w
        if weight == 0.0:
            return NONE_COST  # nothing known about this label: neither fits nor contradicts
        return total / weight


def assign(layout: Layout, items: list[dict], labels: list[str], allow_none: bool = True,
           flips: list[bool] | None = None) -> list[str]:
    """Labels for ``items`` (each label at most once, "" = none) minimising the total layout cost; both
    axis orientations are tried when no anchor fixes it (or the given ``flips``)."""
    from scipy.optimize import linear_sum_assignment

    if not items:
        return []
    if flips is None:
        flips = [layout.flip] if layout.anchored else [False, True]
    best: tuple[float, list[str]] | None = None
    for flip in flips:
        n, m = len(items), len(labels)
        big = 1e3
        C = np.full((n, m + n), big)
        for i, d in enumerate(items):
            prior = d.get("segmenter_label") or ""
            for j, lab in enumerate(labels):
                C[i, j] = layout.cost(lab, d, flip) - (TENTATIVE_PRIOR if prior and lab == prior else 0.0)
            if allow_none:
                C[i, m + i] = NONE_COST
        rows, cols = linear_sum_assignment(C)
        total = float(C[rows, cols].sum())
        out = [""] * n
        for r, c in zip(rows, cols):
            out[r] = labels[c] if c < m and C[r, c] < big else ""
        if best is None or total < best[0] - 1e-9:
            best = (total, out)
    return best[1]


# ------------------------------------------------------------------------------------------------ solver
def solve_dict(q: dict[str, Any]) -> dict[str, Any]:
    """Answer a ``part_refinement`` input (question "overlap" or "duplicate"), as plain dicts."""
    masks = list(q["masks"])
    others = list(q.get("parts", []))
    missing = list(q.get("missing_parts", []))
    if q["question"] == "overlap":
        c, o = masks[0], masks[1]
        if may_overlap(c["label"], o["label"]):
            return {"contradiction": False, "labels": [c["label"], o["label"]],
                    "reasoning": f"{c['label']!r} and {o['label']!r} may overlap: one is a region of the other "
                                 "or they share a part"}
        frac = float(q.get("overlap_fraction") or 0.0)
        layout = Layout(q["object"], q.get("table"), q["part_names"], others + [o])
        cands = [c["label"], o["label"], *[m for m in missing if m not in (c["label"], o["label"])]]
        costs = {lab: layout.cost(lab, c) for lab in cands}
        # a mask lying mostly inside another part is more likely that part unless its own label fits better
        costs[o["label"]] -= 0.3 * max(0.0, frac - 0.5)
        best = min(cands, key=lambda lab: (costs[lab], cands.index(lab)))
        return {"contradiction": True, "labels": [best, o["label"]],
                "reasoning": (f"distinct rigid parts {c['label']!r} and {o['label']!r} cannot overlap; from its place "
                              f"along the object (axial {c.get('axial_center')}) and size "
                              f"({c.get('fraction_of_object')} of the points) the contested mask is more likely {best!r}")}
    # duplicate: one mask keeps the label, the others take a missing part (or nothing); when no labelled
    # part fixes which end of the object is which, both orientations are tried
    layout = Layout(q["object"], q.get("table"), q["part_names"], others)
    flips = [layout.flip] if layout.anchored else [False, True]
    label = masks[0]["label"]
    best_total, best_labels = float("inf"), [label] * len(masks)
    for flip in flips:
        for keep in range(len(masks)):
            rest = [m for k, m in enumerate(masks) if k != keep]
            lab_rest = iter(assign(layout, rest, missing, allow_none=True, flips=[flip]) if missing else [""] * len(rest))
            labels = [label if k == keep else next(lab_rest) for k in range(len(masks))]
            total = layout.cost(label, masks[keep], flip) + sum(
                (layout.cost(lab, m, flip) if lab else NONE_COST)
                for k, (lab, m) in enumerate(zip(labels, masks)) if k != keep)
            if total < best_total - 1e-9:
                best_total, best_labels = total, labels
    desc = ", ".join(f"{m['id']} -> {lab or 'none'}" for m, lab in zip(masks, best_labels))
    return {"contradiction": True, "labels": best_labels,
            "reasoning": f"one part cannot be in {len(masks)} separate places; by the layout along the object: {desc}"}


@register_offline_solver("part_refinement")
def solve(query: Any, ctx: OfflineContext) -> Any:
    from llm_handover.llm.queries.part_refinement import PartRefinementAnswer

    return PartRefinementAnswer(**solve_dict(query.input.model_dump(mode="json")))
