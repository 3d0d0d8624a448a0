"""Where a two-armed tool's arms begin: the handles of pliers, scissors, tongs or a nutcracker.

Such a tool is one piece from its working end (jaws, blades) to its pivot, and two arms from there to the
grip end. A segmenter that splits by appearance puts the metal shanks between the pivot and the grips
with the jaws (same material), so a grasp "on the jaws" next to the pivot closes on the person's handles.
The geometry says where the arms begin: seen from above, every cross-section of the object across its
dominant axis is one connected run of points up to the fork, and two runs with the table between them
beyond it. :func:`extend_arms` walks from the grip end toward the working end while the cross-sections are
split and gives the human part every point beyond the fork that another part had taken.

The cue needs the arms apart (they diverge toward their ends in every pliers and scissors at rest); a
tool whose arms touch all along shows no fork and is returned unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from llm_handover.core.geometry import plane_basis

#: names of a two-armed tool's grip (the human part this applies to)
ARMS_PARTS = frozenset({"handles"})
#: slice thickness along the dominant axis, metres
SLICE_M = 0.003
#: a gap across the axis at least this wide separates two arms, metres
MIN_GAP_M = 0.004
#: points a slice needs to be judged (fewer: unknown, the run goes on)
MIN_SLICE_POINTS = 6
#: consecutive joined slices that end the arms (one joined slice may be a bridge of depth noise)
JOINED_TO_STOP = 2
#: the split run must cover this share of the object's length to be arms
MIN_ARMS_SHARE = 0.25
#: fewer reassigned points than this is no change
MIN_MOVED = 10


@dataclass(frozen=True)
class ArmsDecision:
    """What :func:`extend_arms` decided, for the run report."""

    applied: bool
    reason: str
    fork_from_grip_end_m: float | None = None
    moved: Mapping[str, int] | None = None


def _split(t: np.ndarray) -> bool | None:
    """Is one slice's cross-section (coordinates across the axis) two runs with a gap between them?"""
    if len(t) < MIN_SLICE_POINTS:
        return None
    s = np.sort(t)
    gaps = np.diff(s)
    k = int(np.argmax(gaps))
    return bool(gaps[k] >= MIN_GAP_M and k + 1 >= 3 and len(s) - k - 1 >= 3)


def extend_arms(part_points: Mapping[str, np.ndarray], human_part: str,
                up: np.ndarray) -> tuple[dict[str, np.ndarray], ArmsDecision]:
    """``part_points`` (any frame) with the points beyond the fork given to the arms part ``human_part``.

    ``up``: the unit table normal in the points' frame. Applies only when ``human_part`` is a two-armed
    grip (:data:`ARMS_PARTS`); parts that lose points keep the rest (a part left empty is dropped).
    """
    out = {k: np.asarray(v, float) for k, v in part_points.items()}
    if not set(human_part.split("+")) & ARMS_PARTS:
        return out, ArmsDecision(False, f"the {human_part} is not a two-armed grip")
    if human_part not in out or len(out[human_part]) < 20:
        return out, ArmsDecision(False, "no human-part points")
    names = [n for n, v in out.items() if len(v)]
    P = np.vstack([out[n] for n in names])
    lab = np.concatenate([np.full(len(out[n]), i) for i, n in enumerate(names)])
    e1, e2 = plane_basis(up)
    X = np.column_stack([P @ e1, P @ e2])
    c = X.mean(axis=0)
    _, _, vt = np.linalg.svd(X - c, full_matrices=False)
    s, t = (X - c) @ vt[0], (X - c) @ vt[1]
    h = names.index(human_part)
    if np.mean(s[lab == h]) < np.mean(s):  # walk from the grip end: make it the high end of s
        s = -s
    length = float(np.ptp(s))
    edges = np.arange(s.max(), s.min() - SLICE_M, -SLICE_M)
    fork = None
    joined = 0
    n_split = 0
    for hi in edges:
        sel = (s <= hi) & (s > hi - SLICE_M)
        v = _split(t[sel])
        if v is None:
            continue
        if v:
            n_split += 1
            joined = 0
            fork = hi - SLICE_M
        else:
            joined += 1
            if joined >= JOINED_TO_STOP:
                break
    if fork is None or n_split * SLICE_M < MIN_ARMS_SHARE * length:
        return out, ArmsDecision(False, f"no fork: the {human_part} are not seen as two separate arms")
    beyond = s >= fork
    moved: dict[str, int] = {}
    for i, n in enumerate(names):
        if i == h:
            continue
        m = beyond & (lab == i)
        if m.sum() >= MIN_MOVED:
            moved[n] = int(m.sum())
    if not moved:
        return out, ArmsDecision(True, f"the {human_part} fork {float(s.max() - fork) * 100:.1f} cm from the grip "
                                       "end; no other part reaches beyond it", float(s.max() - fork), {})
    add = [out[human_part]]
    for n in moved:
        keep = ~(beyond[lab == names.index(n)])
        add.append(out[n][~keep])
        out[n] = out[n][keep]
        if not len(out[n]):
            del out[n]
    out[human_part] = np.vstack(add)
    desc = ", ".join(f"{k} points of the {n}" for n, k in moved.items())
    return out, ArmsDecision(
        True, f"the {human_part} are two arms up to a fork {float(s.max() - fork) * 100:.1f} cm from the grip end; "
              f"{desc} beyond it belong to them", float(s.max() - fork), moved)
