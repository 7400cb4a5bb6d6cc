"""The LSTM (estimators.lstm): causal windows inside one run, accuracy, exact save/load."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from estimators.features import make_inputs
from estimators.lstm import LSTM, _Data
from estimators.static import StaticLoad

pytestmark = pytest.mark.usefixtures("one_torch_thread")


SMALL = dict(window=15, hidden_size=32, samples_per_epoch=4000, max_epochs=12,
             max_minutes=1.0, lr=1e-2)


@pytest.fixture(scope="module")
def fitted(simulated_frames) -> tuple[LSTM, pd.DataFrame, pd.DataFrame]:
    train, val = simulated_frames
    return LSTM(**SMALL).fit(train, val), train, val


def _interleaved(frames: pd.DataFrame) -> pd.DataFrame:
    """The rows of all runs interleaved (each run keeps its time order)."""
    rank = frames.groupby("run_id").cumcount()
    return frames.iloc[np.argsort(rank.to_numpy(), kind="stable")]


def _window_rows(run_ids: np.ndarray, length: int) -> np.ndarray:
    """(N, length) frame rows of each row's window, by brute force: its run's last ``length`` rows, the first repeated."""
    index = np.empty((len(run_ids), length), dtype=np.int64)
    for i, run in enumerate(run_ids):
        own = np.flatnonzero(run_ids[: i + 1] == run)
        index[i] = own[np.maximum(np.arange(len(own) - length, len(own)), 0)]
    return index


def test_windows_are_the_runs_own_past_rows(simulated_frames):
    _, val = simulated_frames
    frames = _interleaved(val)
    inputs = make_inputs(frames)
    data = _Data.build(inputs.x_t, None, inputs.run_codes)
    rows = np.arange(len(frames))
    expected = inputs.x_t[_window_rows(frames["run_id"].to_numpy(), 7)]  # in frame order
    np.testing.assert_array_equal(data.windows(rows, 7)[np.argsort(data.order)], expected)


def test_beats_the_static_load(fitted, rmse):
    lstm, train, val = fitted
    assert rmse(lstm.predict(val).mean, val) < 0.3 * rmse(StaticLoad().fit(train).predict(val).mean, val)
    assert (lstm.window_, lstm.hidden_) == (SMALL["window"], SMALL["hidden_size"]) and lstm.context_samples == lstm.window_


def test_predictions_are_causal_and_never_cross_runs(fitted):
    lstm, _, val = fitted
    runs = list(val["run_id"].unique())
    alone = val[val["run_id"] == runs[0]].reset_index(drop=True)
    mixed = _interleaved(val)
    in_mixed = lstm.predict(mixed).mean[(mixed["run_id"] == runs[0]).to_numpy()]
    np.testing.assert_allclose(in_mixed, lstm.predict(alone).mean, rtol=1e-5, atol=1e-3)
    cut = len(alone) // 2
    changed = alone.copy()
    changed.iloc[cut:, changed.columns.get_loc("fl_strut_force_N")] += 5000.0  # the future of sample cut - 1
    np.testing.assert_allclose(lstm.predict(changed).mean[:cut], lstm.predict(alone).mean[:cut], rtol=1e-5, atol=1e-3)


def test_same_seed_same_model(simulated_frames):
    train, val = simulated_frames
    small = dict(SMALL, window=5, hidden_size=8, max_epochs=2)
    a, b = LSTM(**small).fit(train, val), LSTM(**small).fit(train, val)
    np.testing.assert_array_equal(a.predict(val).mean, b.predict(val).mean)
