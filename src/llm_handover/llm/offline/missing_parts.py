"""Offline solver for ``missing_parts`` queries: assign unlabelled clusters to the parts no mask covers,
from their spatial layout (position along the object's dominant axis relative to the labelled parts,
height above the table, size). The general part knowledge is in :mod:`.part_refinement`."""

from __future__ import annotations

from typing import Any

from llm_handover.llm.offline.part_refinement import GRIP, NONE_COST, Layout, assign
from llm_handover.llm.reasoner import OfflineContext, register_offline_solver

SPLIT_MARGIN = 0.05  # minimum cost advantage of one piece labelling over its reverse to cut a mask
SPLIT_GAIN = -0.1  # minimum advantage of the pieces' fit over the whole mask's fit to its own label
WHOLE_OBJECT_SHARE = 0.9  # a cluster holding this share of the object is the whole visible object
#: length / width below which an object is compact (a mug), not a tool: a mug is at most about twice as
#: tall as wide (1.5 took a generated 11.3 x 7.2 cm mug lying on its handle for a tool: its handle merged)
COMPACT_ELONGATION = 2.0


def _merge_descriptions(ds: list[dict]) -> dict:
    """Approximate description of the union of described point sets (for the layout cues)."""
    w = [max(float(d.get("fraction_of_object", 0.0)), 1e-9) for d in ds]
    tot = sum(w)
    avg = lambda key: sum(float(d.get(key, 0.0)) * x for d, x in zip(ds, w)) / tot
    out = {"name": "whole", "fraction_of_object": min(1.0, tot), "axial_center": avg("axial_center"),
           "axial_min": min(float(d.get("axial_min", 0.0)) for d in ds),
           "axial_max": max(float(d.get("axial_max", 1.0)) for d in ds),
           "center": [sum(float(d["center"][i]) * x for d, x in zip(ds, w)) / tot for i in range(3)],
           "width": max(float(d.get("width", 0.0)) for d in ds),
           "thickness": max(float(d.get("thickness", 0.0) or 0.0) for d in ds)}
    if all("height_max" in d for d in ds):
        out["height_max"] = max(float(d["height_max"]) for d in ds)
        out["height_center"] = avg("height_center")
    return out


def solve_dict(q: dict[str, Any]) -> dict[str, Any]:
    clusters = list(q["clusters"])
    missing = list(q["missing_parts"])
    known = list(q.get("labelled_parts", []))
    layout = Layout(q["object"], q.get("table"), q["part_names"], known)
    own = q.get("split_of")
    if own:  # one piece keeps the mask's own label: try each, the other piece takes a missing part or nothing
        others = [m for m in missing if m != own]
        best = None
        results: list[tuple[float, list[str]]] = []
        for flip in ([layout.flip] if layout.anchored else [False, True]):
            for keep in range(len(clusters)):
                rest = [c for k, c in enumerate(clusters) if k != keep]
                lab_rest = iter(assign(layout, rest, others, allow_none=True, flips=[flip]) if others else [""] * len(rest))
                labels_k = [own if k == keep else next(lab_rest) for k in range(len(clusters))]
                total = sum(layout.cost(lab, c, flip) if lab else NONE_COST for lab, c in zip(labels_k, clusters))
                results.append((total, labels_k))
                if best is None or total < best[0] - 1e-9:
                    best = (total, labels_k)
        labels = best[1]
        # cut only when the pieces fit their labels clearly better than the whole mask fits its own label
        whole = _merge_descriptions(clusters)
        flips = [layout.flip] if layout.anchored else [False, True]
        whole_cost = min(layout.cost(own, whole, f) for f in flips)
        piece_cost = best[0] / len(clusters)
        if whole_cost - piece_cost < SPLIT_GAIN:
            return {"assignments": [{"cluster": labels.index(own), "part": own}],
                    "reasoning": f"the whole mask already fits {own!r} (layout cost {whole_cost:.2f}) about as well as the "
                                 f"pieces fit {labels} ({piece_cost:.2f} each): no reason to cut it"}
        # if the mask's own label fits the other piece about as well, the layout cannot tell which piece is
        # which and cutting would be a coin flip: the mask stays whole
        keep_best = labels.index(own)
        rival = min((t for t, lab in results if lab.index(own) != keep_best), default=None)
        if rival is not None and rival - best[0] < SPLIT_MARGIN:
            return {"assignments": [{"cluster": keep_best, "part": own}],
                    "reasoning": f"either piece could be the {own!r} (layout costs {best[0]:.2f} vs {rival:.2f}): the "
                                 f"layout cannot tell the pieces apart, so the mask stays whole"}
    elif (len(clusters) == 1 and not known and len(missing) >= 2
          and float(clusters[0].get("fraction_of_object", 0.0)) >= WHOLE_OBJECT_SHARE):
        # the whole visible object is one piece and nothing is labelled: it holds the parts that cannot be
        # told apart in it (merged label), except a grip of a compact object (a mug's handle), which sticks
        # out sideways and would be seen as its own piece: not seen, it is hidden behind the object
        compact = layout.elongation < COMPACT_ELONGATION
        held = [m for m in missing if not (compact and m in GRIP)]
        hidden = [m for m in missing if m not in held]
        label = "+".join(held)
        why = (f"the whole visible object is one piece with no part labelled; it holds {held} (merged: its extent and "
               f"center cannot tell them apart)")
        if hidden:
            why += (f"; {hidden} of a compact object would stick out sideways as a separate piece and none does, so it "
                    "is hidden from the camera (not claimed)")
        return {"assignments": [{"cluster": 0, "part": label}] if label else [], "reasoning": why}
    else:
        labels = assign(layout, clusters, missing, allow_none=True)
    assignments = [{"cluster": k, "part": lab} for k, lab in enumerate(labels) if lab]
    names = ", ".join(p["name"] for p in known) or "none"
    bits = [f"cluster {k} (axial {c.get('axial_center')}, {c.get('fraction_of_object')} of the points) -> "
            f"{lab or 'no missing part'}" for k, (c, lab) in enumerate(zip(clusters, labels))]
    return {"assignments": assignments,
            "reasoning": f"layout along the object relative to the labelled parts ({names}): " + "; ".join(bits)}


@register_offline_solver("missing_parts")
def solve(query: Any, ctx: OfflineContext) -> Any:
    from llm_handover.llm.queries.missing_parts import MissingPartsAnswer

    return MissingPartsAnswer(**solve_dict(query.input.model_dump(mode="json")))
