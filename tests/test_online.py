"""Online serving (estimators.online): how much of a run's history each estimator's server keeps.

That every estimator's online server reproduces its batch ``predict`` row by row is a check of the
contract (tests/test_estimator_contract.py).
"""

from __future__ import annotations

import pytest

from estimators.ekf import EKF, EKFOnline
from estimators.lstm import LSTM
from estimators.online import DEFAULT_CONTEXT_SAMPLES, BufferedOnline, context_samples, online
from estimators.static import StaticLoad

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_context_samples_and_servers(small_frames):
    train, _ = small_frames
    static = StaticLoad().fit(train)
    assert context_samples(static) == DEFAULT_CONTEXT_SAMPLES
    assert isinstance(online(static), BufferedOnline)
    lstm = LSTM(window=6, hidden_size=8, samples_per_epoch=2000, max_epochs=1).fit(train)
    assert context_samples(lstm) == lstm.window_ == 6
    assert isinstance(online(EKF(strut_noise_grid=(1.0,)).fit(train)), EKFOnline)  # a filter serves its own state


def test_context_samples_must_be_positive():
    class Forgetful:
        name = "forgetful"
        context_samples = 0

    with pytest.raises(ValueError, match="context_samples must be >= 1"):
        context_samples(Forgetful())
