"""Step 2: detect missing parts — subtract every labelled point from the object cloud, DBSCAN the rest,
and match clusters to the parts no mask covers.

* no cluster -> the missing parts stay unidentified (reported);
* one cluster, one missing part -> assigned by geometry;
* one cluster, several missing parts, not separable by a finer DBSCAN -> merged label ("shaft+tip");
* one missing part and a single significant cluster among noise -> assigned by geometry;
* anything else -> the reasoner assigns clusters to parts from their spatial layout.
"""

from __future__ import annotations

import numpy as np

from llm_handover.llm import GRIP, expected_axial
from llm_handover.part_reasoning.cloud import ObjectCloud, WorkingPart
from llm_handover.part_reasoning.consult import Consultant
from llm_handover.part_reasoning.refine import missing_names, reclaim_bands
from llm_handover.part_reasoning.report import ReasoningStep

MAX_CLUSTERS_ASKED = 6
#: a single unlabelled cluster holding this share of the object is the whole visible object
WHOLE_OBJECT_SHARE = 0.9
#: a labelled mask is cut in two where its cross-section profile changes when the two-segment fit explains
#: this share of the profile's variance and the segments' cross-sections differ by this factor
MIN_SPLIT_GAIN = 0.4
MIN_SPLIT_CONTRAST = 1.4


def describe_cluster(cloud: ObjectCloud, idx: np.ndarray, cid: str, parts: list[WorkingPart]) -> dict:
    d = cloud.describe(idx, cid)
    d["id"] = cid
    touches = []
    for p in parts:
        dist = cloud.min_distance(idx, cloud.indices(p.mask))  # inf for a depthless mask
        if dist <= cloud.cfg.adjacency_m:
            touches.append({"part": p.name, "distance": round(dist, 4)})
    d["touches"] = touches
    hint = cloud.hint_name(idx)
    if hint:
        d["segmenter_label"] = hint
    return d


#: cut a single unlabelled piece where its cross-section changes before asking about it
SPLIT_ONE_PIECE = True


def detect_missing(cloud: ObjectCloud, parts: list[WorkingPart], part_names: list[str], object_name: str,
                   consult: Consultant, report: list[ReasoningStep]) -> tuple[list[WorkingPart], list[str]]:
    """Returns the parts (with new masks for found parts) and the names that stay unidentified."""
    missing = missing_names(parts, part_names)
    if not missing:
        return parts, []
    clusters = reclaim_bands(cloud, parts, cloud.clusters(cloud.remainder(parts)), report, "missing")
    if not clusters:
        return split_merged(cloud, parts, part_names, object_name, missing, consult, report)
    sig = max(1, int(np.ceil(cloud.cfg.significant_fraction * cloud.n)))
    significant = [c for c in clusters if len(c) >= sig]

    def add(idx: np.ndarray, label: str, why: str, decided_by: str = "geometry") -> None:
        parts.append(WorkingPart(label, cloud.mask_from_indices(idx), 1.0, "reasoning:missing"))
        report.append(ReasoningStep("missing", label, f"added mask {label!r} from an unlabelled cluster of {len(idx)} points",
                                    why, decided_by))

    hidden_note = False
    if len(clusters) == 1 or (len(significant) == 1 and len(missing) == 1):
        c = significant[0] if significant else clusters[0]
        if len(missing) == 1:
            add(c, missing[0], f"the only {'significant ' if len(clusters) > 1 else ''}unlabelled cluster "
                               f"({len(c) / cloud.n:.0%} of the object) and the only missing part")
            return parts, []
        subs = [s for s in cloud.clusters(c, eps_m=cloud.cfg.dbscan_eps_m * cloud.cfg.split_eps_factor)
                if len(s) >= sig]
        whole = len(missing) == len(part_names) and len(c) >= WHOLE_OBJECT_SHARE * cloud.n
        # only for parts that follow each other along the dominant axis (a stapler's base runs under its
        # arm along the whole length: cutting it across would give each piece some of both)
        along = all(expected_axial(n, bool(set(part_names) & GRIP)) is not None for n in part_names)
        cut = profile_split(cloud, c) if whole and along and len(subs) < 2 and SPLIT_ONE_PIECE else None
        if cut is not None and min(len(cut[0]), len(cut[1])) >= sig:
            # the whole object is one piece that does not separate by distance, but its cross-section changes
            # sharply (a knife's handle and blade, a screwdriver's handle and shaft seen as one): its two sides
            # are asked about as two clusters; either may still be judged to hold no missing part (then those
            # stay unidentified)
            clusters, hidden_note = [cut[0], cut[1]], True
            report.append(ReasoningStep(
                "missing", "+".join(missing), "cut the one unlabelled piece in two where its cross-section changes",
                f"{len(cut[0])} and {len(cut[1])} points, a factor {cut[2]:.1f} between their cross-sections"))
        elif whole and len(subs) < len(missing):
            # nothing is labelled and the one cluster is the whole object: merging every part into one label
            # ("body+handle+rim") would also claim a part the camera cannot see (a mug's handle behind its
            # body). The reasoner says which part(s) the visible piece holds from its layout; the others stay
            # unidentified (hidden from the camera)
            hidden_note = True
        elif len(subs) < len(missing):
            label = "+".join(missing)
            add(c, label, f"one cluster ({len(c) / cloud.n:.0%} of the object) for {len(missing)} missing parts; it does "
                          "not separate at a finer DBSCAN, so its extent and center cannot tell the parts apart")
            return parts, []
        else:
            clusters = subs
    # the reasoner assigns clusters to parts from the layout
    asked = clusters[:MAX_CLUSTERS_ASKED]
    descs = [describe_cluster(cloud, c, f"c{k}", parts) for k, c in enumerate(asked)]
    known = cloud.describe_parts(parts)
    answer, call_id = consult.ask("missing_parts", {
        "object_name": object_name, "part_names": list(part_names), "missing_parts": missing,
        "clusters": descs, "labelled_parts": known,
        "object": cloud.describe_object(), "table": cloud.describe_table(),
    })
    found: set[str] = set()
    by_id = {f"c{k}": c for k, c in enumerate(asked)}
    for a in answer["assignments"]:
        if not a["part"]:
            continue
        add(by_id[a["cluster"]], a["part"], f"{len(asked)} clusters for missing {missing}: {answer['reason']}", call_id)
        found.update(a["part"].split("+"))
    unidentified = [m for m in missing if m not in found]
    for name in unidentified:
        why = f"no cluster was assigned to it: {answer['reason']}"
        if hidden_note:
            held = "+".join(n for n in part_names if n in found) or "no part"
            why = (f"the visible object is one piece, judged to hold {held!r}; {name!r} is not seen in it and is likely "
                   f"hidden from the camera (e.g. behind the rest of the object), so it is not claimed: {answer['reason']}")
        report.append(ReasoningStep("missing", name, "left unidentified", why, call_id))
    return parts, unidentified


# ------------------------------------------------------------------------------------------------ merged masks
def profile_split(cloud: ObjectCloud, idx: np.ndarray, min_share: float = 0.08) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Split a point set in two across its dominant axis where its cross-section changes most.

    The points are binned along the axis; each bin's cross-section is its spread along the other two
    principal axes. The best single change point of that profile (two-segment piecewise-constant fit) is
    accepted when it explains most of the profile's variance and the two cross-sections differ by a
    clear factor. Returns (near side, far side, contrast) or None.
    """
    pts = cloud.points[idx]
    if len(pts) < 60:
        return None
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd((pts - c)[:: max(1, len(pts) // 3000)], full_matrices=False)
    local = (pts - c) @ vt.T
    t = local[:, 0]
    nb = int(np.clip(len(pts) // 40, 6, 40))
    edges = np.linspace(t.min(), t.max() + 1e-9, nb + 1)
    b = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, nb - 1)
    feat = np.zeros((nb, 2))
    cnt = np.bincount(b, minlength=nb).astype(float)
    for k in range(nb):
        m = b == k
        if m.sum() >= 3:
            feat[k] = local[m, 1].std(), local[m, 2].std()
    ok = cnt >= 3
    if ok.sum() < 6:
        return None
    # relative (log) spreads first: a change by a factor counts the same for a wide and a thin
    # cross-section; absolute spreads when that finds nothing (e.g. a gently varying thickness)
    best = _best_change(np.log(np.maximum(feat[ok], 1e-4)), cnt[ok], min_share, log_space=True)
    if best is None:
        best = _best_change(feat[ok], cnt[ok], min_share, log_space=False)
    if best is None:
        return None
    pos = np.flatnonzero(ok)
    cut = edges[pos[best[1]]]
    return idx[t < cut], idx[t >= cut], best[2]


def _best_change(f: np.ndarray, w: np.ndarray, min_share: float, log_space: bool) -> tuple[float, int, float] | None:
    """Best single change point of the profile ``f`` (bins x features, weights ``w``): (gain, k, contrast)
    when it passes MIN_SPLIT_GAIN and MIN_SPLIT_CONTRAST, else None."""
    total = float((w[:, None] * (f - np.average(f, axis=0, weights=w)) ** 2).sum())
    if total <= 1e-12:
        return None
    best = None
    cum = np.cumsum(w)
    for k in range(2, len(f) - 1):
        if cum[k - 1] < min_share * cum[-1] or cum[-1] - cum[k - 1] < min_share * cum[-1]:
            continue
        left, right = f[:k], f[k:]
        ml, mr = np.average(left, axis=0, weights=w[:k]), np.average(right, axis=0, weights=w[k:])
        sse = float((w[:k, None] * (left - ml) ** 2).sum() + (w[k:, None] * (right - mr) ** 2).sum())
        lm, rm = np.median(left, axis=0), np.median(right, axis=0)  # medians: robust to tapered ends
        if log_space:
            contrast = float(np.exp(np.max(np.abs(lm - rm))))
        else:
            contrast = float(np.max(np.maximum(lm, rm) / np.maximum(np.minimum(lm, rm), 1e-6)))
        gain = 1.0 - sse / total
        if best is None or gain > best[0]:
            best = (gain, k, contrast)
    if best is None or best[0] < MIN_SPLIT_GAIN or best[2] < MIN_SPLIT_CONTRAST:
        return None
    return best


def split_merged(cloud: ObjectCloud, parts: list[WorkingPart], part_names: list[str], object_name: str,
                 missing: list[str], consult: Consultant, report: list[ReasoningStep]) -> tuple[list[WorkingPart], list[str]]:
    """No cluster is left for the missing parts: maybe the segmenter merged one of them into a labelled
    mask. The labelled mask whose cross-section changes most sharply along its axis is cut there, and the
    reasoner says which piece is the mask's own part and which a missing one (from their layout)."""
    sig = max(1, int(np.ceil(cloud.cfg.significant_fraction * cloud.n)))
    best = None
    min_pts = max(2 * sig, int(np.ceil(cloud.cfg.split_min_fraction * cloud.n)))
    for p in parts:
        idx = cloud.indices(p.mask)
        if len(idx) < min_pts:
            continue
        cut = profile_split(cloud, idx)
        if cut is not None and min(len(cut[0]), len(cut[1])) >= sig and (best is None or cut[2] > best[1][2]):
            best = (p, cut)
    if best is None:
        for name in missing:
            report.append(ReasoningStep("missing", name, "left unidentified",
                                        "no unlabelled cluster is left on the object after subtracting the labelled "
                                        "parts, and no labelled mask covering most of the object has a cross-section change to split at"))
        return parts, missing
    p, (near, far, contrast) = best
    pieces = [near, far]
    others = [q for q in parts if q is not p]
    descs = [describe_cluster(cloud, c, f"s{k}", others) for k, c in enumerate(pieces)]
    candidates = list(dict.fromkeys([*p.names, *missing]))
    answer, call_id = consult.ask("missing_parts", {
        "object_name": object_name, "part_names": list(part_names), "missing_parts": candidates,
        "clusters": descs, "labelled_parts": cloud.describe_parts(others), "split_of": p.name,
        "object": cloud.describe_object(), "table": cloud.describe_table(),
    })
    labels = {a["cluster"]: a["part"] for a in answer["assignments"]}
    got = [labels.get(f"s{k}", "") for k in range(2)]
    if not any(g and g != p.name for g in got):  # no missing part in it: the mask stays whole
        for name in missing:
            report.append(ReasoningStep("missing", name, "left unidentified",
                                        f"no cluster is left, and cutting {p.name!r} where its cross-section changes "
                                        f"did not yield it: {answer['reason']}", call_id))
        return parts, missing
    got = [g or p.name for g in got]  # an unclaimed piece stays with the mask's own label
    new_parts = []
    for lab in dict.fromkeys(got):
        idx = np.concatenate([c for c, g in zip(pieces, got) if g == lab])
        new_parts.append(WorkingPart(lab, cloud.mask_from_indices(idx), p.score, "reasoning:split"))
    parts = others + new_parts
    found = {n for q in new_parts for n in q.names}
    report.append(ReasoningStep(
        "missing", "/".join(q.name for q in new_parts),
        f"split mask {p.name!r} into " + " and ".join(f"{q.name!r} ({int(q.mask.sum())} px)" for q in new_parts),
        f"no unlabelled cluster is left for {missing}; {p.name!r} changes cross-section by a factor {contrast:.1f} "
        f"along its axis, so the segmenter likely merged two parts there: {answer['reason']}", call_id))
    unidentified = [m for m in missing if m not in found]
    for name in unidentified:
        report.append(ReasoningStep("missing", name, "left unidentified",
                                    "no cluster is left and the split did not yield it", call_id))
    return parts, unidentified
