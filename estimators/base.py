"""The estimator protocol, its prediction type and the registry (scikit-learn style).

An estimator's constructor only stores a config dataclass. ``fit(train, val=None, progress=None)``
learns from dataset frames (pandas DataFrames with the columns of :mod:`datagen.schema`), reports
each epoch to ``progress`` (a :class:`TrainingProgress` callback; estimators without epochs ignore
it) and sets attributes ending in ``_``; ``predict(frames)`` returns a :class:`Prediction` with the
four wheel loads (N, columns fl, fr, rl, rr) and, for probabilistic methods, their standard
deviation. ``save``/``load`` round-trip a fitted estimator exactly. A learned estimator's ``fit``
leaves a :class:`FitRecord` in ``fit_record_`` (learning curve, stop reason); the others have None.

The config's ``inputs`` names the input set of :data:`estimators.features.INPUT_SETS` the estimator
may read at prediction time. An estimator that needs particular channels lists them in
``required_channels``; :meth:`Estimator.check_applicable` (called by ``fit`` and by the benchmark
before any training) raises :class:`NotApplicableError` when its set lacks one.

A model file is never unpickled: it is a ``torch.save`` of plain containers, strings and tensors
only, read back with ``torch.load(weights_only=True)``. The estimator's name, config and the
non-tensor part of its state are one JSON document inside it; every numpy array and tensor of the
state is a tensor beside it. Anything else (an old pickled model, a file with a pickle payload) is
refused with one line (:class:`ModelFileError`) and nothing in it runs.

Estimators of other packages plug in through the entry-point group ``wheel_load_lab.estimators``
(``name = "module:Class"``, registered on the first :func:`available`, or :func:`get` of an unknown
name) or explicitly, :func:`plug_in` (``"module:Class"``, as ``bench run --estimators`` takes it);
a plug-in is a subclass of :class:`Estimator` whose ``name`` is a file-name-safe identifier.
"""

from __future__ import annotations

import dataclasses
import io
import json
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import pandas as pd
import torch

from estimators.features import DEFAULT_INPUTS, InputSpec, input_columns, input_spec
from estimators.online import DEFAULT_CONTEXT_SAMPLES, OnlineEstimator, online
from suspension_sim.mjcf import CORNERS

E = TypeVar("E", bound="Estimator")
MODEL_FORMAT = "wheel-load-lab estimator"
MODEL_FORMAT_VERSION = 2  # 2: JSON header + tensors, loaded with weights_only=True (1: a pickle)
_ARRAY, _TENSOR = "__numpy_array__", "__torch_tensor__"


class ModelFileError(ValueError):
    """A model file is missing, damaged or not a saved estimator of this format; one line naming it."""


class NotFittedError(RuntimeError):
    """``predict`` or ``save`` was called before ``fit``."""


class NotApplicableError(ValueError):
    """The estimator cannot work on its config's input set (a channel it needs is not in it); one line naming it."""


@dataclass(frozen=True)
class Prediction:
    """Wheel-load estimate: ``mean`` and ``std`` of shape (samples, 4) in N (std None if deterministic)."""

    mean: np.ndarray
    std: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.mean.ndim != 2 or self.mean.shape[1] != len(CORNERS):
            raise ValueError(f"Prediction.mean: expected shape (samples, 4), got {self.mean.shape}")
        if self.std is not None and self.std.shape != self.mean.shape:
            raise ValueError(f"Prediction.std: expected shape {self.mean.shape}, got {self.std.shape}")


@dataclass(frozen=True)
class TrainingProgress:
    """One epoch's report to the ``progress`` callback of ``fit``."""

    estimator: str
    epoch: int  # 1-based
    max_epochs: int
    train_loss: float
    val_rmse_N: float | None
    best_val_rmse_N: float | None
    lr: float
    elapsed_s: float
    budget_s: float
    stopped: str | None  # on the last epoch: one of STOP_REASONS


ProgressFn = Callable[[TrainingProgress], None]

# Why an epoch-bound fit stopped: ``converged`` (no better validation RMSE for ``patience`` epochs; the best
# epoch's weights are kept), ``epoch_budget`` (``max_epochs`` reached first) or ``time_cap`` (the wall-clock
# safety net ``max_minutes`` was hit; only such a fit depends on the machine's speed and load).
STOP_REASONS = ("converged", "epoch_budget", "time_cap")


@dataclass(frozen=True)
class FitRecord:
    """How a learned estimator's fit went: the learning curve, one entry per epoch, and why it stopped.

    ``train_loss`` is the epoch's mean training objective (the estimator's own loss), ``train_rmse_N``
    and ``val_rmse_N`` the RMSE (N) of the mean prediction on a fixed subset of the training rows and
    on the validation rows (what early stopping monitors; None without validation frames), ``lr`` the
    learning rate at the epoch's end. ``best_epoch`` (1-based) is the epoch whose weights were kept.
    """

    stop_reason: str
    epochs: int
    best_epoch: int
    max_epochs: int
    patience: int | None  # None: no early stopping (no validation frames)
    wall_s: float
    train_loss: tuple[float, ...]
    train_rmse_N: tuple[float | None, ...]
    val_rmse_N: tuple[float | None, ...]
    lr: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.stop_reason not in STOP_REASONS:
            raise ValueError(f"FitRecord.stop_reason: {self.stop_reason!r}, expected one of {', '.join(STOP_REASONS)}")
        lengths = {len(self.train_loss), len(self.train_rmse_N), len(self.val_rmse_N), len(self.lr)}
        if lengths != {self.epochs}:
            raise ValueError(f"FitRecord: curves of lengths {sorted(lengths)} for {self.epochs} epochs")

    @property
    def best_val_rmse_N(self) -> float | None:
        """Validation RMSE (N) of the kept weights (None without validation)."""
        return self.val_rmse_N[self.best_epoch - 1] if self.epochs else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (lists for the curves)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "FitRecord":
        curves = ("train_loss", "train_rmse_N", "val_rmse_N", "lr")
        return cls(**{k: tuple(data[k]) if k in curves else data[k] for k in (f.name for f in dataclasses.fields(cls))})


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings every estimator shares."""

    seed: int = 0
    device: str = "cpu"
    inputs: str = DEFAULT_INPUTS  # input set of estimators.features.INPUT_SETS: full, paper or no-load-cell


class Estimator(ABC):
    """Base class: a config, ``fit``, ``predict``, exact ``save``/``load``."""

    name: ClassVar[str]
    config_class: ClassVar[type[EstimatorConfig]] = EstimatorConfig
    probabilistic: ClassVar[bool] = False
    fit_record_: FitRecord | None = None  # learned estimators set their own in ``fit``; None: nothing trained by epochs
    required_channels: ClassVar[tuple[str, ...]] = ()  # input channels it cannot work without (SLLM, EKF)

    def __init__(self, config: EstimatorConfig | None = None, **overrides: Any) -> None:
        base = config if config is not None else self.config_class()
        if not isinstance(base, self.config_class):
            raise TypeError(f"{self.name}: config must be a {self.config_class.__name__}")
        valid = {f.name for f in dataclasses.fields(base)}
        unknown = set(overrides) - valid
        if unknown:
            raise ValueError(f"{self.name}: unknown config field '{sorted(unknown)[0]}'; valid: {', '.join(sorted(valid))}")
        self.config = dataclasses.replace(base, **overrides)

    @abstractmethod
    def fit(self: E, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None) -> E:
        """Learn from training frames (early stopping or tuning on ``val``); returns self."""

    @abstractmethod
    def predict(self, frames: pd.DataFrame) -> Prediction:
        """Wheel loads for every row of ``frames`` (rows of one run stay in time order)."""

    @abstractmethod
    def _state(self) -> dict[str, Any]:
        """Everything ``fit`` learned (tensors, arrays, numbers), for ``save``."""

    @abstractmethod
    def _restore(self, state: dict[str, Any]) -> None:
        """Inverse of ``_state``."""

    def input_spec(self) -> InputSpec:
        """The columns of the config's input set (the networks' x_t), keys and targets."""
        return input_spec(self.config.inputs)

    def check_applicable(self) -> None:
        """NotApplicableError if the config's input set lacks a channel of ``required_channels``."""
        columns = set(input_columns(self.config.inputs))
        missing = [c for c in self.required_channels if c not in columns]
        if missing:
            raise NotApplicableError(f"{self.name}: not applicable with inputs '{self.config.inputs}': it needs {missing[0]!r}"
                                     f"{f' and {len(missing) - 1} more channels' if len(missing) > 1 else ''}")

    @property
    def fitted(self) -> bool:
        return any(k.endswith("_") and not k.startswith("_") for k in vars(self))

    def _check_fitted(self) -> None:
        if not self.fitted:
            raise NotFittedError(f"{self.name}: call fit() before predict() or save()")

    context_samples: int = DEFAULT_CONTEXT_SAMPLES  # rows of history ``online()`` keeps per run (LSTM: its window)

    def online(self) -> OnlineEstimator:
        """Sample-by-sample serving, as on a car: ``update(row) -> (mean (4,), std (4,) | None)``."""
        return online(self)

    def device(self) -> torch.device:
        """The configured device; 'cuda' only when asked for and available."""
        if self.config.device.startswith("cuda") and not torch.cuda.is_available():
            raise RuntimeError(f"{self.name}: device '{self.config.device}' requested but CUDA is not available")
        return torch.device(self.config.device)

    def save(self, path: str | Path) -> Path:
        """Write the fitted estimator atomically (temporary file, then rename); see the module docstring."""
        from suspension_sim.fileio import atomic_write_bytes

        self._check_fitted()
        tensors: dict[str, torch.Tensor] = {}
        header = {"format": MODEL_FORMAT, "version": MODEL_FORMAT_VERSION, "name": self.name,
                  "config": _encode(dataclasses.asdict(self.config), tensors), "state": _encode(self._state(), tensors)}
        buffer = io.BytesIO()
        torch.save({"header": json.dumps(header, sort_keys=True), "tensors": tensors}, buffer)
        return atomic_write_bytes(path, buffer.getvalue())

    @staticmethod
    def load(path: str | Path) -> "Estimator":
        """Read an estimator written by ``save`` (never unpickling anything); the class comes from the registry."""
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"{path}: no such model file")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any unreadable or unsafe file gets the same one-line error
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelFileError(f"{path}: refused: not a model file of this format, or unsafe ({type(exc).__name__}: "
                                 f"{reason[:200]}); delete it to train again") from None
        try:
            if not (isinstance(blob, dict) and isinstance(blob.get("header"), str) and isinstance(blob.get("tensors"), dict)):
                raise TypeError("no header and tensors")
            header = json.loads(blob["header"])
            if header.get("format") != MODEL_FORMAT or header.get("version") != MODEL_FORMAT_VERSION:
                raise ValueError(f"format {header.get('format')!r} version {header.get('version')!r}, "
                                 f"expected {MODEL_FORMAT!r} version {MODEL_FORMAT_VERSION}")
            cls = get(header["name"])
            config = {k: _tuples(v) for k, v in _decode(header["config"], blob["tensors"]).items()}
            est = cls(cls.config_class(**config))
            est._restore(_decode(header["state"], blob["tensors"]))
        except (ValueError, KeyError, TypeError, RuntimeError) as exc:
            raise ModelFileError(f"{path}: not a saved estimator ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
        return est


def _encode(value: Any, tensors: dict[str, torch.Tensor]) -> Any:
    """JSON-able ``value``: arrays and tensors become ``{_ARRAY or _TENSOR: key}`` with the data in ``tensors``."""
    if isinstance(value, dict):
        return {str(k): _encode(v, tensors) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_encode(v, tensors) for v in value]
    if isinstance(value, torch.Tensor):
        key = f"t{len(tensors)}"
        tensors[key] = value.detach().cpu().clone()
        return {_TENSOR: key}
    if isinstance(value, np.ndarray):
        key = f"t{len(tensors)}"
        tensors[key] = torch.from_numpy(np.array(value, copy=True))
        return {_ARRAY: key}
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"cannot save a {type(value).__name__} in a model file")


def _decode(value: Any, tensors: dict[str, Any]) -> Any:
    if isinstance(value, dict):
        if len(value) == 1 and (_ARRAY in value or _TENSOR in value):
            (kind, key), = value.items()
            tensor = tensors[key]
            if not isinstance(tensor, torch.Tensor):
                raise TypeError(f"entry {key!r} is not a tensor")
            return tensor.numpy() if kind == _ARRAY else tensor
        return {k: _decode(v, tensors) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode(v, tensors) for v in value]
    return value


def _tuples(value: Any) -> Any:
    """Config sequences are tuples (JSON gave lists)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


_REGISTRY: dict[str, type[Estimator]] = {}


def register(cls: type[Estimator]) -> type[Estimator]:
    """Class decorator: add an estimator to the registry under ``cls.name``."""
    if cls.name in _REGISTRY:
        raise ValueError(f"estimator '{cls.name}' registered twice")
    _REGISTRY[cls.name] = cls
    return cls


def get(name: str) -> type[Estimator]:
    if name not in _REGISTRY:
        load_entry_points()
    if name not in _REGISTRY:
        raise ValueError(f"unknown estimator '{name}'; valid: {', '.join(available())}")
    return _REGISTRY[name]


def available() -> list[str]:
    """Registered estimator names, in the paper's table order where they appear in it (plug-ins after them)."""
    load_entry_points()
    return list(_REGISTRY)


# --- plug-ins: estimators from other packages ---------------------------------------------------

PLUGIN_GROUP = "wheel_load_lab.estimators"
PLUGIN_NAME_PATTERN = r"^[a-z0-9_][a-z0-9_-]*$"  # registry names become file names (models, results)
_entry_points_loaded = False


class PluginError(ValueError):
    """A plug-in estimator cannot be loaded or registered; one line naming it."""


def plug_in(target: str | type, origin: str | None = None) -> str:
    """Register an estimator class of another package, ``"module:Class"`` or the class itself; returns its registry name."""
    import importlib
    import inspect
    import re

    origin = origin or (target if isinstance(target, str) else f"{target.__module__}:{target.__qualname__}")
    cls: Any = target
    if isinstance(target, str):
        module_name, sep, attr = target.partition(":")
        if not (sep and module_name and attr):
            raise PluginError(f"estimator {origin!r}: expected module:Class")
        try:
            cls = importlib.import_module(module_name)
        except Exception as exc:  # noqa: BLE001 - whatever the import raises is one line
            raise PluginError(f"estimator {origin}: cannot import {module_name!r} ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
        for part in attr.split("."):
            cls = getattr(cls, part, None)
            if cls is None:
                raise PluginError(f"estimator {origin}: module {module_name!r} has no {attr!r}")
    if not (isinstance(cls, type) and issubclass(cls, Estimator)):
        raise PluginError(f"estimator {origin}: {cls!r} is not a subclass of estimators.base.Estimator")
    if inspect.isabstract(cls):
        raise PluginError(f"estimator {origin}: {cls.__name__} does not implement {', '.join(sorted(cls.__abstractmethods__))}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not re.match(PLUGIN_NAME_PATTERN, name):
        raise PluginError(f"estimator {origin}: {cls.__name__}.name must be a string matching {PLUGIN_NAME_PATTERN}, got {name!r}")
    if _REGISTRY.get(name) is cls:
        return name
    if name in _REGISTRY:
        taken = _REGISTRY[name]
        raise PluginError(f"estimator {origin}: the name {name!r} is taken by {taken.__module__}:{taken.__qualname__}")
    register(cls)
    return name


def load_entry_points() -> None:
    """Register the estimators that installed packages declare in the :data:`PLUGIN_GROUP` entry points (once per process)."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib import metadata

    for ep in sorted(metadata.entry_points(group=PLUGIN_GROUP), key=lambda e: e.name):
        origin = f"{ep.value} (entry point {ep.name!r} of {PLUGIN_GROUP})"
        try:
            cls = ep.load()
        except Exception as exc:  # noqa: BLE001 - one line naming the entry point
            raise PluginError(f"estimator {origin}: cannot load ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
        plug_in(cls, origin)


def create(name: str, **config: Any) -> Estimator:
    return get(name)(**config)
