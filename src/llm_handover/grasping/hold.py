"""Will the grasp hold the object through lift, carry and hold? A learned estimate from perceived geometry.

A generator's antipodal score says whether the pads can squeeze the object; whether they keep it while
the arm lifts and turns it also depends on where the weight hangs and on how much of each pad touches.
:func:`hold_features` measures that for a grasp on the perceived (one-view) object cloud:

* the contact patch: the share of the pad's width (x) and length (z) the object fills between the jaws
  (:func:`llm_handover.grasping.refine.pad_coverage`'s measure), and the mean |normal . axis| of those
  points (a surface curving away along the pad holds on a line);
* the jaw opening; how the hand meets gravity (approach down, closing axis vertical);
* the lever of the weight: the visible surface's centroid (a stand-in for the centre of mass) relative
  to the grasp -- its distance and the gravity torque arm about each gripper axis, metres and relative
  to the object's length; the grasp's height on the object;
* the object's size and the generator's score.

:class:`HoldModel` is a logistic regression on those features, fitted by
``benchmarks/train_hold_model.py`` on simulated pick-carry-hold trials of every candidate of scenes
generated with seeds other than the test set's (``dataset generate`` seed 0 is never used), and
shipped as ``hold_model.json`` (coefficients, feature means and scales). :class:`BoostedHoldModel` is
gradient-boosted trees on the same features and the object's class, fitted by the same script
(``fit-boost``) on trials of later seeds and shipped as ``hold_boost.npz`` (flat arrays,
:mod:`llm_handover.core.flat_models`). The pipeline's ``"shipped"`` estimate is the mean of the two
(:class:`HoldEnsemble`). It learns this project's
simulated Panda (``llm_handover.simulation``) -- a sim-trained grasp-quality model in the sense of
Dex-Net, not a physical truth; a real cell would refit it on its own trials with the same script.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from llm_handover.core.catalog import CLASSES
from llm_handover.core.geometry import pca_axes
from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import ConfigError, InputError
from llm_handover.grasping.gripper import PANDA, PandaHand, to_grasp_frame

#: the features, in the model's order
FEATURES: tuple[str, ...] = (
    "cover_x", "cover_z", "normal_x", "normal_y", "normal_z", "width", "approach_down", "closing_vertical",
    "com_distance_m", "com_distance_rel", "torque_arm_y_m", "torque_arm_x_m", "torque_arm_z_m",
    "grasp_height_rel", "grasp_height_m", "object_length_m", "score",
)

#: per-class terms of a model are features named ``class:<object class>`` (one-hot), and per-class
#: slopes ``class:<object class>*<feature>`` (the feature for that class, 0 for the others)
CLASS_FEATURE_PREFIX = "class:"
INTERACTION_SEPARATOR = "*"


def split_class_feature(name: str) -> tuple[str | None, str | None]:
    """(object class, base feature or None) of a per-class feature name: ``class:mug`` -> (mug, None),
    ``class:mug*width`` -> (mug, width); (None, None) for a plain feature."""
    if not name.startswith(CLASS_FEATURE_PREFIX):
        return None, None
    cls, _, base = name[len(CLASS_FEATURE_PREFIX):].partition(INTERACTION_SEPARATOR)
    return cls, (base or None)


def class_of_feature(name: str) -> str | None:
    """The object class of a per-class feature name (``class:mug`` or ``class:mug*width`` -> ``mug``),
    else None."""
    return split_class_feature(name)[0]


#: points this far beyond half the jaw opening still count as between the pads
CONTACT_BAND_M = 0.003


def _object_length(P: np.ndarray) -> float:
    """Largest extent of the cloud along its principal axes (m)."""
    if len(P) < 3:
        return float(np.max(np.ptp(P, axis=0))) if len(P) else 0.0
    R, _ = pca_axes(P)
    return float(np.max(np.ptp((P - P.mean(0)) @ R, axis=0)))


def hold_features(
    grasps: Sequence[Grasp],
    points: np.ndarray,
    normals: np.ndarray | None,
    table: TablePlane,
    hand: PandaHand = PANDA,
) -> np.ndarray:
    """(N, len(FEATURES)) features of each grasp on the object's ``points`` (and unit ``normals``, or
    None: the normal features are 0.5), all in the grasps' and the table's frame (metres)."""
    P = np.asarray(points, float).reshape(-1, 3)
    if not len(P):
        raise InputError("hold_features needs the object's points; got none")
    Nrm = None if normals is None else np.asarray(normals, float).reshape(-1, 3)
    if Nrm is not None and Nrm.shape != P.shape:
        raise InputError(f"normals {Nrm.shape} do not match points {P.shape}")
    up = np.asarray(table.normal, float)
    down = -up
    L = max(_object_length(P), 1e-3)
    com = P.mean(0)
    top = float(np.max(table.signed_distance(P)))
    out = np.zeros((len(grasps), len(FEATURES)))
    for k, g in enumerate(grasps):
        T = np.asarray(g.pose, float)
        R, c = T[:3, :3], T[:3, 3]
        x, y, z = R[:, 0], R[:, 1], R[:, 2]
        loc = to_grasp_frame(T, P)
        foot = (np.abs(loc[:, 0]) <= hand.pad_half_x) & (np.abs(loc[:, 2]) <= hand.pad_half_z) & (
            np.abs(loc[:, 1]) <= 0.5 * float(g.width) + CONTACT_BAND_M)
        if foot.sum() >= 2:
            cx = min(1.0, float(np.ptp(loc[foot, 0])) / (2 * hand.pad_half_x))
            cz = min(1.0, float(np.ptp(loc[foot, 2])) / (2 * hand.pad_half_z))
        else:
            cx = cz = 0.0
        if Nrm is not None and foot.any():
            nl = np.abs(Nrm[foot] @ R)
            nx, ny, nz = (float(v) for v in nl.mean(0))
        else:
            nx = ny = nz = 0.5
        r = com - c
        tau = np.cross(r, down)  # torque of a unit weight at the centroid about the grasp centre
        h = float(table.signed_distance(c[None])[0])
        out[k] = (cx, cz, nx, ny, nz, float(g.width) / hand.max_width, float(z @ down), abs(float(y @ down)),
                  float(np.linalg.norm(r)), float(np.linalg.norm(r)) / L, abs(float(tau @ y)), abs(float(tau @ x)),
                  abs(float(tau @ z)), h / max(top, 1e-3), h, L, float(g.score))
    return out


@dataclass(frozen=True)
class HoldModel:
    """Logistic regression P(held | features): ``sigmoid(intercept + coef . (f - mean) / scale)``."""

    features: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    intercept: float
    info: dict

    def __post_init__(self) -> None:
        n = len(self.features)
        for name in ("mean", "scale", "coef"):
            v = np.asarray(getattr(self, name), float)
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise ConfigError(f"hold model {name} must be {n} finite numbers, got shape {v.shape}")
            object.__setattr__(self, name, v)
        if np.any(self.scale <= 0):
            raise ConfigError("hold model scales must be positive")
        def known(f: str) -> bool:
            cls, base = split_class_feature(f)
            return f in FEATURES or (cls in CLASSES and (base is None or base in FEATURES))

        unknown = [f for f in self.features if not known(f)]
        if unknown:
            raise ConfigError(f"hold model uses unknown feature(s) {unknown}; known: {list(FEATURES)}, "
                              f"{CLASS_FEATURE_PREFIX}<class> and {CLASS_FEATURE_PREFIX}<class>{INTERACTION_SEPARATOR}"
                              f"<feature> for a class in {list(CLASSES)}")

    def predict(self, features: np.ndarray, object_name: str | None = None) -> np.ndarray:
        """(N,) probability that each grasp holds, from (N, len(FEATURES)) :func:`hold_features` rows.
        ``object_name``: the object's class, for a model with per-class terms (``class:<name>`` features,
        1 for the named class, 0 otherwise; ``class:<name>*<feature>``, the feature for the named class,
        0 otherwise; an unknown or missing class gets none of them)."""
        F = np.atleast_2d(np.asarray(features, float))
        if F.shape[1] != len(FEATURES):
            raise InputError(f"expected {len(FEATURES)} features per grasp, got {F.shape[1]}")
        cols = np.column_stack([self._column(F, f, object_name) for f in self.features])
        z = self.intercept + ((cols - self.mean) / self.scale) @ self.coef
        return 1.0 / (1.0 + np.exp(-np.clip(z, -50, 50)))

    @staticmethod
    def _column(F: np.ndarray, name: str, object_name: str | None) -> np.ndarray:
        if name in FEATURES:
            return F[:, FEATURES.index(name)]
        cls, base = split_class_feature(name)
        if cls != object_name:
            return np.zeros(len(F))
        return np.ones(len(F)) if base is None else F[:, FEATURES.index(base)]

    def to_dict(self) -> dict:
        return {"features": list(self.features), "mean": self.mean.tolist(), "scale": self.scale.tolist(),
                "coef": self.coef.tolist(), "intercept": float(self.intercept), "info": self.info}

    @classmethod
    def from_dict(cls, d: dict) -> "HoldModel":
        try:
            return cls(tuple(d["features"]), np.asarray(d["mean"], float), np.asarray(d["scale"], float),
                       np.asarray(d["coef"], float), float(d["intercept"]), dict(d.get("info") or {}))
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"not a hold model ({type(e).__name__}: {e}); expected the keys features, "
                              "mean, scale, coef, intercept") from e

    @classmethod
    def load(cls, path: str | Path | None = None) -> "HoldModel":
        """The model at ``path`` (JSON), or the shipped one."""
        try:
            text = (Path(path).read_text() if path is not None
                    else resources.files("llm_handover.grasping").joinpath("hold_model.json").read_text())
            d = json.loads(text)
        except FileNotFoundError as e:
            raise ConfigError(f"hold model {path or 'hold_model.json'} not found; fit one with "
                              "benchmarks/train_hold_model.py") from e
        except json.JSONDecodeError as e:
            raise ConfigError(f"hold model {path or 'hold_model.json'} is not valid JSON: {e}") from e
        return cls.from_dict(d)


class BoostedHoldModel:
    """Gradient-boosted trees (:class:`~llm_handover.core.flat_models.FlatBoosting`) on the
    :data:`FEATURES` of each grasp followed by one indicator per class of
    :data:`~llm_handover.core.catalog.CLASSES` (1 for the object's class; none for an unknown one)."""

    def __init__(self, flat: Any, info: dict):
        if getattr(flat, "kind", None) != "boosting":
            raise ConfigError("a boosted hold model needs a flat hist-gradient-boosting model")
        n = len(FEATURES) + len(CLASSES)
        if int(np.max(flat.feature, initial=-1)) >= n:
            raise ConfigError(f"boosted hold model uses feature columns beyond its {n} "
                              "(FEATURES and one indicator per class); refit it with benchmarks/train_hold_model.py fit-boost")
        self.flat, self.info = flat, dict(info)

    @staticmethod
    def columns(features: np.ndarray, object_name: str | None) -> np.ndarray:
        """The model's input rows: the features, then the class indicators."""
        F = np.atleast_2d(np.asarray(features, float))
        if F.shape[1] != len(FEATURES):
            raise InputError(f"expected {len(FEATURES)} features per grasp, got {F.shape[1]}")
        onehot = np.array([1.0 if object_name == c else 0.0 for c in CLASSES])
        return np.column_stack([F, np.broadcast_to(onehot, (len(F), len(CLASSES)))])

    def predict(self, features: np.ndarray, object_name: str | None = None) -> np.ndarray:
        """(N,) probability that each grasp holds, from (N, len(FEATURES)) :func:`hold_features` rows."""
        return self.flat.predict_proba(self.columns(features, object_name))[:, 1]

    @classmethod
    def load(cls, path: str | Path | None = None) -> "BoostedHoldModel":
        """The model at ``path`` (``.npz`` written by ``train_hold_model.py fit-boost``), or the shipped one."""
        from llm_handover.core.flat_models import load_flat

        name = str(path) if path is not None else "hold_boost.npz"
        try:
            data = (Path(path).read_bytes() if path is not None
                    else resources.files("llm_handover.grasping").joinpath("hold_boost.npz").read_bytes())
            flat, info = load_flat(data)
        except FileNotFoundError as e:
            raise ConfigError(f"boosted hold model {name} not found; fit one with "
                              "benchmarks/train_hold_model.py fit-boost") from e
        except (OSError, ValueError, KeyError) as e:
            raise ConfigError(f"boosted hold model {name} is not a flat model file ({type(e).__name__}: {e})") from e
        return cls(flat, info)


@dataclass(frozen=True)
class HoldEnsemble:
    """The mean of its members' probabilities (each a model with ``predict(features, object_name)``)."""

    members: tuple[Any, ...]

    def predict(self, features: np.ndarray, object_name: str | None = None) -> np.ndarray:
        return np.mean([np.asarray(m.predict(features, object_name), float) for m in self.members], axis=0)


def load_hold_model(spec: str | Path = "shipped") -> Any:
    """``"shipped"``: the mean of the shipped logistic (``hold_model.json``) and boosted
    (``hold_boost.npz``) models; a path: that model alone (``.npz``: boosted, else logistic JSON)."""
    if str(spec) == "shipped":
        return HoldEnsemble((HoldModel.load(), BoostedHoldModel.load()))
    return BoostedHoldModel.load(spec) if str(spec).endswith(".npz") else HoldModel.load(spec)


_SHIPPED: Any = None


def hold_probabilities(grasps: Sequence[Grasp], points: np.ndarray, normals: np.ndarray | None,
                       table: TablePlane, model: Any = None,
                       object_name: str | None = None) -> np.ndarray:
    """(N,) the shipped (or given: :class:`HoldModel`, :class:`BoostedHoldModel`, :class:`HoldEnsemble`)
    model's probability that each grasp holds (``object_name``: the object's class, for a model with
    per-class terms)."""
    global _SHIPPED
    if model is None:
        if _SHIPPED is None:
            _SHIPPED = load_hold_model("shipped")
        model = _SHIPPED
    if not len(grasps):
        return np.zeros(0)
    return model.predict(hold_features(grasps, points, normals, table), object_name)


def hold_estimates(grasps: Sequence[Grasp], points: np.ndarray, normals: np.ndarray | None, table: TablePlane | None,
                   hold_model: str = "shipped", object_name: str | None = None) -> tuple[float, ...] | None:
    """:func:`hold_probabilities` per candidate as the pipeline uses them: ``hold_model`` "shipped", a path
    to a hold-model JSON or boosted ``.npz`` (:func:`load_hold_model`), or "" (off); None when off,
    without a table (no gravity) or without candidates."""
    if not hold_model or table is None or not len(grasps):
        return None
    model = None if hold_model == "shipped" else load_hold_model(hold_model)
    return tuple(float(v) for v in hold_probabilities(grasps, points, normals, table, model, object_name=object_name))


__all__ = ["CLASS_FEATURE_PREFIX", "FEATURES", "INTERACTION_SEPARATOR", "BoostedHoldModel", "HoldEnsemble", "HoldModel",
           "class_of_feature", "hold_estimates", "hold_features", "hold_probabilities", "load_hold_model",
           "split_class_feature"]
