"""The hyperparameter search on validation (benchmark.search) and the selection flow of benchmark.run."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import optuna
import pandas as pd
import pytest

import estimators
from benchmark import presets
from benchmark import results as res
from benchmark import run as run_module
from benchmark import search as hp
from benchmark.data import Dataset
from benchmark.presets import PRESETS, Budget
from benchmark.run import RunConfig, run

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# Epoch-bound, no SLLM: fast. The paper's inputs: on 8 s runs the speeds of the full set tell the runs apart (overfitting).
TRIAL = {"max_epochs": 2, "max_minutes": 10.0, "hidden": (8, 8), "physics_loss": False, "inputs": "paper"}


def test_every_learned_estimator_has_a_search_space():
    learned = {"lstm", "pinn", "apinn", "bpinn", "dbpnet"}
    assert learned <= set(hp.SEARCH_SPACES) <= set(estimators.available())
    for name, space in hp.SEARCH_SPACES.items():  # every drawn key is a config field of its estimator
        params = space(optuna.trial.FixedTrial({"width": 32, "depth": 2, "lr": 3e-3, "w_d": 10.0, "rho0": -5.0, "ns_sigma": 1.0,
                                                "sigma_u": 0.1, "floor": 0.1, "window": 10, "hidden_size": 32}))
        fields = {f.name for f in dataclasses.fields(estimators.get(name).config_class)}
        assert params and set(params) <= fields, name


def test_search_is_deterministic_for_a_seed(small_frames):
    train, val = small_frames
    task = hp.SearchTask("pinn", "pinn", TRIAL, {}, trials=3, seed=7)
    a, b = hp.search(task, train, val, log=lambda m: None), hp.search(task, train, val, log=lambda m: None)
    keep = ("number", "state", "params", "val_rmse_N")
    assert [{k: t[k] for k in keep} for t in a["history"]] == [{k: t[k] for k in keep} for t in b["history"]]
    assert a["chosen"] == b["chosen"] and a["val_rmse_N"] == b["val_rmse_N"] and len(a["history"]) == 3
    other = hp.search(dataclasses.replace(task, seed=8), train, val, log=lambda m: None)
    assert [t["params"] for t in other["history"]] != [t["params"] for t in a["history"]]


def test_search_picks_the_better_of_two_configs(small_frames, monkeypatch, rmse):
    """Learning rate 1e-2 against 1e-7 (no learning in two epochs): the search must choose 1e-2, by its validation RMSE."""
    train, val = small_frames
    monkeypatch.setitem(hp.SEARCH_SPACES, "pinn", lambda trial: {"lr": trial.suggest_categorical("lr", [1e-7, 1e-2])})
    trial = {**TRIAL, "batch_size": 64, "max_epochs": 4}
    record = hp.search(hp.SearchTask("pinn", "pinn", trial, {}, trials=4, seed=0), train, val, log=lambda m: None)
    tried = {t["params"]["lr"]: t["val_rmse_N"] for t in record["history"]}
    assert set(tried) == {1e-7, 1e-2} and tried[1e-2] < 0.5 * tried[1e-7]
    assert record["chosen"] == {"lr": 1e-2} and record["val_rmse_N"] == tried[1e-2]
    refit = estimators.create("pinn", **{**trial, **hp.chosen_config(record)}).fit(train, val)
    assert rmse(refit.predict(val).mean, val) == pytest.approx(record["val_rmse_N"], rel=1e-9)


@pytest.mark.slow
def test_selection_never_reads_a_test_frame(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, recording_display):
    """A spy on the data loader, the search and the fits: until every search and every fit has finished no test run
    is read, the search sees train and validation runs only; the test runs are read after the last fit. The chosen
    config is in the summary and is the trained pair's; a rerun reuses the search."""
    events: list[tuple[str, Any]] = []
    frames, search, fit = Dataset.frames, hp.search, run_module.fit_pair

    def spy_frames(self: Dataset, run_ids):
        events.append(("read", set(run_ids)))
        return frames(self, run_ids)

    def spy_search(task, train: pd.DataFrame, val: pd.DataFrame, *args, **kwargs):
        events.append(("search", set(train["run_id"]) | set(val["run_id"])))
        return search(task, train, val, *args, **kwargs)

    def spy_fit(task, data, *args, **kwargs):
        events.append(("fit", set(data[0]["run_id"]) | set(data[1]["run_id"])))
        out = fit(task, data, *args, **kwargs)
        events.append(("fitted", None))
        return out

    monkeypatch.setattr(Dataset, "frames", spy_frames)
    monkeypatch.setattr(hp, "search", spy_search)
    monkeypatch.setattr(run_module, "fit_pair", spy_fit)
    preset = dataclasses.replace(PRESETS["smoke"], vehicles=("compact",), duration_s=3.0, search_trials=2,
                                 budget=Budget(max_epochs=1, max_minutes=None), search_budget=Budget(max_epochs=1, max_minutes=None))
    config = RunConfig("run", presets.scenarios("emergency"), preset, presets.candidates(["static", "pinn"]), (0,), "runs",
                       tmp_path / "out", tmp_path / "data")
    run(config, recording_display())
    test_runs = set(json.loads((tmp_path / "out" / "splits.json").read_text())["test"])
    end = max(i for i, (kind, _) in enumerate(events) if kind == "fitted")
    assert [kind for kind, _ in events].count("fitted") == 2 and any(kind == "search" for kind, _ in events[:end])
    assert all(not (ids & test_runs) for kind, ids in events[:end] if ids is not None), "a test run was read before the last fit"
    assert any(kind == "read" and ids == set(sorted(test_runs)) for kind, ids in events[end:])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    chosen = summary["search"]["pinn"]["chosen"]
    assert summary["inputs"] == "full" and summary["search"]["pinn"]["trials"] == 2 and set(chosen) == {"hidden", "lr", "w_d"}
    pair = json.loads(res.Layout(tmp_path / "out").pair("pinn", 0, ".json").read_text())
    assert {k: pair["config"][k] for k in chosen} == chosen and "Hyperparameter search" in (tmp_path / "out" / "report.md").read_text()
    lines = recording_display()
    run(config, lines)
    assert any("pinn: search kept from pinn.json" in line for line in lines.lines) and not any("searching" in line for line in lines.lines)


@pytest.mark.slow
def test_no_load_cell_lists_the_estimators_that_need_it_as_not_applicable(tmp_path: Path, recording_display):
    preset = dataclasses.replace(PRESETS["smoke"], vehicles=("compact",), duration_s=3.0, search_trials=0)
    config = RunConfig("run", presets.scenarios("emergency"), preset, presets.candidates(["static", "sllm", "ekf"]), (0,), "runs",
                       tmp_path / "out", tmp_path / "data", inputs="no-load-cell")
    table = run(config, recording_display())
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert set(summary["not_applicable"]) == {"sllm", "ekf"} and "fl_strut_force_N" in summary["not_applicable"]["ekf"]
    assert set(table.estimator) == {"static", "static+conformal", "static+scaled"}  # the floor and its calibrated intervals
    report = (tmp_path / "out" / "report.md").read_text()
    assert "| SLLM | n/a |" in report and "SLLM: n/a (sllm: not applicable with inputs 'no-load-cell'" in report


def test_trials_train_on_the_first_runs_of_each_stratum():
    """``runs_per_stratum``: the trial's training frames hold that many whole runs (by run id) of every (vehicle,
    scenario), with all their rows; None keeps every run; fewer than one is refused."""
    runs = [(v, s, k) for v in ("compact", "city_car") for s in ("fishhook", "sine_with_dwell") for k in (4, 1, 7)]
    train = pd.DataFrame([{"run_id": f"emergency/{s}/{v}/{k}", "vehicle": v, "scenario": s, "time_s": t}
                          for v, s, k in runs for t in (0.0, 0.01, 0.02)])
    one = hp.trial_runs(train, 1)
    assert sorted(one["run_id"].unique()) == sorted(f"emergency/{s}/{v}/1" for v in ("compact", "city_car")
                                                    for s in ("fishhook", "sine_with_dwell"))
    assert len(one) == 4 * 3 and hp.trial_runs(train, 2)["run_id"].nunique() == 8 and hp.trial_runs(train, None) is train
    with pytest.raises(ValueError, match="runs_per_stratum must be at least 1"):
        hp.trial_runs(train, 0)


def test_a_changed_config_default_searches_again(monkeypatch: pytest.MonkeyPatch):
    """The search record's fingerprint covers the whole config its trials start from, defaults included: a default
    that changes (DBPnet-Cal's gradient clipping, say) makes a rerun search again instead of keeping the old choice."""
    task = hp.SearchTask("dbpnet-cal", "dbpnet-cal", TRIAL, {}, trials=3, seed=0)
    data = {"dataset": "d", "split": "s"}
    before = hp.fingerprint(task, data)
    assert hp.fingerprint(task, data) == before
    cls = estimators.get("dbpnet-cal").config_class
    changed = dataclasses.make_dataclass("Changed", [("clip_norm", float | None, dataclasses.field(default=5.0))], bases=(cls,), frozen=True)
    monkeypatch.setattr(estimators.get("dbpnet-cal"), "config_class", changed)
    assert hp.fingerprint(task, data) != before
