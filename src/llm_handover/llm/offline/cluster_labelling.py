"""Offline solver for ``cluster_labelling`` queries: each significant unlabelled cluster either belongs to
a labelled part (it sits where that part belongs, within its span, touching it and continuing its
cross-section: the mask is extended) or is a new part (named after the unused part name whose expected
place it occupies, else a generic name). The general part knowledge is in :mod:`.part_refinement`."""

from __future__ import annotations

from typing import Any

import numpy as np

from llm_handover.llm.offline.part_refinement import SMALL, TENTATIVE_PRIOR, Layout, words
from llm_handover.llm.reasoner import OfflineContext, register_offline_solver


def _continuation(cluster: dict, part: dict) -> float:
    """How well the cluster continues ``part`` (0 = perfectly, 1 = not at all): its extent across the
    part's axis and its thickness against the part's (both on a log scale), and how far off the part's
    axis it sits."""
    axis = np.asarray(part["axis"], float)
    # the cluster's extent across the part's axis, from its own length/width and the angle between the axes
    cos = abs(float(np.dot(np.asarray(cluster.get("axis", axis), float), axis)))
    sin = np.sqrt(max(0.0, 1.0 - cos * cos))
    across = float(np.hypot(float(cluster.get("length", 0.0)) * sin, float(cluster.get("width", 0.0)) * cos))
    ratio = max(across, 1e-6) / max(float(part.get("width", 0.0)), 1e-6)
    width_term = min(1.0, abs(np.log(ratio)) / np.log(2.0))  # 0 at equal widths, 1 at a factor of 2
    tc, tp = float(cluster.get("thickness") or 0.0), float(part.get("thickness") or 0.0)
    if tc > 0 and tp > 0:  # the cross-section has two sides: a thin neck continues a flat handle
        width_term = 0.5 * (width_term + min(1.0, abs(np.log(tc / tp)) / np.log(2.0)))
    off = np.asarray(cluster["center"], float) - np.asarray(part["center"], float)
    dist = np.linalg.norm(off)
    if dist < 1e-9:
        return width_term
    lateral = np.linalg.norm(off - (off @ axis) * axis) / dist  # 0 when the cluster sits on the part's axis
    return 0.5 * width_term + 0.5 * float(lateral)


def _axial_gap(cluster: dict, part: dict) -> float:
    """Distance (in object-axis fractions) from the cluster's center to the part's axial span."""
    t = float(cluster.get("axial_center", 0.5))
    lo, hi = float(part.get("axial_min", t)), float(part.get("axial_max", t))
    return max(lo - t, t - hi, 0.0)


def options_for(cluster: dict, known: list[dict], candidates: list[str], layout: Layout) -> list[tuple[float, str, str, str]]:
    """(cost, decision, part, why) for every way of labelling ``cluster``, best first.

    Extending part P costs: how badly P's label fits the cluster's place on the object (layout), how far
    the cluster lies from P's span along the object's axis, whether it touches P, and (when it touches)
    how badly it continues P's cross-section. A new part costs the layout misfit of its name plus a small
    preference for extending what is already there.
    """
    touches = {t["part"] for t in cluster.get("touches", [])}
    options: list[tuple[float, str, str, str]] = []
    for p in known:
        name = p["name"]
        lay = layout.cost(name, cluster, whole=False)
        gap = min(1.0, 4.0 * _axial_gap(cluster, p))
        touch = name in touches
        cont = _continuation(cluster, p) if touch else 1.0
        # extending P must not stretch it beyond where a part of its kind can reach along the object
        lo = min(float(p.get("axial_min", 0.0)), float(cluster.get("axial_min", 0.0)))
        hi = max(float(p.get("axial_max", 1.0)), float(cluster.get("axial_max", 1.0)))
        over = min(1.0, 2.0 * layout.span_excess(name, lo, hi, d=cluster))
        if set(words(name)) and set(words(name)) <= SMALL:  # a small part cannot grow to a large share
            grown = float(p.get("fraction_of_object", 0.0)) + float(cluster.get("fraction_of_object", 0.0))
            over = min(1.0, over + 2.0 * max(0.0, grown - 0.3))
        cost = 0.5 * lay + 0.25 * gap + 0.25 * (0.0 if touch else 1.0) + 0.15 * cont + 0.4 * over
        why = (f"belongs to {name!r}: layout misfit {lay:.2f}, axial gap {gap:.2f}, "
               f"{'touches it' if touch else 'does not touch it'}, continuation mismatch {cont:.2f}, "
               f"over-extension {over:.2f}")
        options.append((cost, "existing", name, why))
    prior = cluster.get("segmenter_label") or ""
    for n in candidates:
        lay = layout.cost(n, cluster) - (TENTATIVE_PRIOR if n == prior else 0.0)
        why = f"is a new part {n!r}: it sits where a {n!r} belongs (layout misfit {lay:.2f})"
        options.append((lay + 0.05, "new", n, why))
    options.sort(key=lambda o: o[0])
    return options


def solve_dict(query: dict[str, Any]) -> dict[str, Any]:
    """Label the clusters most-confident first; a labelled cluster joins its part (the part's span and
    share grow, and clusters touching it now touch that part), so chains of clusters are followed."""
    known = [dict(p) for p in query.get("labelled_parts", [])]
    layout = Layout(query["object"], query.get("table"), query["part_names"], known)
    candidates = list(query.get("new_part_candidates", []))
    clusters = [dict(c, touches=list(c.get("touches", []))) for c in query["clusters"]]
    todo = list(range(len(clusters)))
    labels: dict[int, dict] = {}
    bits: dict[int, str] = {}
    used_new: set[str] = set()
    while todo:
        best = None
        for k in todo:
            opts = [o for o in options_for(clusters[k], known, candidates, layout)
                    if not (o[1] == "new" and o[2] in used_new)]
            if opts and (best is None or opts[0][0] < best[1][0][0]):
                best = (k, opts)
        if best is None:
            k = todo[0]
            n = 1
            names = {p["name"] for p in known} | used_new
            while f"part {n}" in names:
                n += 1
            best = (k, [(1.0, "new", f"part {n}", "nothing to relate it to: a new part")])
        k, opts = best
        todo.remove(k)
        cost, decision, name, why = opts[0]
        c = clusters[k]
        labels[k] = {"cluster": k, "decision": decision, "part": name}
        runner = f"; next best {opts[1][2]!r} ({opts[1][1]}, cost {opts[1][0]:.2f})" if len(opts) > 1 else ""
        bits[k] = (f"cluster {k} (axial {c.get('axial_center')}, {c.get('fraction_of_object')} of the points) "
                   f"{why} (cost {cost:.2f}){runner}")
        if decision == "new":
            used_new.add(name)
            known.append(dict(c, name=name))
        else:
            p = next(p for p in known if p["name"] == name)
            p["axial_min"] = min(float(p.get("axial_min", 1.0)), float(c.get("axial_min", 1.0)))
            p["axial_max"] = max(float(p.get("axial_max", 0.0)), float(c.get("axial_max", 0.0)))
            p["fraction_of_object"] = min(1.0, float(p.get("fraction_of_object", 0.0)) + float(c.get("fraction_of_object", 0.0)))
        for j in c.get("touches_clusters", []):  # neighbours of this cluster now touch its part
            if j in todo and name not in {t["part"] for t in clusters[j]["touches"]}:
                clusters[j]["touches"].append({"part": name, "distance": 0.0})
    order = sorted(labels)
    return {"labels": [labels[k] for k in order], "reasoning": "; ".join(bits[k] for k in order)}


@register_offline_solver("cluster_labelling")
def solve(query: Any, ctx: OfflineContext) -> Any:
    from llm_handover.llm.queries.cluster_labelling import ClusterLabellingAnswer

    return ClusterLabellingAnswer(**solve_dict(query.input.model_dump(mode="json")))
