"""DBPnet-Cal: the aleatoric head's likelihoods (Gaussian, beta-NLL, Student-t), the exact mixture moments, the
validation split between early stopping and calibration, and a fitted model's calibrated std."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
import torch
from scipy import stats
from torch import nn
from torch.nn import functional as F

from benchmark import metrics
from datagen.schema import RUN_KEY, TARGETS, VEHICLE_KEY
from estimators.base import Estimator
from estimators.calibration import GaussianPredictive
from estimators.dbpnet import DBPnet
from estimators.dbpnet_cal import DBPnetCal, heteroscedastic_nll, moment_points, split_heads, split_validation_runs, student_t_nll, variance_factor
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


def test_student_t_nll_is_the_t_density_and_its_moment_points_carry_the_t_variance():
    gen = torch.Generator().manual_seed(2)
    out = torch.randn((3, 7, 8), generator=gen, dtype=torch.float64)
    y = torch.randn((7, 4), generator=gen, dtype=torch.float64)
    mu, log_var = split_heads(out, -9.0)
    ref = -stats.t.logpdf(y.numpy(), 5.0, mu.numpy(), np.exp(0.5 * log_var.numpy())).sum(axis=-1).mean(axis=0)
    np.testing.assert_allclose(student_t_nll(mu, log_var, y, 5.0).numpy(), ref, rtol=1e-10)
    assert variance_factor("student-t", 5.0) == pytest.approx(5.0 / 3.0) and variance_factor("gaussian", 5.0) == 1.0
    points = moment_points(out, -9.0, variance_factor("student-t", 5.0))
    mixture_var = (mu - mu.mean(dim=0)).square().mean(dim=0) + 5.0 / 3.0 * log_var.exp().mean(dim=0)
    torch.testing.assert_close(sample_var(points), mixture_var)


def test_nu_must_exceed_two_so_the_t_variance_exists():
    with pytest.raises(ValueError, match="nu must exceed 2"):
        DBPnetCal(likelihood="student-t", nu=2.0)


def _heavy_tailed(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Features [x, |x|] and four targets y = 2x + (0.1 + 0.4|x|) t_3 (heteroscedastic, heavy-tailed noise)."""
    gen = torch.Generator().manual_seed(seed)
    x = 2.0 * torch.rand((n, 1), generator=gen, dtype=torch.float64) - 1.0
    chi2 = torch.randn((n, 4, 3), generator=gen, dtype=torch.float64).square().sum(dim=-1)
    t3 = torch.randn((n, 4), generator=gen, dtype=torch.float64) / torch.sqrt(chi2 / 3.0)
    return torch.cat([x, x.abs()], dim=1), 2.0 * x + (0.1 + 0.4 * x.abs()) * t3


def _fit_head(likelihood: str, x: torch.Tensor, y: torch.Tensor) -> nn.Module:
    """A linear aleatoric head (location and log scale per target) fitted by Adam on the likelihood's NLL."""
    torch.manual_seed(0)
    net = nn.Linear(2, 8).double()
    optimiser = torch.optim.Adam(net.parameters(), lr=0.05)
    for _ in range(100):
        mu, log_var = split_heads(net(x).unsqueeze(0), -9.0)
        nll = student_t_nll(mu, log_var, y, 5.0) if likelihood == "student-t" else heteroscedastic_nll(mu, log_var, y, 0.0)
        optimiser.zero_grad()
        nll.mean().backward()
        optimiser.step()
    return net


def test_student_t_head_scores_and_calibrates_better_than_the_gaussian_on_heavy_tailed_noise(one_torch_thread):
    """On t_3 noise the t head's own predictive density has a much better held-out log score, and the Gaussian
    intervals of its std (what the benchmark reads) are closer to nominal over all levels (ECE): the Gaussian head
    inflates its variance to fit the tails, so its central intervals over-cover."""
    x, y = _heavy_tailed(1500, 0)
    x_test, y_test = _heavy_tailed(5000, 1)
    scores = {}
    for likelihood in ("gaussian", "student-t"):
        head = _fit_head(likelihood, x, y)
        with torch.no_grad():
            out = head(x_test).unsqueeze(0)
            mu, log_var = split_heads(out, -9.0)
            if likelihood == "student-t":
                log_score = float(student_t_nll(mu, log_var, y_test, 5.0).mean()) / 4
            else:
                log_score = float(heteroscedastic_nll(mu, log_var, y_test, 0.0).mean()) / 4 + 0.5 * math.log(2.0 * math.pi)
            points = moment_points(out, -9.0, variance_factor(likelihood, 5.0))
            mean, std = points.mean(dim=0).numpy(), sample_var(points).sqrt().numpy()
        scores[likelihood] = (log_score, metrics.ece(y_test.numpy(), GaussianPredictive(mean, std)), metrics.rmse(y_test.numpy(), mean))
    (g_log, g_ece, g_rmse), (t_log, t_ece, t_rmse) = scores["gaussian"], scores["student-t"]
    assert t_log < g_log - 0.1, scores
    assert t_ece < g_ece, scores
    assert t_rmse <= g_rmse * 1.01, scores


def test_validation_runs_are_dealt_half_and_half_per_vehicle_and_scenario_from_the_seed():
    runs = [(f"{s}/{v}/{k}", v, s) for v in ("a", "b", "c") for s in ("lane", "brake") for k in range(3)]
    val = pd.DataFrame([{RUN_KEY: r, VEHICLE_KEY: v, "scenario": s} for r, v, s in runs for _ in range(2)])
    split = split_validation_runs(val, 0)
    assert set(split.early_stopping).isdisjoint(split.calibration) and not split.shared
    assert set(split.early_stopping) | set(split.calibration) == {r for r, _, _ in runs}
    assert len(split.early_stopping) == len(split.calibration) == 9  # odd strata alternate which side gets the extra run
    for v in ("a", "b", "c"):
        for s in ("lane", "brake"):
            stratum = {r for r, rv, rs in runs if (rv, rs) == (v, s)}
            assert stratum & set(split.early_stopping) and stratum & set(split.calibration)
    assert split_validation_runs(val.sample(frac=1.0, random_state=1), 0) == split  # row order does not matter
    assert any(split_validation_runs(val, seed) != split for seed in range(1, 5))
    one = split_validation_runs(val[val[RUN_KEY] == runs[0][0]], 0)
    assert one.shared and one.calibration == (runs[0][0],)


def _with_offset(frames: pd.DataFrame, runs: tuple[str, ...], offset_N: np.ndarray) -> pd.DataFrame:
    """A copy of ``frames`` whose targets in ``runs`` are moved by ``offset_N`` (one value per row)."""
    out = frames.copy()
    rows = out[RUN_KEY].astype(str).isin(runs).to_numpy()
    out.loc[rows, list(TARGETS)] = out.loc[rows, list(TARGETS)].to_numpy() + offset_N[rows, None]
    return out


FAST_CAL = {"max_epochs": 1, "hidden": (16, 16), "dpc_hidden": 16, "dpc_dim": 8, "predict_samples": 8, "val_samples": 2}


def test_the_scale_is_fitted_on_the_held_out_runs_and_early_stopping_sees_only_its_own(fit_simulated, small_frames, tmp_path):
    """Moving the truths of the early-stopping runs changes the validation curve but not the scale; moving those of
    the calibration runs changes the scale but not the curve (one epoch, so the kept weights are the same)."""
    train, val = small_frames
    base = fit_simulated(DBPnetCal, train, val, **FAST_CAL)
    split = base.val_split_
    assert split is not None and not split.shared and set(split.early_stopping).isdisjoint(split.calibration)
    assert base.calibrator_.runs == len(split.calibration)
    offset = np.random.default_rng(0).normal(0.0, 3000.0, len(val))
    stop_moved = fit_simulated(DBPnetCal, train, _with_offset(val, split.early_stopping, offset), **FAST_CAL)
    cal_moved = fit_simulated(DBPnetCal, train, _with_offset(val, split.calibration, offset), **FAST_CAL)
    assert stop_moved.val_split_ == cal_moved.val_split_ == split
    np.testing.assert_array_equal(stop_moved.calibrator_.factor, base.calibrator_.factor)
    assert stop_moved.fit_record_.val_rmse_N != base.fit_record_.val_rmse_N
    assert np.all(cal_moved.calibrator_.factor > 1.5 * base.calibrator_.factor)
    assert cal_moved.fit_record_.val_rmse_N == base.fit_record_.val_rmse_N
    loaded = Estimator.load(base.save(tmp_path / "model.pt"))
    assert loaded.val_split_ == split


def test_a_fitted_student_t_head_serves_the_t_variance_batch_and_online(fit_simulated, small_frames):
    """Point weights (S = 1) and no scaling: std = sqrt(nu / (nu - 2)) s, so the same network read with another nu
    has the same mean and its std in the ratio of the t factors; ``online()`` serves that std too."""
    train, val = small_frames
    est = fit_simulated(DBPnetCal, train, val, likelihood="student-t", bayesian=False, calibrate=False, **FAST_CAL)
    other = DBPnetCal(dataclasses.replace(est.config, nu=3.0))
    other._restore(est._state())
    frames = val.groupby(RUN_KEY, sort=False).head(5)
    pred, pred3 = est.predict(frames), other.predict(frames)
    assert np.isfinite(pred.mean).all() and np.all(pred.std > 0)
    np.testing.assert_allclose(pred3.mean, pred.mean)
    np.testing.assert_allclose(pred3.std / pred.std, math.sqrt(3.0 / (5.0 / 3.0)), rtol=1e-5)
    server = other.online()
    online_std = np.stack([server.update(row)[1] for row in frames.to_dict("records")])
    np.testing.assert_allclose(online_std, pred3.std, rtol=1e-5, atol=1e-6)


class _NormRecording(DBPnetCal):
    """DBPnet-Cal that records the gradient norm each optimiser step sees (after its clipping)."""

    def _before_step(self) -> None:
        super()._before_step()
        grads = [p.grad for p in self.net_.parameters() if p.grad is not None]
        norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
        self.__dict__.setdefault("norms_", []).append(float(norm))


def test_every_step_sees_a_gradient_no_longer_than_clip_norm(fit_simulated, small_frames):
    """``clip_norm`` bounds the gradient of every mini-batch step (the NLL's steps where the learned noise is tiny
    and the error large are what blew DBPnet-Cal up on normal driving); without it the same fit takes longer steps."""
    train, val = small_frames
    norms = {clip: fit_simulated(_NormRecording, train, val, clip_norm=clip, **FAST_CAL).norms_ for clip in (None, 0.05)}
    assert len(norms[None]) == len(norms[0.05]) > 0
    assert max(norms[0.05]) <= 0.05 * (1 + 1e-5)
    assert max(norms[None]) > 0.05
    with pytest.raises(ValueError, match="clip_norm must be positive"):
        DBPnetCal(clip_norm=0.0)
