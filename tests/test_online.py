"""Online serving (estimators.online): how much of a run's history each estimator's server keeps.

That every estimator's online server reproduces its batch ``predict`` row by row is a check of the
contract (tests/test_estimator_contract.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from estimators.ekf import EKF, EKFOnline
from estimators.lstm import LSTM, LSTMOnline
from estimators.online import DEFAULT_CONTEXT_SAMPLES, BufferedOnline, context_samples, online
from estimators.static import StaticLoad, StaticOnline

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_context_samples_and_servers(small_frames):
    train, _ = small_frames
    static = StaticLoad().fit(train)
    assert context_samples(static) == DEFAULT_CONTEXT_SAMPLES
    assert isinstance(online(static), StaticOnline)
    lstm = LSTM(window=6, hidden_size=8, samples_per_epoch=2000, max_epochs=1).fit(train)
    assert context_samples(lstm) == lstm.window_ == 6
    assert isinstance(online(lstm), LSTMOnline)
    assert isinstance(online(EKF(strut_noise_grid=(1.0,)).fit(train)), EKFOnline)  # a filter serves its own state


def test_context_samples_must_be_positive():
    class Forgetful:
        name = "forgetful"
        context_samples = 0

    with pytest.raises(ValueError, match="context_samples must be >= 1"):
        context_samples(Forgetful())


def test_an_estimator_without_its_own_server_is_served_by_predict_on_its_buffer(small_frames):
    """A plug-in without ``_online`` gets :class:`BufferedOnline`: ``predict`` on the run's last rows."""
    train, val = small_frames

    class Plugin(StaticLoad):  # a subclass that only has predict: no _online of its own
        _online = None

    est = Plugin().fit(train)
    server = online(est)
    assert isinstance(server, BufferedOnline)
    rows = val.head(5)
    got = np.stack([server.update(r)[0] for r in rows.to_dict("records")])
    np.testing.assert_array_equal(got, est.predict(rows).mean)


def test_a_network_subclass_with_its_own_predict_is_served_by_that_predict(small_frames):
    """The fast network server reproduces the base ``predict``; a subclass that changes ``predict`` gets the
    buffered server, so ``online()`` still gives what its ``predict`` gives."""
    from estimators.online import NetOnline
    from estimators.pinn import PINN

    class Shifted(PINN):
        name = "shifted_pinn"

        def predict(self, frames):
            pred = super().predict(frames)
            return type(pred)(pred.mean + 100.0)

    train, val = small_frames
    config = {"max_epochs": 1, "hidden": (8,)}
    assert isinstance(online(PINN(**config).fit(train)), NetOnline)
    est = Shifted(**config).fit(train)
    server = online(est)
    assert isinstance(server, BufferedOnline)
    rows = val.head(5)
    np.testing.assert_allclose(np.stack([server.update(r)[0] for r in rows.to_dict("records")]), est.predict(rows).mean, rtol=1e-6)  # the bound: float32 network, other batch shapes
