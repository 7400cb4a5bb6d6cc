"""sllm-residual (estimators.sllm_residual): the SLLM plus a learned correction, with an input-dependent std."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from datagen.schema import TARGETS
from estimators.sllm import SLLMEstimator
from estimators.sllm_residual import SLLMResidual
from suspension_sim.mjcf import CORNERS

pytestmark = pytest.mark.usefixtures("one_torch_thread")

STRUT_GAIN = 1.1  # a load cell reading 10 % high: the SLLM, which trusts it, is biased; the correction can learn it


def _miscalibrated(frames: pd.DataFrame) -> pd.DataFrame:
    out = frames.copy()
    for corner in CORNERS:
        out[f"{corner}_strut_force_N"] = (out[f"{corner}_strut_force_N"] * STRUT_GAIN).astype(np.float32)
    return out


@pytest.fixture(scope="module")
def biased(simulated_frames) -> tuple[pd.DataFrame, pd.DataFrame]:
    train, val = simulated_frames
    return _miscalibrated(train), _miscalibrated(val)


def test_beats_the_sllm_where_the_sllm_has_a_systematic_bias(biased, rmse):
    train, val = biased
    sllm = rmse(SLLMEstimator().fit(train).predict(val).mean, val)
    position = train.groupby("run_id", sort=False).cumcount() / train.groupby("run_id", sort=False)["run_id"].transform("size")
    early = (position < 0.75).to_numpy()  # the last quarter of every training run for early stopping; val is held out
    est = SLLMResidual(max_epochs=30, patience=4, hidden=(32, 32)).fit(train[early], train[~early])
    pred = est.predict(val)
    assert rmse(pred.mean, val) < 0.6 * sllm
    err = pred.mean - val[list(TARGETS)].to_numpy()
    assert pred.std.shape == pred.mean.shape and (pred.std > 0).all()
    assert 0.3 < np.mean(np.abs(err) < 1.645 * pred.std) <= 1.0  # the errors' size (nominal 0.9; aleatoric only: overconfident)
    assert est.fit_record_.stop_reason in ("converged", "epoch_budget")


def test_refuses_a_physics_loss(small_frames):
    with pytest.raises(ValueError, match="physics_loss must be False"):
        SLLMResidual(physics_loss=True, max_epochs=1).fit(*small_frames)
