"""LSTM (Ip et al. 2021 in the paper): sequence-to-one regression of the wheel loads on a causal window.

For the sample at t the network reads the standardised inputs x of the config's input set (:mod:`estimators.features`)
of its run's last W samples, ``x_{t-W+1} .. x_t`` (a run's first sample repeated before its start;
never another run's samples), and maps the last hidden state to the four loads::

    h_k, c_k = LSTM(x_k, h_{k-1}, c_{k-1}),   k = t-W+1 .. t,   h, c start at 0
    u~_t = W_o h_t + b_o        (standardised loads; de-standardised with the training targets)

trained with Adam on the mean squared error of the standardised loads (gradient norm clipped).

One network of window ``window`` and ``hidden_size`` units trains for up to ``max_epochs`` epochs with
early stopping on the validation RMSE after ``patience`` epochs (the best epoch's weights are kept;
:class:`estimators.training.EpochMonitor`, whose learning curve is ``fit_record_``). ``max_minutes`` is
a wall-clock safety net (stop reason ``time_cap``); the epochs are otherwise bound by counts, not by the
clock, so a fit that converges or uses its epoch budget is bit-reproducible (``threads`` torch threads).
The window, hidden size and learning rate are chosen by the benchmark's hyperparameter search on
validation, the same for every learned estimator (:mod:`benchmark.search`). An epoch is ``samples_per_epoch`` windows drawn without replacement (all of them when
there are fewer). Validation frames are ``val`` when given, else every fifth training run (the last
run when there are fewer than five; the training runs themselves when there is only one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import torch
from torch import nn

from datagen.schema import RUN_KEY
from estimators.base import Estimator, EstimatorConfig, FitRecord, Prediction, ProgressFn, register
from estimators.features import Inputs, Standardizer, make_inputs
from estimators.online import RowReader
from estimators.training import CURVE_TRAIN_ROWS, EpochMonitor, torch_threads

PREDICT_CHUNK_ROWS = 4096


@dataclass(frozen=True)
class LSTMConfig(EstimatorConfig):
    """Window, hidden size, optimiser and budget."""

    window: int = 20  # samples (200 ms at 100 Hz)
    hidden_size: int = 64
    lr: float = 3e-3
    batch_size: int = 256
    clip_norm: float = 1.0
    samples_per_epoch: int = 50_000
    max_epochs: int = 30
    max_minutes: float = 10.0  # wall-clock safety net (stop reason ``time_cap``); the budget is max_epochs
    patience: int = 12  # epochs without a better validation RMSE before stopping (``converged``; 4 stopped 5 % short)
    val_max_rows: int = 20_000  # validation subset (fixed by the seed)
    threads: int = 1  # torch threads of the fit (the result depends on the count, not on the machine's load)


class LSTMNet(nn.Module):
    """One LSTM layer and a linear head on the last hidden state."""

    def __init__(self, n_in: int, hidden: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(n_in, hidden, batch_first=True)
        self.head = nn.Linear(hidden, 4)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, W, d) -> (B, 4)
        out, _ = self.lstm(x)
        return self.head(out[:, -1])


@dataclass
class _Trial:
    """The network being trained: its network, optimiser and settings."""

    window: int
    hidden: int
    net: LSTMNet
    opt: torch.optim.Optimizer


@dataclass(frozen=True)
class _Data:
    """Standardised inputs (N, d) and targets (N, 4) with each run's rows contiguous and in time order.

    ``order`` maps these rows back to the frames' rows, ``first`` is the row of each row's run start:
    the window of row r is rows ``max(r - W + 1 + k, first[r])``, k = 0 .. W-1, gathered per batch
    (no (N, W) index is stored, which would take N W 8 bytes for every window length).
    """

    x: np.ndarray
    y: np.ndarray | None
    order: np.ndarray
    first: np.ndarray

    @classmethod
    def build(cls, x: np.ndarray, y: np.ndarray | None, codes: np.ndarray) -> "_Data":
        order = np.argsort(codes, kind="stable")
        sorted_codes = codes[order]
        start = np.ones(len(order), dtype=bool)
        start[1:] = sorted_codes[1:] != sorted_codes[:-1]
        first = np.maximum.accumulate(np.where(start, np.arange(len(order)), 0))
        return cls(x[order], None if y is None else y[order], order, first)

    def windows(self, rows: np.ndarray, length: int) -> np.ndarray:
        """(len(rows), length, d) inputs, oldest first."""
        index = np.maximum(rows[:, None] + np.arange(1 - length, 1), self.first[rows][:, None])
        return self.x[index]


@register
class LSTM(Estimator):
    """Sequence-to-one LSTM over a causal window (module docstring); deterministic."""

    name: ClassVar[str] = "lstm"
    config_class: ClassVar[type[EstimatorConfig]] = LSTMConfig
    config: LSTMConfig

    @property
    def context_samples(self) -> int:
        """Rows of a run the estimate at t depends on: the window (for :mod:`estimators.online`)."""
        self._check_fitted()
        return self.window_

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None) -> "LSTM":
        """Train the network with early stopping on the validation RMSE (module docstring)."""
        with torch_threads(self.config.threads):
            return self._fit(train, val, progress)

    def _fit(self, train: pd.DataFrame, val: pd.DataFrame | None, progress: ProgressFn | None) -> "LSTM":
        cfg = self.config
        self.check_applicable()
        if cfg.window < 1 or cfg.hidden_size < 1:
            raise ValueError(f"lstm: window and hidden_size must be at least 1, got {cfg.window} and {cfg.hidden_size}")
        monitor = EpochMonitor(cfg.max_epochs, cfg.patience, cfg.max_minutes, validation=True)
        rng = np.random.default_rng(cfg.seed)
        train, val = _validation(train, val)
        spec = self.input_spec()
        inputs = make_inputs(train, spec, require_targets=True)
        self.x_scaler_ = Standardizer.fit(inputs.x_t)
        self.y_scaler_ = Standardizer.fit(inputs.y)
        data, val_data = self._data(inputs), self._data(make_inputs(val, spec, require_targets=True))
        del inputs  # x_t and x_{t-1}: the standardised copy in data is all training needs
        val_rows = np.sort(rng.permutation(len(val_data.x))[: cfg.val_max_rows])
        best = self._trial(cfg.window, cfg.hidden_size, data.x.shape[1])
        train_rows = np.sort(rng.permutation(len(data.x))[:CURVE_TRAIN_ROWS])
        while monitor.stop_reason is None:
            loss, cut = self._train_epoch(best, data, rng, cfg.samples_per_epoch, monitor)
            monitor.end_epoch(loss, self._val_rmse(best, data, train_rows), self._val_rmse(best, val_data, val_rows), cfg.lr,
                              best.net.state_dict, cut)
            if progress is not None:
                progress(monitor.progress(self.name, cfg.lr))
        if monitor.best_state is None:
            raise RuntimeError("lstm: training diverged (the validation RMSE is not finite)")
        best.net.load_state_dict(monitor.best_state)
        self.window_, self.hidden_ = best.window, best.hidden
        self.net_ = best.net.eval()
        self.fit_record_ = monitor.record()
        return self

    # --- training helpers -----------------------------------------------------------------

    def _data(self, inputs: Inputs) -> _Data:
        y = None if inputs.y is None else self.y_scaler_.transform(inputs.y)
        return _Data.build(self.x_scaler_.transform(inputs.x_t), y, inputs.run_codes)

    def _trial(self, window: int, hidden: int, n_in: int) -> _Trial:
        torch.manual_seed(self.config.seed)
        net = LSTMNet(n_in, hidden).to(self.device())
        return _Trial(window, hidden, net, torch.optim.Adam(net.parameters(), lr=self.config.lr))

    def _train_epoch(self, trial: _Trial, data: _Data, rng: np.random.Generator, samples: int,
                     monitor: EpochMonitor) -> tuple[float, bool]:
        """One pass over ``samples`` windows drawn without replacement; mean loss and whether the time cap cut it short."""
        cfg, dev = self.config, self.device()
        rows = rng.permutation(len(data.x))[:samples]
        trial.net.train()
        total, count = 0.0, 0
        for b in range(0, len(rows), cfg.batch_size):
            batch = rows[b:b + cfg.batch_size]
            x = torch.from_numpy(data.windows(batch, trial.window)).to(dev)
            y = torch.from_numpy(data.y[batch]).to(dev)
            loss = torch.mean((trial.net(x) - y) ** 2)
            trial.opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(trial.net.parameters(), cfg.clip_norm)
            trial.opt.step()
            total += float(loss.detach()) * len(batch)
            count += len(batch)
            if monitor.out_of_time():
                break
        trial.net.eval()
        return total / max(count, 1), count < len(rows)

    def _val_rmse(self, trial: _Trial, data: _Data, rows: np.ndarray) -> float:
        pred = self._forward(trial.net, trial.window, data, rows)
        truth = self.y_scaler_.inverse(data.y[rows])
        return float(np.sqrt(np.mean((pred - truth) ** 2)))

    @torch.no_grad()
    def _forward(self, net: LSTMNet, window: int, data: _Data, rows: np.ndarray) -> np.ndarray:
        """Loads (len(rows), 4) in N of ``data``'s rows ``rows``."""
        dev = self.device()
        out = np.empty((len(rows), 4), dtype=np.float64)
        for b in range(0, len(rows), PREDICT_CHUNK_ROWS):
            chunk = rows[b:b + PREDICT_CHUNK_ROWS]
            z = net(torch.from_numpy(data.windows(chunk, window)).to(dev))
            out[b:b + len(chunk)] = self.y_scaler_.inverse(z.cpu().numpy().astype(np.float64))
        return out

    # --- protocol -------------------------------------------------------------------------

    def predict(self, frames: pd.DataFrame) -> Prediction:
        self._check_fitted()
        data = self._data(make_inputs(frames, self.input_spec()))
        out = np.empty((len(data.x), 4))
        out[data.order] = self._forward(self.net_, self.window_, data, np.arange(len(data.x)))
        return Prediction(out)

    def _online(self) -> "LSTMOnline":
        """The hook of :func:`estimators.online.online`: one row at a time, no DataFrame."""
        return LSTMOnline(self)

    def _state(self) -> dict[str, Any]:
        return {"window": self.window_, "hidden": self.hidden_, "net": {k: v.cpu() for k, v in self.net_.state_dict().items()},
                "x_scaler": self.x_scaler_.state(), "y_scaler": self.y_scaler_.state(),
                "fit_record": self.fit_record_.to_dict()}

    def _restore(self, state: dict[str, Any]) -> None:
        self.x_scaler_ = Standardizer.from_state(state["x_scaler"])
        self.y_scaler_ = Standardizer.from_state(state["y_scaler"])
        self.window_, self.hidden_ = int(state["window"]), int(state["hidden"])
        net = LSTMNet(len(self.x_scaler_.mean), self.hidden_)
        net.load_state_dict(state["net"])
        self.net_ = net.to(self.device()).eval()
        self.fit_record_ = FitRecord.from_dict(state["fit_record"])


class LSTMOnline:
    """Each run's last W standardised rows in its own (W, d) window, shifted by one row per sample.

    A run's first row fills the whole window (its first sample repeated before its start, as in
    ``predict``); the network then reads the (1, W, d) window in inference mode.
    """

    def __init__(self, estimator: LSTM) -> None:
        self._est = estimator
        self._reader = RowReader(estimator.name, estimator.input_spec().columns)
        self._x_mean = estimator.x_scaler_.mean.astype(np.float32)  # Standardizer.transform on float32 input
        self._x_scale = estimator.x_scaler_.scale.astype(np.float32)
        self._device = estimator.device()
        self._windows: dict[object, np.ndarray] = {}

    def update(self, row: Any) -> tuple[np.ndarray, None]:
        z = (self._reader.read(row) - self._x_mean) / self._x_scale
        run = row.get(RUN_KEY)
        window = self._windows.get(run)
        if window is None:
            window = self._windows[run] = np.repeat(z[None], self._est.window_, axis=0)
        else:
            window[:-1] = window[1:]
            window[-1] = z
        with torch.inference_mode():
            out = self._est.net_(torch.from_numpy(window).unsqueeze(0).to(self._device))
        return self._est.y_scaler_.inverse(out[0].cpu().numpy().astype(np.float64)), None

    def reset(self, run_id: str | None = None) -> None:
        if run_id is None:
            self._windows.clear()
        else:
            self._windows.pop(run_id, None)


def _validation(train: pd.DataFrame, val: pd.DataFrame | None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(training, validation) frames: ``val`` if given, else every fifth training run held out (module docstring)."""
    if val is not None:
        return train, val
    runs = pd.unique(train[RUN_KEY])
    if len(runs) < 2:
        return train, train
    held = set(runs[4::5]) or {runs[-1]}
    mask = train[RUN_KEY].isin(held).to_numpy()
    return train[~mask], train[mask]
