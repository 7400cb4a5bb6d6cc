"""DBPnet-Cal: the aleatoric head's likelihood, the exact mixture moments, and a fitted model's calibrated std."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from benchmark import metrics
from datagen.schema import TARGETS
from estimators.dbpnet import DBPnet
from estimators.dbpnet_cal import DBPnetCal, heteroscedastic_nll, moment_points, split_heads
from estimators.variational import sample_var


def test_moment_points_give_the_mixture_mean_and_variance_exactly():
    gen = torch.Generator().manual_seed(0)
    out = torch.randn((16, 5, 8), generator=gen, dtype=torch.float64)
    mu, log_var = split_heads(out, -9.0)
    points = moment_points(out, -9.0)
    assert points.shape == (32, 5, 4)
    torch.testing.assert_close(points.mean(dim=0), mu.mean(dim=0))
    mixture_var = (mu - mu.mean(dim=0)).square().mean(dim=0) + log_var.exp().mean(dim=0)
    torch.testing.assert_close(sample_var(points), mixture_var)


def test_log_variance_floor_is_smooth_and_the_cap_keeps_far_inputs_finite():
    raw = torch.tensor([-50.0, -9.0, 0.0, 3.0], dtype=torch.float64)
    _, log_var = split_heads(torch.cat([torch.zeros(4, dtype=torch.float64), raw]).view(1, 1, 8), -9.0)
    assert torch.all(log_var >= -9.0) and log_var[0, 0, 1] > -9.0
    torch.testing.assert_close(log_var[0, 0, 2:], raw[2:], atol=1e-3, rtol=0)
    far = torch.full((1, 1, 8), 1e4, dtype=torch.float32)  # an input far outside the training data
    points = moment_points(far, -9.0)
    assert torch.isfinite(points).all() and torch.isfinite(sample_var(points)).all()


def test_gaussian_nll_matches_torch_and_beta_nll_reweights_by_the_detached_variance():
    gen = torch.Generator().manual_seed(1)
    mu = torch.randn((3, 7, 4), generator=gen, dtype=torch.float64, requires_grad=True)
    log_var = torch.randn((3, 7, 4), generator=gen, dtype=torch.float64)
    y = torch.randn((7, 4), generator=gen, dtype=torch.float64)
    ours = heteroscedastic_nll(mu, log_var, y, 0.0)
    ref = F.gaussian_nll_loss(mu, y.expand_as(mu), log_var.exp(), reduction="none").sum(dim=-1).mean(dim=0)
    torch.testing.assert_close(ours, ref)  # torch leaves out the constant log(2 pi) / 2 too
    (g0,) = torch.autograd.grad(ours.sum(), mu)
    (g1,) = torch.autograd.grad(heteroscedastic_nll(mu, log_var, y, 0.5).sum(), mu)
    torch.testing.assert_close(g1, g0 * torch.exp(0.5 * log_var))  # the mean's gradient scaled by var^beta


def test_unknown_likelihood_is_one_line():
    with pytest.raises(ValueError, match="unknown likelihood 'student'"):
        DBPnetCal(likelihood="student")


@pytest.mark.slow
def test_aleatoric_head_widens_dbpnets_epistemic_intervals(fit_simulated, simulated_frames):
    """The paper's DBPnet covers far less than 90 % with its epistemic spread; the aleatoric head and validation
    scaling bring the 90 % interval of the validation runs close to nominal (variance scaling fits the NLL, not
    the coverage, hence the tolerance)."""
    _, val = simulated_frames
    truth = val[list(TARGETS)].to_numpy()
    raw = fit_simulated(DBPnetCal, max_epochs=12, seed=3, calibrate=False)
    cal = fit_simulated(DBPnetCal, max_epochs=12, seed=3)
    paper = fit_simulated(DBPnet, max_epochs=12, seed=3)
    cov = {name: metrics.coverage(truth, p.mean, p.std, 0.90)[0]
           for name, p in (("raw", raw.predict(val)), ("cal", cal.predict(val)), ("paper", paper.predict(val)))}
    assert cov["paper"] < cov["raw"], cov
    assert cov["cal"] == pytest.approx(0.90, abs=0.06), cov
    np.testing.assert_allclose(cal.predict(val).mean, raw.predict(val).mean)  # calibration leaves the mean alone
    assert math.isfinite(float(cal.calibrator_.factor.mean()))
