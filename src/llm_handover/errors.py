"""The project's typed error hierarchy.

Every user-facing failure raises a subclass of :class:`HandoverError`. Messages name the input, the
value found and what to do about it; the CLI prints ``error: <message>`` on one line and exits non-zero.
"""

from __future__ import annotations

from typing import Any


class HandoverError(Exception):
    """Base class of every error this package raises on purpose."""

    exit_code: int = 2


# --- input and data -------------------------------------------------------------------------------
class InputError(HandoverError, ValueError):
    """An argument or value has the wrong shape, dtype, unit or range."""


class SceneIOError(InputError):
    """A scene directory or one of its files is missing, corrupt or inconsistent."""

    def __init__(self, message: str, path: Any = None):
        super().__init__(message if path is None else f"{path}: {message}")
        self.path = path


class ConfigError(InputError):
    """A configuration value or backend name is unknown or inconsistent."""


class UnknownNameError(ConfigError):
    """A backend (or other registered) name is not registered; ``known`` lists the names that are."""

    def __init__(self, kind: str, name: Any, known: Any):
        self.kind, self.name, self.known = kind, name, tuple(known)
        super().__init__(f"unknown {kind} {name!r}; known: {', '.join(self.known)}")


class BackendUnavailableError(HandoverError):
    """An optional backend cannot run here: an extra is not installed or weights are missing."""

    exit_code = 3


# --- perception -----------------------------------------------------------------------------------
class PerceptionError(HandoverError):
    """Object or part segmentation failed on this input."""


class NoTableError(PerceptionError):
    """No supporting plane could be found in the depth image."""


class ObjectNotFoundError(PerceptionError):
    """Nothing that could be the target object was found (a pipeline failure: exit code 1)."""

    exit_code = 1


class AmbiguousTargetError(PerceptionError):
    """Two objects on the table are about equally likely to be the named one; ``candidates`` holds the
    grounding's scores. Point at the one meant (``run --target-pixel u,v``). Exit code 1."""

    exit_code = 1

    def __init__(self, message: str, candidates: list[Any] | None = None):
        super().__init__(message)
        self.candidates = list(candidates or [])


class EmptyMaskError(PerceptionError, InputError):
    """A mask has no pixels, or no pixels with valid depth."""


# --- reasoning ------------------------------------------------------------------------------------
class ReasoningError(HandoverError):
    """A reasoner could not produce a valid answer."""


class LLMTimeoutError(ReasoningError):
    """The model did not answer within the configured timeout (after retries)."""


class LLMAnswerError(ReasoningError):
    """The model's answers failed their schema or validator on every allowed attempt.

    ``raw_answers`` holds every raw answer text, in order, for debugging.
    """

    def __init__(self, message: str, raw_answers: list[str] | None = None):
        super().__init__(message)
        self.raw_answers = list(raw_answers or [])


class ModelRequestsBlockedError(ReasoningError):
    """A request to a networked model was attempted while model requests are disabled (tests)."""


# --- grasping, handover, execution ----------------------------------------------------------------
class GraspError(HandoverError):
    """Grasp generation or selection failed."""


class NoFeasibleGraspError(GraspError):
    """No collision-free grasp satisfies the constraints; ``reason`` says which constraint failed."""

    def __init__(self, message: str, reason: str = "unknown"):
        super().__init__(message)
        self.reason = reason


class SimulationError(HandoverError):
    """Simulated execution could not be set up or run."""


class MotionPlanningError(SimulationError):
    """No joint-space motion reaches the requested pose within joint limits without collision."""
