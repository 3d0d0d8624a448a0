"""The project's typed error hierarchy.

Every user-facing failure raises a subclass of :class:`HandoverError`. Messages name the input, the
value found and what to do about it; the CLI prints ``error: <message>`` on one line and exits with the
class's ``exit_code``: 2 for usage and input errors (:class:`InputError` and its subclasses, a backend
that cannot run here), 1 for a runtime failure of the pipeline (perception, reasoning, grasping,
simulation, a deadline). A new class slots in by deriving from the family it belongs to.
"""

from __future__ import annotations

from typing import Any


class HandoverError(Exception):
    """Base class of every error this package raises on purpose."""

    #: process exit code of the CLI for this class (README, "Exit codes"): 1 runtime failure, 2 usage/input
    exit_code: int = 1


# --- input and data -------------------------------------------------------------------------------
class InputError(HandoverError, ValueError):
    """An argument or value has the wrong shape, dtype, unit or range."""

    exit_code = 2


class OutputPathError(InputError):
    """An output folder cannot be used: it is a file, an input folder, unwritable, or held by another run."""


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

    exit_code = 2


# --- perception -----------------------------------------------------------------------------------
class PerceptionError(HandoverError):
    """Object or part segmentation failed on this input."""

    exit_code = 1


class ImplausibleObjectError(PerceptionError):
    """The segmented object cannot be the named one: its size or shape is outside what its class allows."""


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

    exit_code = 1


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

    exit_code = 1


class NoFeasibleGraspError(GraspError):
    """No collision-free grasp satisfies the constraints; ``reason`` says which constraint failed."""

    def __init__(self, message: str, reason: str = "unknown"):
        super().__init__(message)
        self.reason = reason


class TargetCoveredError(GraspError):
    """Another object lies on the target: lifting it would carry that object along (several objects on
    the table). ``n_points``: the other objects' points found lying on it."""

    def __init__(self, message: str, n_points: int = 0):
        super().__init__(message)
        self.n_points = int(n_points)


class SimulationError(HandoverError):
    """Simulated execution could not be set up or run."""

    exit_code = 1


class DeadlineExceededError(HandoverError):
    """The run's deadline passed (``--deadline`` / ``LLM_HANDOVER_DEADLINE_S``); ``stage`` says where."""

    exit_code = 1

    def __init__(self, message: str, stage: str = ""):
        super().__init__(message)
        self.stage = stage


class MotionPlanningError(SimulationError):
    """No joint-space motion reaches the requested pose within joint limits without collision."""
