"""DBPnet: NS-Dropout, the DPC encoder, the ablation switches, fit, uncertainty, save/load, online use."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from estimators.bayes import BayesLinear, NSDropout, PointLinear
from estimators.dbpnet import DPC, DBPnet, DBPnetConfig, DBPnetNetwork
from estimators.features import PAPER_INPUTS
from estimators.physics import PhysicsBatch

N_IN = len(PAPER_INPUTS)


@pytest.fixture(scope="module")
def frames(simulated_frames) -> tuple[pd.DataFrame, pd.DataFrame]:
    return simulated_frames


@pytest.fixture(scope="module")
def fitted(fit_simulated) -> DBPnet:
    return fit_simulated(DBPnet, max_epochs=25, seed=7)


@pytest.fixture(scope="module")
def deterministic(frames, fit_simulated) -> DBPnet:
    return fit_simulated(DBPnet, frames[0].iloc[:2000], max_epochs=2, bayesian=False)


def test_ns_dropout_factors_lie_between_one_half_and_one():
    drop = NSDropout(sigma_n=3.0)  # wide noise, so both ends of the range are reached
    h = drop.factors((200, 1000), torch.Generator().manual_seed(0), torch.empty(0))
    assert float(h.min()) > 0.5 and float(h.max()) < 1.0
    assert float(h.min()) < 0.52 and float(h.max()) > 0.98
    assert float(h.mean()) == pytest.approx(0.75, abs=2e-3)  # sigmoid(eps) is symmetric about 1/2
    small = NSDropout(sigma_n=0.5).factors((100000,), torch.Generator().manual_seed(1), torch.empty(0))
    assert float(small.std()) == pytest.approx(0.5 * 0.25 * 0.5, rel=0.1)  # H' = sigmoid'(0) sigma_n / 2
    x = torch.full((4, 8), 2.0)
    y = drop(x, torch.Generator().manual_seed(2))
    assert torch.all((y > 1.0) & (y < 2.0))
    with pytest.raises(ValueError, match="sigma_n"):
        NSDropout(0.0)


def test_dpc_gives_one_gamma_beta_pair_per_hidden_layer_starting_at_identity():
    torch.manual_seed(0)
    dpc = DPC(N_IN, (16, 12, 8), hidden=32, dim=10, activation="relu")
    x, x_prev = torch.randn(5, N_IN), torch.randn(5, N_IN)
    pairs = dpc(x, x_prev)
    assert len(pairs) == 3
    for (gamma, beta), width in zip(pairs, (16, 12, 8), strict=True):
        assert gamma.shape == beta.shape == (5, width)
        assert torch.equal(gamma, torch.ones_like(gamma)) and torch.equal(beta, torch.zeros_like(beta))
    # the zero-initialised head still gets a gradient, so the modulation can leave the identity
    sum(g.sum() + b.sum() for g, b in pairs).backward()
    assert dpc.film.weight.grad.abs().sum() > 0


def test_dpc_at_initialisation_leaves_the_network_unchanged():
    torch.manual_seed(0)
    with_dpc = DBPnetNetwork(N_IN, DBPnetConfig(hidden=(16, 16), bayesian=False))
    without = DBPnetNetwork(N_IN, DBPnetConfig(hidden=(16, 16), bayesian=False, dpc=False))
    without.mlp.load_state_dict(with_dpc.mlp.state_dict())
    x, x_prev = torch.randn(7, N_IN), torch.randn(7, N_IN)
    torch.testing.assert_close(with_dpc(x, x_prev, 1, None), without(x, x_prev, 1, None))


def test_dpc_uses_the_change_since_the_previous_sample():
    torch.manual_seed(0)
    dpc = DPC(N_IN, (8,), hidden=16, dim=4, activation="tanh")
    torch.nn.init.normal_(dpc.film.weight)
    x = torch.randn(3, N_IN)
    still = dpc(x, x)[0][0]
    moving = dpc(x, x + 1.0)[0][0]
    assert not torch.allclose(still, moving)


def test_ablation_switches_change_the_architecture():
    full = DBPnetNetwork(N_IN, DBPnetConfig(hidden=(8, 8)))
    assert isinstance(full.dpc, DPC) and isinstance(full.mlp.dropout, NSDropout)
    assert all(isinstance(layer, BayesLinear) for layer in full.mlp.layers)
    point = DBPnetNetwork(N_IN, DBPnetConfig(hidden=(8, 8), bayesian=False))
    assert point.mlp.dropout is None and all(isinstance(layer, PointLinear) for layer in point.mlp.layers)
    assert float(point.mlp.kl()) == 0.0 and not point.mlp.stochastic
    assert DBPnetNetwork(N_IN, DBPnetConfig(hidden=(8, 8), dpc=False)).dpc is None


def test_physics_loss_switch(frames, quarter_car_physics):
    calls: list[int] = []

    def counting(batch: PhysicsBatch) -> torch.Tensor:
        calls.append(len(batch))
        return quarter_car_physics(batch)

    train, _ = frames
    part = train.iloc[:600]
    DBPnet(max_epochs=1, hidden=(8, 8)).fit(part, physics=counting)
    assert sum(calls) == len(part)
    calls.clear()
    DBPnet(max_epochs=1, hidden=(8, 8), physics_loss=False).fit(part, physics=counting)
    assert calls == []


def test_dbpnet_beats_the_static_load_by_a_clear_margin(frames, fitted, rmse, mean_load_rmse):
    _, val = frames
    pred = fitted.predict(val)
    assert rmse(pred.mean, val) < 0.3 * mean_load_rmse
    assert np.all(pred.std > 0.0)


def test_predictive_std_grows_far_outside_the_training_data(frames, fitted):
    train, _ = frames
    inside = train.iloc[:2000]
    outside = inside.copy()
    scale = fitted.x_scaler_.scale
    for j, name in enumerate(fitted.input_spec().columns):
        outside[name] = outside[name] + 8.0 * scale[j]  # eight training stds away on every channel
    std_in = fitted.predict(inside).std.mean()
    std_out = fitted.predict(outside).std.mean()
    assert std_out > 3.0 * std_in


def test_no_bayesian_ablation_is_deterministic(frames, deterministic):
    assert deterministic.predict(frames[1]).std is None


def test_online_takes_an_array_row_and_restarts_after_reset(frames, deterministic):
    """Deterministic ablation: after ``reset()`` a row in ``spec.columns`` order starts a run (x_prev = x_t)."""
    val, est = frames[1], deterministic
    runs = val.groupby("run_id", sort=False).head(30)  # two runs, 30 rows each, one after the other
    online = est.online()
    for _, row in runs.iterrows():
        online.update(row)
    online.reset()
    first = online.update(runs.iloc[5][list(est.input_spec().columns)].to_numpy())[0]  # after reset: x_prev = x_t
    alone = est.predict(runs.iloc[5:6]).mean[0]
    np.testing.assert_allclose(first, alone, rtol=1e-5, atol=1e-3)


def test_online_bayesian_update_gives_predicts_first_chunk_draws(frames, fitted):
    """Online serves the S weight sets and NS-Dropout factors ``predict`` draws for its first chunk: the same
    mean and std per row (float32 rounding), not just the same distribution; a second server replays them."""
    _, val = frames
    rows = val.groupby("run_id", sort=False).head(20)  # two runs, one after the other
    pred = fitted.predict(rows)
    records = rows.to_dict("records")
    out = [fitted.online().update(row) for row in records[:1]] + [fitted.online().update(row) for row in records[:1]]
    np.testing.assert_array_equal(out[0][0], out[1][0])
    online = fitted.online()
    out = [online.update(row) for row in records]
    means, stds = np.array([m for m, _ in out]), np.array([s for _, s in out])
    assert np.all(stds > 0.0)
    np.testing.assert_allclose(means, pred.mean, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(stds, pred.std, rtol=1e-4, atol=1e-3)


def test_prediction_fast_path_is_the_same_model_for_a_single_row():
    """Shared NS-Dropout factors folded into the next layer draw the same numbers as per-row factors for one row."""
    torch.manual_seed(0)
    net = DBPnetNetwork(N_IN, DBPnetConfig(hidden=(16, 16, 16)))
    torch.nn.init.normal_(net.dpc.film.weight, std=0.1)
    x, x_prev = torch.randn(1, N_IN), torch.randn(1, N_IN)
    with torch.no_grad():
        fast = net(x, x_prev, 64, torch.Generator().manual_seed(3), "batch")
    with torch.enable_grad():
        plain = net(x, x_prev, 64, torch.Generator().manual_seed(3), "train")
    torch.testing.assert_close(fast, plain.detach(), rtol=1e-5, atol=1e-5)
    assert float(plain.detach().std(dim=0).min()) > 0.0


@pytest.mark.parametrize("mode", ["batch", "local"])
def test_prediction_fast_paths_keep_each_rows_predictive_distribution(mode):
    torch.manual_seed(0)
    net = DBPnetNetwork(N_IN, DBPnetConfig(hidden=(16, 16), rho0=-3.0, ns_sigma=2.0))
    torch.nn.init.normal_(net.dpc.film.weight, std=0.1)
    x = torch.randn(3, N_IN)
    with torch.no_grad():
        fast = torch.cat([net(x, x, 500, torch.Generator().manual_seed(k), mode) for k in range(8)])
        plain = torch.cat([net(x, x, 500, torch.Generator().manual_seed(100 + k), "train") for k in range(8)])
    n = fast.shape[0]
    se = plain.std(dim=0) / n**0.5
    assert torch.all((fast.mean(dim=0) - plain.mean(dim=0)).abs() < 5 * 2**0.5 * se)
    torch.testing.assert_close(fast.std(dim=0), plain.std(dim=0), rtol=0.1, atol=0.0)
    with pytest.raises(ValueError, match="unknown mode"):
        net(x, x, 2, None, "fast")
