"""Sample-by-sample serving of any fitted estimator: ``online(estimator).update(row) -> (mean, std)``.

A row is one sample as column name -> value, with the frames' columns (the keys ``run_id``,
``vehicle``, ``time_s`` and the sensor channels); rows of one run come in time order, runs may
interleave. ``update`` returns the wheel loads (4,) in N (fl, fr, rl, rr) and their std (4,), or
None for a deterministic estimator: the same numbers ``estimator.predict`` gives for that row of
the whole run.

The default, :class:`BufferedOnline`, keeps the last ``context_samples(estimator)`` rows of each run
and calls ``predict`` on them, taking the last row's estimate. That is exact for every estimator
whose estimate at t depends only on the run's last ``context_samples`` rows: 2 by default (x_t and
x_{t-1}), an estimator's own ``context_samples`` attribute where it declares one (the LSTM's
window). A stateful filter whose estimate depends on the whole past (the EKF) provides its own
:class:`OnlineEstimator` through an ``_online()`` method instead.

``BufferedOnline`` builds a DataFrame and runs the batch pipeline per sample (milliseconds); every
built-in estimator serves through its own ``_online()`` without one: :class:`RowReader` reads the
row's inputs into a preallocated buffer, :class:`NetOnline` runs a network on the standardised
x_t, x_{t-1} in inference mode (PINN, A-PINN; B-PINN with its S weight sets drawn once), DBPnet
serves its first-chunk draws drawn once (numpy), the LSTM shifts a per-run window, the SLLM solves
the one sample in a compiled kernel (:mod:`suspension_sim.sllm.fast`; sllm-residual adds its MLP),
the static estimator looks up a table.

Every ``update`` checks its sample first: a non-finite input (NaN or inf in a sensor channel or the
time) raises :class:`NonFiniteInputError`, one line naming the run, the column and the time, and
the sample is not used. The run's state is left as it was, so the caller may drop the sample and go
on: the next finite sample gets a finite estimate (a filter predicts across the gap).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import pandas as pd
import torch

from datagen.schema import RUN_KEY, SENSORS, TIME_KEY

DEFAULT_CONTEXT_SAMPLES = 2  # x_t and x_{t-1}: what the shared input pipeline gives a memoryless estimator


class NonFiniteInputError(ValueError):
    """An online sample has a NaN or infinite input; the sample was not used (one line)."""


def check_finite(who: str, row: Mapping[str, Any] | Sequence[float] | np.ndarray, columns: Sequence[str] | None = None) -> None:
    """Raise :class:`NonFiniteInputError` unless every input of ``row`` is a finite number.

    A mapping is checked on ``columns`` (default: the dataset's sensor channels and the time) where
    present; an array or sequence on all its values, named by ``columns`` if given.
    """
    if hasattr(row, "keys"):
        names = columns if columns is not None else _default_columns()
        items = [(n, row[n]) for n in names if n in row]
        where = f"run {row.get(RUN_KEY)!r}" + (f" at time {row[TIME_KEY]!r}" if TIME_KEY in row else "")
    else:
        values = list(np.asarray(row, dtype=np.float64).ravel())
        items = list(zip(columns if columns is not None else (f"[{i}]" for i in range(len(values))), values))
        where = "sample"
    for name, value in items:
        try:
            ok = math.isfinite(float(value))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise NonFiniteInputError(f"{who} online: {where}: input {name!r} is {value!r}, not a finite number; "
                                      "the sample was not used (the run's state is unchanged)")


def _default_columns() -> tuple[str, ...]:
    return (*SENSORS, TIME_KEY)


class Servable(Protocol):
    """What online serving needs of a fitted estimator (:class:`estimators.base.Estimator` has it)."""

    name: str

    def predict(self, frames: pd.DataFrame) -> Any: ...

    def _check_fitted(self) -> None: ...


class OnlineEstimator(Protocol):
    """Serves one fitted estimator sample by sample, for any number of interleaved runs."""

    def update(self, row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray | None]:
        """Wheel-load mean (4,) and std (4,) or None after this row of its run."""

    def reset(self, run_id: str | None = None) -> None:
        """Forget one run (it ended) or, with None, every run."""


def context_samples(estimator: Servable) -> int:
    """Rows of a run the estimate at t depends on: the estimator's ``context_samples``, else 2."""
    n = int(getattr(estimator, "context_samples", DEFAULT_CONTEXT_SAMPLES))
    if n < 1:
        raise ValueError(f"{estimator.name}: context_samples must be >= 1, got {n}")
    return n


class BufferedOnline:
    """Default online serving: the last ``context`` rows per run through ``estimator.predict``."""

    def __init__(self, estimator: Servable, context: int) -> None:
        self.estimator = estimator
        self.context = context
        self._buffers: dict[str, deque[Mapping[str, Any]]] = {}

    def update(self, row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray | None]:
        check_finite(self.estimator.name, row)
        run = str(row[RUN_KEY])
        buffer = self._buffers.get(run)
        if buffer is None:
            buffer = self._buffers[run] = deque(maxlen=self.context)
        buffer.append(dict(row))
        pred = self.estimator.predict(pd.DataFrame(list(buffer)))
        return pred.mean[-1].copy(), None if pred.std is None else pred.std[-1].copy()

    def reset(self, run_id: str | None = None) -> None:
        if run_id is None:
            self._buffers.clear()
        else:
            self._buffers.pop(run_id, None)


class RowReader:
    """One row's input columns into a preallocated buffer (no DataFrame), checked finite with the time.

    The buffer holds what ``frames.loc[:, columns].to_numpy(dtype=dtype)`` gives for that row;
    a non-finite or non-numeric input raises :class:`NonFiniteInputError` (one line) and leaves the
    caller's state alone. The buffer is reused: copy it to keep it.
    """

    def __init__(self, who: str, columns: Sequence[str], dtype: type = np.float32) -> None:
        self.who = who
        self.columns = tuple(columns)
        self.buffer = np.empty(len(self.columns), dtype=dtype)

    def read(self, row: Mapping[str, Any]) -> np.ndarray:
        try:
            self.buffer[:] = [row[c] for c in self.columns]
            ok = bool(np.isfinite(self.buffer).all()) and math.isfinite(float(row.get(TIME_KEY, 0.0)))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            check_finite(self.who, row, (*self.columns, TIME_KEY))  # names the input
            raise NonFiniteInputError(f"{self.who} online: run {row.get(RUN_KEY)!r}: an input overflows {self.buffer.dtype}; "
                                      "the sample was not used (the run's state is unchanged)")
        return self.buffer


NetForward = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t (1, d), x_prev (1, d)) standardised -> (S, 1, 4)


class NetOnline:
    """Serving of a network on standardised (x_t, x_{t-1}): one row in, no DataFrame, inference mode.

    ``estimator`` has ``x_scaler_``, ``y_scaler_``, ``device()`` and ``_std(out)`` (the physics-informed
    networks of :mod:`estimators.training`); ``forward`` maps the standardised x_t, x_{t-1} of one row to
    the S standardised outputs, the same numbers ``predict`` computes for that row. Each run keeps
    its last standardised x_t as the next x_{t-1}; a run's first row uses x_{t-1} = x_t.
    """

    def __init__(self, estimator: Any, forward: NetForward, columns: Sequence[str]) -> None:
        self._est = estimator
        self._forward = forward
        self._reader = RowReader(estimator.name, columns)
        self._x_mean = estimator.x_scaler_.mean.astype(np.float32)  # Standardizer.transform on float32 input
        self._x_scale = estimator.x_scaler_.scale.astype(np.float32)
        self._y_mean, self._y_scale = estimator.y_scaler_.mean, estimator.y_scaler_.scale
        self._device = estimator.device()
        self._prev: dict[object, torch.Tensor] = {}

    def update(self, row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray | None]:
        z = (self._reader.read(row) - self._x_mean) / self._x_scale
        x = torch.from_numpy(z).view(1, -1).to(self._device)
        run = row.get(RUN_KEY)
        x_prev = self._prev.get(run, x)
        with torch.inference_mode():
            out = self._forward(x, x_prev)
            mean = out.mean(dim=0)[0].double().cpu().numpy() * self._y_scale + self._y_mean
            std = self._est._std(out)
        self._prev[run] = x
        return mean, None if std is None else std[0].double().cpu().numpy() * self._y_scale

    def reset(self, run_id: str | None = None) -> None:
        if run_id is None:
            self._prev.clear()
        else:
            self._prev.pop(run_id, None)


def online(estimator: Servable) -> OnlineEstimator:
    """The online server of a fitted estimator: its own ``_online()`` if it has one, else :class:`BufferedOnline`."""
    estimator._check_fitted()
    own = getattr(estimator, "_online", None)
    if own is not None:
        return own()
    return BufferedOnline(estimator, context_samples(estimator))
