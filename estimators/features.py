"""The input contract and the shared input pipeline: x_t, x_{t-1} and targets from dataset frames, standardisation.

The input contract (:data:`INPUT_SETS`, ``bench run --inputs``) is the one definition of what an
estimator may read of a frame at prediction time, besides the keys (run, vehicle, time):

* ``paper``: the paper's 37 channels, :data:`PAPER_INPUTS`;
* ``full`` (the default): the paper's channels plus the chassis IMU, the four wheel speeds, the rack
  position and the vehicle speed, i.e. every noisy sensor channel of the dataset;
* ``no-load-cell``: ``full`` without the four strut forces, as on a production car without load cells.

No set holds a truth, state or ``_clean`` column. Every estimator's config names its set
(:class:`estimators.base.EstimatorConfig` ``inputs``); the networks' inputs are that set's columns
(:func:`input_spec`), the SLLM and the EKF declare the channels they need and are not applicable to a
set without them (:class:`estimators.base.NotApplicableError`). Training frames also give the targets and,
to the physics-informed networks, the physics loads f(x; lambda) of :mod:`estimators.physics` (training
data come from an instrumented vehicle that measures the wheel loads); prediction reads the set only.

``make_inputs(frames)`` turns dataset frames (one row per sample, columns of
:mod:`datagen.dataset`) into the paper's input vector x_t (the channels of
``SENSOR_INPUTS`` of the four corners, the shared steering-wheel angle once), the previous
sample x_{t-1} of the same run, the four wheel loads and an integer code per run. x_{t-1} never
crosses a run: the first sample of a run gets x_{t-1} = x_t (Delta x_t = 0). Rows of a run must
be in time order; runs may be interleaved. :class:`Standardizer` is fitted on training inputs
only and travels in the estimator's saved state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from datagen.schema import RUN_KEY, SENSOR_INPUTS, SENSORS, TARGETS, TIME_KEY


def _paper_inputs() -> tuple[str, ...]:
    names: list[str] = []
    for corner_inputs in SENSOR_INPUTS.values():
        names.extend(n for n in corner_inputs if n not in names)
    return tuple(names)


PAPER_INPUTS = _paper_inputs()  # 1 + 4 x 9 = 37 channels: steering, then fl, fr, rl, rr
FULL_INPUTS = (*PAPER_INPUTS, *(n for n in SENSORS if n not in PAPER_INPUTS))  # + IMU, wheel speeds, rack, speed: 49
INPUT_SETS: dict[str, tuple[str, ...]] = {
    "full": FULL_INPUTS,
    "paper": PAPER_INPUTS,
    "no-load-cell": tuple(n for n in FULL_INPUTS if "_strut_force_" not in n),
}
DEFAULT_INPUTS = "full"


def input_columns(inputs: str) -> tuple[str, ...]:
    """The columns of input set ``inputs``; ValueError with one line listing the sets for another name."""
    if inputs not in INPUT_SETS:
        raise ValueError(f"unknown input set '{inputs}'; valid: {', '.join(INPUT_SETS)}")
    return INPUT_SETS[inputs]


@dataclass(frozen=True)
class InputSpec:
    """Which frame columns make the inputs and targets, and which identify a run and its time."""

    columns: tuple[str, ...] = PAPER_INPUTS
    targets: tuple[str, ...] = TARGETS
    run_key: str = RUN_KEY
    time_key: str = TIME_KEY

    @property
    def width(self) -> int:
        return len(self.columns)


def input_spec(inputs: str) -> InputSpec:
    """The :class:`InputSpec` of input set ``inputs`` (the networks' x_t)."""
    return InputSpec(columns=input_columns(inputs))


@dataclass(frozen=True)
class Inputs:
    """Model inputs of N samples: x_t and x_{t-1} (N, d) float32, y (N, 4) float32 or None, run codes (N,)."""

    x_t: np.ndarray
    x_prev: np.ndarray
    y: np.ndarray | None
    run_codes: np.ndarray

    def __len__(self) -> int:
        return len(self.x_t)


def check_columns(frames: pd.DataFrame, names: tuple[str, ...], what: str) -> None:
    """Raise ValueError naming the first missing column (and how many are missing)."""
    missing = [n for n in names if n not in frames.columns]
    if missing:
        raise ValueError(f"frames: {what} column {missing[0]!r} missing ({len(missing)} of {len(names)} missing)")


def run_codes(frames: pd.DataFrame, spec: InputSpec = InputSpec()) -> np.ndarray:
    """An int64 code per row, one per run (in order of first appearance)."""
    check_columns(frames, (spec.run_key,), "key")
    codes, _ = pd.factorize(frames[spec.run_key], sort=False)
    return codes.astype(np.int64)


def previous_index(codes: np.ndarray) -> np.ndarray:
    """Row of each sample's predecessor in its own run; a run's first sample points at itself."""
    n = len(codes)
    order = np.argsort(codes, kind="stable")  # runs contiguous, frame order kept inside a run
    prev_sorted = np.empty(n, dtype=np.int64)
    if n:
        prev_sorted[0] = order[0]
        same = codes[order[1:]] == codes[order[:-1]]
        prev_sorted[1:] = np.where(same, order[:-1], order[1:])
    prev = np.empty(n, dtype=np.int64)
    prev[order] = prev_sorted
    return prev


def make_inputs(frames: pd.DataFrame, spec: InputSpec = InputSpec(), require_targets: bool = False) -> Inputs:
    """x_t, x_{t-1} (same run, else x_t), run codes and, with ``require_targets`` (training), the targets (else None:
    prediction never reads them)."""
    check_columns(frames, spec.columns, "input")
    codes = run_codes(frames, spec)
    prev = previous_index(codes)
    if spec.time_key in frames.columns:
        time = frames[spec.time_key].to_numpy(dtype=np.float64)
        later = np.arange(len(codes)) != prev
        if np.any(time[later] <= time[prev[later]]):
            row = int(np.flatnonzero(later & (time <= time[prev]))[0])
            raise ValueError(f"frames: run {frames[spec.run_key].iloc[row]!r} is not in time order at row {row}")
    x = frames.loc[:, list(spec.columns)].to_numpy(dtype=np.float32)
    bad = ~np.isfinite(x)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"frames: input column {spec.columns[c]!r} is not finite at row {r} ({int(bad.sum())} values)")
    if require_targets:
        check_columns(frames, spec.targets, "target")
    y = frames.loc[:, list(spec.targets)].to_numpy(dtype=np.float32) if require_targets else None
    if y is not None and not np.isfinite(y).all():
        raise ValueError(f"frames: a target column is not finite ({int((~np.isfinite(y)).sum())} values)")
    return Inputs(x, x[prev], y, codes)


@dataclass(frozen=True)
class Standardizer:
    """Per-column affine map z = (x - mean) / scale, fitted on training data (scale 1 for constant columns)."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> "Standardizer":
        x64 = np.asarray(x, dtype=np.float64)
        scale = x64.std(axis=0)
        return cls(x64.mean(axis=0), np.where(scale > 1e-12, scale, 1.0))

    def transform(self, x: np.ndarray) -> np.ndarray:
        """float32 z; float32 input is computed in float32 (no float64 copy of a large input)."""
        dtype = np.float32 if np.asarray(x).dtype == np.float32 else np.float64
        return ((x - self.mean.astype(dtype)) / self.scale.astype(dtype)).astype(np.float32, copy=False)

    def inverse(self, z: np.ndarray) -> np.ndarray:
        return z * self.scale + self.mean

    def state(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "scale": self.scale.copy()}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> "Standardizer":
        return cls(np.asarray(state["mean"], dtype=np.float64), np.asarray(state["scale"], dtype=np.float64))
