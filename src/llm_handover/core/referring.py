"""Referring phrases: the words that say *which* of several objects of one class a person means ("the mug
on the left", "the bigger mug", "the nearer mug", "the red mug").

:class:`ReferringPhrase` is the typed qualifier the task parser (:func:`llm_handover.reasoning.referring_from_task`)
hands to grounding (:func:`llm_handover.perception.grounding.ground_target`), which resolves it among the
instances of the named class; the cluttered-scene generator writes one from ground truth. Sides are image
sides as the camera sees them; distances are from the camera (the robot, "you" in the task).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llm_handover.errors import InputError

#: kind -> the values a qualifier of that kind takes
KINDS: dict[str, tuple[str, ...]] = {
    "side": ("left", "right"),
    "distance": ("nearer", "farther"),
    "size": ("bigger", "smaller"),
    "colour": (),  # one of COLOUR_NAMES
}

#: colour names and their prototype sRGB (0-1) as seen under ordinary light
COLOUR_PROTOTYPES: dict[str, tuple[float, float, float]] = {
    "red": (0.75, 0.12, 0.12),
    "orange": (0.90, 0.45, 0.10),
    "yellow": (0.90, 0.80, 0.15),
    "green": (0.20, 0.60, 0.25),
    "blue": (0.15, 0.30, 0.75),
    "purple": (0.50, 0.25, 0.60),
    "pink": (0.90, 0.55, 0.70),
    "brown": (0.45, 0.30, 0.15),
    "black": (0.06, 0.06, 0.06),
    "grey": (0.50, 0.50, 0.50),
    "white": (0.92, 0.92, 0.92),
}
COLOUR_NAMES: tuple[str, ...] = tuple(COLOUR_PROTOTYPES)


@dataclass(frozen=True)
class ReferringPhrase:
    """Which object of the named class: ``kind`` (a key of :data:`KINDS`) and ``value`` (``left`` /
    ``right``, ``nearer`` / ``farther``, ``bigger`` / ``smaller``, or a colour of :data:`COLOUR_NAMES`);
    ``text``: the words of the task it was read from."""

    kind: str
    value: str
    text: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"referring phrase kind {self.kind!r} is unknown; use one of {list(KINDS)}")
        allowed = KINDS[self.kind] or COLOUR_NAMES
        if self.value not in allowed:
            raise InputError(f"referring phrase {self.kind} {self.value!r} is not one of {list(allowed)}")

    def noun_phrase(self, noun: str) -> str:
        """The noun with this qualifier, as a person says it: "mug on the left", "bigger mug", "red mug"."""
        if self.kind == "side":
            return f"{noun} on the {self.value}"
        return f"{self.value} {noun}"

    def to_dict(self) -> dict[str, str]:
        return {"kind": self.kind, "value": self.value, "text": self.text}


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) or (3,) sRGB (0-1) -> (N, 3): chromaticity r, g (the sum offset by 0.12 damps the chroma
    noise of dark colours) and brightness (the max channel) -- the colour features of grounding's
    classifier and of the colour words here."""
    C = np.atleast_2d(np.asarray(rgb, float))
    s = C.sum(axis=1) + 0.12
    return np.column_stack([C[:, 0] / s, C[:, 1] / s, C.max(axis=1)])


def _chroma(rgb: np.ndarray) -> np.ndarray:
    """:func:`chromaticity` with brightness weighed half, for naming colours."""
    return chromaticity(rgb) * np.array([1.0, 1.0, 0.5])


def colour_distance(rgb: np.ndarray, name: str) -> np.ndarray:
    """Distance of colours ``rgb`` ((N, 3) or (3,), sRGB 0-1) to the colour ``name`` (chromaticity and
    brightness; smaller is closer)."""
    if name not in COLOUR_PROTOTYPES:
        raise InputError(f"colour {name!r} is not one of {list(COLOUR_NAMES)}")
    return np.linalg.norm(_chroma(rgb) - _chroma(np.array(COLOUR_PROTOTYPES[name])), axis=1)


def colour_name(rgb: np.ndarray) -> str:
    """The nearest of :data:`COLOUR_NAMES` to one sRGB colour (0-1)."""
    return min(COLOUR_NAMES, key=lambda n: float(colour_distance(rgb, n)[0]))


def colour_share(rgb: np.ndarray, name: str) -> float:
    """The share of the colours ``rgb`` ((N, 3), sRGB 0-1; e.g. an object's pixels) whose nearest name
    is ``name``: how much of an object is "the red one". A two-coloured object is named by its larger
    piece, which its mean colour, a blend of both, may not be."""
    d = np.stack([colour_distance(rgb, n) for n in COLOUR_NAMES], axis=1)
    if not len(d):
        return 0.0
    return float((d.argmin(axis=1) == COLOUR_NAMES.index(name)).mean())


__all__ = ["COLOUR_NAMES", "COLOUR_PROTOTYPES", "KINDS", "ReferringPhrase", "chromaticity", "colour_distance", "colour_name", "colour_share"]
