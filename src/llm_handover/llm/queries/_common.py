"""Pydantic input pieces shared by the query kinds: part/object geometry and grasp candidates."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

Vec3 = tuple[float, float, float]


def _r(x: Any, decimals: int) -> float:
    """Round for a prompt: fixed decimals and never ``-0.0`` (a sign that differs across machines' BLAS
    would change the prompt text, its hash and every recorded transcript keyed on it)."""
    return round(float(x), decimals) + 0.0


class GeometryInfo(BaseModel):
    """3D geometry of a part or of the whole object, as given to the LLM (metres, world/camera frame).

    ``center``: centroid; ``bounds_min``/``bounds_max``: axis-aligned bounds; ``axis``: unit dominant
    direction; ``length``: extent along ``axis``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    center: Vec3
    bounds_min: Vec3 | None = None
    bounds_max: Vec3 | None = None
    axis: Vec3 | None = None
    length: float | None = None
    n_points: int | None = None

    @classmethod
    def from_part(cls, part: Any, name: str | None = None, decimals: int = 4) -> GeometryInfo:
        """From a :class:`llm_handover.core.types.PartGeometry` (or anything with its attributes)."""
        r = lambda a: tuple(_r(x, decimals) for x in a)
        return cls(
            name=name or part.name,
            center=r(part.center),
            bounds_min=r(part.bounds_min),
            bounds_max=r(part.bounds_max),
            axis=r(part.axis),
            length=_r(part.length, decimals),
            n_points=int(part.n_points),
        )

    def centers_only(self) -> GeometryInfo:
        """Only the center (the LLM-nG ablation)."""
        return GeometryInfo(name=self.name, center=self.center)

    def describe(self) -> str:
        d = self.model_dump(exclude_none=True)
        name = d.pop("name")
        return f"- {name}: " + ", ".join(f"{k}={v}" for k, v in d.items())


def describe_all(items: list[GeometryInfo]) -> str:
    return "\n".join(g.describe() for g in items) if items else "(none)"


class GraspCandidate(BaseModel):
    """One grasp candidate as shown to the LLM; ``position`` is the grasp center, ``approach`` the +z
    axis of the gripper frame and ``closing`` its +y axis (DESIGN.md conventions)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    index: int = Field(ge=0)
    position: Vec3
    approach: Vec3 | None = None
    closing: Vec3 | None = None
    width: float | None = None
    score: float | None = None
    part: str | None = None
    distance_to_human_part: float | None = None
    #: smallest distance from the gripper's fingers and palm (closed on the object) to the human part
    hand_clearance_to_human_part: float | None = None
    #: the sim-trained estimate (0-1) that the grasp holds the object through lift, carry and hold
    #: (``llm_handover.grasping.hold``)
    hold_probability: float | None = None

    def describe(self) -> str:
        d = self.model_dump(exclude_none=True)
        i = d.pop("index")
        return f"- [{i}] " + ", ".join(f"{k}={v}" for k, v in d.items())
