"""Epoch budgets (estimators.training.EpochMonitor) on every learned estimator: stop reasons, bit-reproducibility,
budgets that are not reached change nothing, the fit record survives save/load."""

from __future__ import annotations

from typing import Any

import pandas as pd
import pytest
import torch

import estimators
from estimators.base import FitRecord
from estimators.training import torch_threads

pytestmark = pytest.mark.usefixtures("one_torch_thread")

LEARNED = ("lstm", "bpinn", "apinn", "pinn", "dbpnet", "sllm-residual")
SMALL: dict[str, dict[str, Any]] = {  # small networks, a few seconds per fit
    "lstm": {"window": 4, "hidden_size": 8, "samples_per_epoch": 1500},
    **{name: {"hidden": (16, 16), "predict_samples": 4, "val_samples": 2, "dpc_hidden": 8, "dpc_dim": 4}
       for name in LEARNED if name != "lstm"},
}


def _create(name: str, **config: Any) -> estimators.Estimator:
    fields = estimators.get(name).config_class.__dataclass_fields__
    return estimators.create(name, **{k: v for k, v in {**SMALL[name], **config}.items() if k in fields})


def _weights(est: estimators.Estimator) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in est.net_.state_dict().items()}


def _identical(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def data(small_frames) -> tuple[pd.DataFrame, pd.DataFrame]:
    train, val = small_frames
    return train.groupby("run_id", sort=False).head(400).reset_index(drop=True), val


@pytest.mark.parametrize("name", LEARNED)
def test_a_tiny_time_cap_records_time_cap(name, data):
    est = _create(name, max_epochs=50, max_minutes=1e-7).fit(*data)
    record = est.fit_record_
    assert isinstance(record, FitRecord) and record.stop_reason == "time_cap" and record.epochs == record.best_epoch == 1
    assert len(record.train_loss) == len(record.val_rmse_N) == len(record.train_rmse_N) == 1 and record.val_rmse_N[0] > 0


@pytest.mark.parametrize("name", ["dbpnet", "lstm"])
def test_a_budget_that_is_not_reached_changes_nothing(name, data):
    """The issue's case: DBPnet allowed 40 or 160 epochs stops early both times, and must give the same model."""
    fits = [_create(name, max_epochs=budget, patience=1, lr=0.03, max_minutes=30.0 * budget).fit(*data) for budget in (12, 48)]
    short, long = (f.fit_record_ for f in fits)
    assert short.stop_reason == long.stop_reason == "converged" and short.epochs == long.epochs < 12
    assert short.val_rmse_N == long.val_rmse_N and short.train_loss == long.train_loss
    assert _identical(_weights(fits[0]), _weights(fits[1]))


@pytest.mark.parametrize("name", ["dbpnet", "apinn", "sllm-residual"])
def test_epoch_bound_fits_are_bit_reproducible_whatever_the_callers_thread_count(name, data):
    weights, records = [], []
    for threads in (1, 2):
        with torch_threads(threads):  # the fit runs on its config's threads, not the caller's
            est = _create(name, max_epochs=3, patience=5).fit(*data)
        weights.append(_weights(est))
        records.append(est.fit_record_)
    assert records[0].stop_reason == "epoch_budget" and records[0].epochs == 3
    assert records[0].val_rmse_N == records[1].val_rmse_N and _identical(*weights)


def test_the_fit_record_survives_save_and_load(data, tmp_path):
    est = _create("pinn", max_epochs=2).fit(*data)
    loaded = estimators.Estimator.load(est.save(tmp_path / "pinn.pt"))
    assert loaded.fit_record_ == est.fit_record_ and FitRecord.from_dict(est.fit_record_.to_dict()) == est.fit_record_


def test_a_fit_record_refuses_an_unknown_stop_reason_or_ragged_curves():
    with pytest.raises(ValueError, match="stop_reason"):
        FitRecord("early stopping", 1, 1, 5, 2, 0.1, (1.0,), (1.0,), (1.0,), (0.1,))
    with pytest.raises(ValueError, match="lengths"):
        FitRecord("converged", 2, 1, 5, 2, 0.1, (1.0,), (1.0,), (1.0,), (0.1,))


def test_the_report_plots_the_curves_and_warns_in_bold_when_a_time_cap_stopped_a_fit(tmp_path):
    from benchmark import report

    def rec(stop: str, epochs: int) -> dict[str, Any]:
        curve = tuple(300.0 / (e + 1) for e in range(epochs))
        return FitRecord(stop, epochs, epochs, 40, 6, 1.0, curve, curve, curve, (1e-3,) * epochs).to_dict()

    training = [{"label": "pinn", "title": "PINN", "seed": 0, "fit_record": rec("converged", 12)},
                {"label": "dbpnet", "title": "DBPnet", "seed": 0, "fit_record": rec("time_cap", 3)},
                {"label": "sllm", "title": "SLLM", "seed": 0, "fit_record": None}]
    summary = {"scenario": {"title": "Emergency Driving"}, "training": training}
    (warning, _), = [report.time_cap_warning([summary])]
    assert warning.startswith("**Warning") and warning.endswith("**") and "DBPnet seed 0 (epoch 3 of 40)" in warning
    assert "PINN" not in warning and report.time_cap_warning([{**summary, "training": training[:1]}]) == []
    fig = report.learning_curves_figure("curves", training)
    titled = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titled == ["PINN", "DBPnet: stopped by the time cap"]
    table = report.training_table(report.Context({"pinn": "PINN", "dbpnet": "DBPnet", "sllm": "SLLM"}, {}), [summary])
    assert any("| DBPnet | 0 | 3 / 40 | 3 |" in line and "**time_cap**" in line for line in table)
