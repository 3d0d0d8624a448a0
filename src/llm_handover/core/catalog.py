"""The paper's 12 object classes, their part names (exact spellings) and its object-task pairs."""

from __future__ import annotations

from dataclasses import dataclass

#: class -> part names, in the paper's spelling (DESIGN.md).
CLASS_PARTS: dict[str, tuple[str, ...]] = {
    "bottle": ("cap", "neck", "body"),
    "hammer": ("handle", "head"),
    "knife": ("handle", "blade"),
    "mug": ("body", "handle", "rim"),
    "pan": ("handle", "body"),
    "plier": ("handles", "pivot", "jaws"),
    "scissor": ("handles", "pivot", "blades"),
    "screwdriver": ("handle", "shaft", "tip"),
    "spoon": ("handle", "bowl"),
    "spraying bottle": ("nozzle", "trigger", "body"),
    "stapler": ("base", "upper arm"),
    "toothbrush": ("handle", "brush head"),
}

CLASSES: tuple[str, ...] = tuple(CLASS_PARTS)

#: class -> (min, max) largest extent of real objects of the class, metres (household ranges; the
#: synthetic generator's instances lie inside them: e.g. mug 0.09-0.12, hammer 0.26-0.35, pan 0.33-0.45)
CLASS_SIZE_M: dict[str, tuple[float, float]] = {
    "bottle": (0.10, 0.45),
    "hammer": (0.18, 0.50),
    "knife": (0.12, 0.45),
    "mug": (0.06, 0.18),
    "pan": (0.20, 0.70),
    "plier": (0.10, 0.35),
    "scissor": (0.08, 0.35),
    "screwdriver": (0.08, 0.45),
    "spoon": (0.10, 0.35),
    "spraying bottle": (0.12, 0.40),
    "stapler": (0.08, 0.35),
    "toothbrush": (0.12, 0.25),
}
#: any object a person takes from a robot's hand
HANDHELD_SIZE_M = (0.02, 1.0)
#: the perceived extent may fall short (one view, occlusion) or exceed (table or neighbour pixels) the
#: object's; only a size outside [min x lower, max x upper] is an error
SIZE_MARGIN = (0.5, 1.3)


def plausible_size_m(object_name: str) -> tuple[float, float, bool]:
    """(lowest, highest) perceived largest extent for ``object_name``, metres, margins included, and
    whether the class is known (else the bounds are those of any handheld object)."""
    lo, hi = CLASS_SIZE_M.get(object_name, HANDHELD_SIZE_M)
    return lo * SIZE_MARGIN[0], hi * SIZE_MARGIN[1], object_name in CLASS_SIZE_M


@dataclass(frozen=True)
class ObjectTask:
    """One object-task pair: ``task`` is the post-handover use; ``group`` is the paper's grouping."""

    object: str
    task: str
    group: str  # "conventional easy" | "conventional complex" | "unconventional"


#: The paper's 16 object-task pairs.
PAPER_PAIRS: tuple[ObjectTask, ...] = (
    ObjectTask("hammer", "hammer a nail", "conventional easy"),
    ObjectTask("knife", "cut", "conventional easy"),
    ObjectTask("mug", "drink", "conventional easy"),
    ObjectTask("screwdriver", "screw", "conventional easy"),
    ObjectTask("pan", "cook", "conventional easy"),
    ObjectTask("spoon", "stir", "conventional easy"),
    ObjectTask("scissor", "cut", "conventional complex"),
    ObjectTask("plier", "pinch", "conventional complex"),
    ObjectTask("stapler", "staple", "conventional complex"),
    ObjectTask("bottle", "pour", "conventional complex"),
    ObjectTask("spraying bottle", "spray", "conventional complex"),
    ObjectTask("toothbrush", "brush teeth", "conventional complex"),
    ObjectTask("screwdriver", "hammer", "unconventional"),
    ObjectTask("screwdriver", "play xylophone", "unconventional"),
    ObjectTask("spoon", "open lid of jar", "unconventional"),
    ObjectTask("toothbrush", "push pin into a hole", "unconventional"),
)


def parts_of(object_name: str) -> tuple[str, ...]:
    """Part names of a known class; raises KeyError listing the classes otherwise."""
    try:
        return CLASS_PARTS[object_name]
    except KeyError:
        raise KeyError(f"unknown class {object_name!r}; known classes: {', '.join(CLASSES)}") from None


def resolve_part(name: str, available) -> str:
    """Map a reasoned part name onto the labels present (a merged label "shaft+tip" contains "tip")."""
    if name in available:
        return name
    for label in available:
        if name in label.split("+"):
            return label
    return name
