"""PINN and what every physics-informed estimator shares: the physics loss, budget, progress, early stopping."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import torch

from estimators.base import TrainingProgress
from estimators.physics import PhysicsBatch, PhysicsUndefinedError, physics_loads
from estimators.pinn import PINN
from estimators.vehicles import vehicle


@pytest.fixture(scope="module")
def frames(simulated_frames) -> tuple[pd.DataFrame, pd.DataFrame]:
    return simulated_frames


@pytest.fixture(scope="module")
def fitted(fit_simulated) -> PINN:
    return fit_simulated(PINN, max_epochs=25, seed=3)


def test_pinn_beats_the_static_load_by_a_clear_margin(frames, fitted, rmse, mean_load_rmse):
    _, val = frames
    pred = fitted.predict(val)
    assert rmse(pred.mean, val) < 0.3 * mean_load_rmse


def test_same_seed_same_model(frames, quarter_car_physics):
    train, _ = frames
    small = train.iloc[::4]
    a = PINN(max_epochs=2, seed=5).fit(small, physics=quarter_car_physics).predict(small).mean
    b = PINN(max_epochs=2, seed=5).fit(small, physics=quarter_car_physics).predict(small).mean
    np.testing.assert_array_equal(a, b)


def test_physics_term_pulls_the_network_to_the_physics(frames, fit_simulated, quarter_car_physics):
    """w_d = 0: the network can only learn the physics loads, so it must reproduce them."""
    train, val = frames
    est = fit_simulated(PINN, train, max_epochs=25, w_d=0.0, w_p=1.0, seed=1, inputs="paper")  # the paper's inputs: fewer to fit on 8 s runs
    f = physics_loads(val, quarter_car_physics)
    truth = val[[f"{c}_fz_N" for c in ("fl", "fr", "rl", "rr")]].to_numpy()
    pred = est.predict(val).mean
    assert np.sqrt(np.mean((pred - f) ** 2)) < 0.5 * np.sqrt(np.mean((f - truth) ** 2))


def test_data_only_never_calls_the_physics(frames):
    def refuse(batch: PhysicsBatch) -> torch.Tensor:
        raise AssertionError("physics evaluated although physics_loss=False")

    train, _ = frames
    PINN(max_epochs=1, physics_loss=False).fit(train.iloc[:500], physics=refuse)


def test_physics_loads_use_each_rows_own_vehicle(frames, quarter_car_physics):
    train, _ = frames
    mixed = pd.concat([train.iloc[:50], train.iloc[-50:]])
    assert set(mixed["vehicle"]) == set(train["vehicle"]) and len(set(train["vehicle"])) == 2
    both = physics_loads(mixed, quarter_car_physics)
    for name in set(train["vehicle"]):
        rows = (mixed["vehicle"] == name).to_numpy()
        np.testing.assert_array_equal(both[rows], physics_loads(mixed[rows], quarter_car_physics))
    assert not np.allclose(both[:50].mean(), both[50:].mean())


def test_sllm_loads_are_kept_per_frames_content(frames, monkeypatch):
    """The SLLM's loads of the same frames are evaluated once (a copy each time); a changed channel, another row
    order or other vehicle parameters are evaluated again and give the SLLM's own answer."""
    from estimators import physics

    train, _ = frames
    part = train.iloc[:300].reset_index(drop=True)
    calls: list[int] = []
    evaluate = physics._evaluate

    def counting(fn, rows, vehicle):
        calls.append(len(rows))
        return evaluate(fn, rows, vehicle)

    monkeypatch.setattr(physics, "_MEMO", type(physics._MEMO)())
    monkeypatch.setattr(physics, "_evaluate", counting)
    first = physics_loads(part)
    again = physics_loads(part.copy())
    again[:] = 0.0
    assert len(calls) == 1 and np.array_equal(physics_loads(part), first)
    bumped = part.copy()
    bumped.loc[7, "fl_strut_force_N"] += 100.0
    changed = physics_loads(bumped)
    assert len(calls) == 2 and not np.array_equal(changed[7], first[7]) and np.array_equal(changed[8:], first[8:])
    np.testing.assert_array_equal(physics_loads(part.iloc[::-1].reset_index(drop=True)), first[::-1])
    name = str(part["vehicle"].iloc[0])
    drawn = vehicle(name)
    heavier = {name: dataclasses.replace(drawn, front=dataclasses.replace(drawn.front, unsprung_mass_kg=drawn.front.unsprung_mass_kg + 10.0))}
    assert len(calls) == 3 and not np.array_equal(physics_loads(part, vehicles=heavier), first) and len(calls) == 4


def test_undefined_physics_gives_one_clear_error(frames, quarter_car_physics):
    train, _ = frames
    part = train.iloc[:20].reset_index(drop=True)
    with pytest.raises(PhysicsUndefinedError, match="no 'vehicle' column"):
        physics_loads(part.drop(columns=["vehicle"]), quarter_car_physics)
    with pytest.raises(PhysicsUndefinedError, match="no parameters for vehicle 'no_such_car'"):
        physics_loads(part.assign(vehicle="no_such_car"), quarter_car_physics)
    with pytest.raises(PhysicsUndefinedError, match="lack channel 'fl_strut_force_N'"):
        physics_loads(part.drop(columns=["fl_strut_force_N"]), quarter_car_physics)

    def nan_at_7(batch: PhysicsBatch) -> torch.Tensor:
        out = quarter_car_physics(batch)
        out[7, 2] = float("nan")
        return out

    run = re.escape(repr(part["run_id"].iloc[7]))
    with pytest.raises(PhysicsUndefinedError, match=rf"non-finite wheel load in 1 rows \(first: run {run}, row 7\)"):
        physics_loads(part, nan_at_7)
    with pytest.raises(PhysicsUndefinedError):
        PINN(max_epochs=1).fit(part, physics=nan_at_7)


def test_time_budget_and_progress_callback(frames, quarter_car_physics):
    train, val = frames
    reports: list[TrainingProgress] = []
    est = PINN(max_epochs=50, max_minutes=1e-6).fit(train, val, physics=quarter_car_physics, progress=reports.append)
    assert len(reports) == 1 and reports[0].stopped == "time_cap" and est.fit_record_.epochs == 1
    assert est.fit_record_.stop_reason == "time_cap"
    reports.clear()
    est = PINN(max_epochs=3).fit(train.iloc[:1000], val, physics=quarter_car_physics, progress=reports.append)
    assert [r.epoch for r in reports] == [1, 2, 3] and reports[-1].stopped == "epoch_budget"
    assert est.fit_record_.stop_reason == "epoch_budget" and list(est.fit_record_.val_rmse_N) == [r.val_rmse_N for r in reports]
    assert all(r.val_rmse_N is not None and r.val_rmse_N > 0 for r in reports)


def test_early_stopping_keeps_the_best_epoch(frames, fit_simulated, rmse):
    train, val = frames
    est = fit_simulated(PINN, train.iloc[:2000], val, max_epochs=200, patience=2, lr=0.05, seed=2)
    record = est.fit_record_
    assert record.stop_reason == "converged" and record.epochs == record.best_epoch + 2 < 200
    best = min(record.val_rmse_N)
    assert record.best_val_rmse_N == best
    assert rmse(est.predict(val).mean, val) == pytest.approx(best, rel=1e-4)


def test_registry_keeps_the_papers_table_order():
    """Importing one physics-informed module must not register another first (fresh interpreter)."""
    code = "import estimators; print(','.join(estimators.available()))"
    names = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip().split(",")
    assert [n for n in names if n in ("bpinn", "apinn", "pinn", "dbpnet")] == ["bpinn", "apinn", "pinn", "dbpnet"]
