"""Hyperparameter search on validation: the same Optuna budget for every learned estimator.

Every estimator with an entry in :data:`SEARCH_SPACES` (the learned ones, keyed by registry name; a new
one is one entry) gets ``trials`` Optuna trials (the preset's ``search_trials``, ``bench run
--search-trials``). A trial draws a configuration from the estimator's space with a seeded
``optuna.samplers.TPESampler`` (its first ``trials // 2`` trials at random, the rest by TPE; trials one
after another, so the sequence is a pure function of the seed and the objective), fits on the training
frames with early stopping on the validation frames under the trial budget (the preset's
``search_budget``, fewer epochs than the final fits; with the preset's ``search_runs_per_stratum`` on that
many training runs of each (vehicle, scenario) only, :func:`trial_runs`) and scores the validation RMSE
(N, all wheels, every validation run), the objective. The best trial's parameters are then the configuration of every training seed.

:func:`select` runs on the training and validation frames only (here, or on workers that read those runs
themselves): the test split is read after the selection and every fit (:func:`benchmark.run.run_scenario`). Each candidate's search is stored as JSON under
``search/<label>.json`` with a fingerprint of everything it depends on (dataset content, split,
estimator, base config, space, trials, budget) and reused by a rerun with the same fingerprint.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import pandas as pd

import estimators
from benchmark import metrics
from benchmark import results as res
from datagen.schema import RUN_KEY, SCENARIO_KEY, TARGETS, VEHICLE_KEY

SearchSpace = Callable[[optuna.Trial], dict[str, Any]]
SEARCH_FORMAT = 1  # what a search record holds; in the fingerprint


def _widths(trial: optuna.Trial) -> tuple[int, ...]:
    """Hidden layers of an MLP: a width and a depth."""
    return (trial.suggest_categorical("width", [32, 64, 128]),) * trial.suggest_int("depth", 2, 4)


def _lr(trial: optuna.Trial) -> float:
    return trial.suggest_float("lr", 1e-3, 1e-2, log=True)


def lstm_space(trial: optuna.Trial) -> dict[str, Any]:
    """Window (100-300 ms at 100 Hz), hidden units, learning rate. A 400 ms window costs 2.8x a 200 ms one per
    training sample on one CPU thread (155 against 56 us at 64 units) and alone put the default run over its
    15 minutes; on the default emergency data it scored 104.6 N on validation against 105.0 N at 100 ms."""
    return {"window": trial.suggest_categorical("window", [10, 20, 30]), "hidden_size": trial.suggest_categorical("hidden_size", [32, 64]),
            "lr": _lr(trial)}


def pinn_space(trial: optuna.Trial) -> dict[str, Any]:
    """MLP size, learning rate, data-loss weight w_d (w_p = 1)."""
    return {"hidden": _widths(trial), "lr": _lr(trial), "w_d": trial.suggest_float("w_d", 1.0, 100.0, log=True)}


def apinn_space(trial: optuna.Trial) -> dict[str, Any]:
    """The PINN's space and the importance sampler's uniform floor."""
    return {**pinn_space(trial), "floor": trial.suggest_float("floor", 0.05, 0.5)}


def bpinn_space(trial: optuna.Trial) -> dict[str, Any]:
    """MLP size, learning rate, initial rho of the weights, initial observation noise sigma_u."""
    return {"hidden": _widths(trial), "lr": _lr(trial), "rho0": trial.suggest_float("rho0", -8.0, -3.0),
            "sigma_u": trial.suggest_float("sigma_u", 0.03, 0.3, log=True)}


def dbpnet_space(trial: optuna.Trial) -> dict[str, Any]:
    """MLP size, learning rate, w_d (w_p = 1), initial rho, NS-Dropout sigma_n."""
    return {"hidden": _widths(trial), "lr": _lr(trial), "w_d": trial.suggest_float("w_d", 1.0, 100.0, log=True),
            "rho0": trial.suggest_float("rho0", -8.0, -3.0), "ns_sigma": trial.suggest_float("ns_sigma", 0.3, 2.0)}


def dbpnet_cal_space(trial: optuna.Trial) -> dict[str, Any]:
    """DBPnet's space without w_d (its NLL replaces the data loss's weight)."""
    return {"hidden": _widths(trial), "lr": _lr(trial), "rho0": trial.suggest_float("rho0", -8.0, -3.0),
            "ns_sigma": trial.suggest_float("ns_sigma", 0.3, 2.0)}


def sllm_residual_space(trial: optuna.Trial) -> dict[str, Any]:
    """The correction network's size and learning rate."""
    return {"hidden": _widths(trial), "lr": _lr(trial)}


SEARCH_SPACES: dict[str, SearchSpace] = {"lstm": lstm_space, "pinn": pinn_space, "apinn": apinn_space, "bpinn": bpinn_space,
                                         "dbpnet": dbpnet_space, "sllm-residual": sllm_residual_space,
                                         "dbpnet-cal": dbpnet_cal_space}


@dataclasses.dataclass(frozen=True)
class SearchTask:
    """One candidate's search: the registry name, the config every trial starts from, the number of trials and the seed."""

    label: str
    estimator: str
    base_config: Mapping[str, Any]  # config overrides of every trial (seed, inputs, trial budget, preset settings)
    fixed: Mapping[str, Any]  # the candidate's own overrides (an ablation switch): they win over the space
    trials: int
    seed: int
    runs_per_stratum: int | None = None  # trials train on this many training runs of each (vehicle, scenario); None: all


def searchable(estimator: str) -> bool:
    return estimator in SEARCH_SPACES


def validation_rmse(est: estimators.Estimator, val: pd.DataFrame) -> float:
    """RMSE (N) of ``est`` over every wheel and row of the validation frames: the objective."""
    pred = est.predict(val)
    return float(metrics.rmse(val[list(TARGETS)].to_numpy(float), pred.mean))


def trial_runs(train: pd.DataFrame, runs_per_stratum: int | None) -> pd.DataFrame:
    """The training frames a trial fits on: with ``runs_per_stratum`` the first that many runs (by run id) of each
    (vehicle, scenario) of ``train``, else all of them (a cheaper, lower-fidelity fit for ranking configurations)."""
    if runs_per_stratum is None:
        return train
    if runs_per_stratum < 1:
        raise ValueError(f"search: runs_per_stratum must be at least 1, got {runs_per_stratum}")
    runs = train[[RUN_KEY, VEHICLE_KEY, SCENARIO_KEY]].drop_duplicates(RUN_KEY).sort_values(RUN_KEY)
    keep = runs.groupby([VEHICLE_KEY, SCENARIO_KEY], sort=False).head(runs_per_stratum)[RUN_KEY]
    return train[train[RUN_KEY].isin(set(keep))].reset_index(drop=True)


def search(task: SearchTask, train: pd.DataFrame, val: pd.DataFrame, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the trials of ``task`` on train/val frames; the record of the search (best params, every trial)."""
    space = SEARCH_SPACES[task.estimator]
    started = time.perf_counter()
    train = trial_runs(train, task.runs_per_stratum)

    def objective(trial: optuna.Trial) -> float:
        params = space(trial)
        t0 = time.perf_counter()
        est = estimators.create(task.estimator, **{**task.base_config, **params, **task.fixed})
        est.fit(train, val)
        rmse = validation_rmse(est, val)
        trial.set_user_attr("config", _jsonable(params))
        trial.set_user_attr("fit_s", time.perf_counter() - t0)
        log(f"{task.label}: trial {trial.number + 1}/{task.trials}: validation RMSE {rmse:.3f} N {_short(params)}")
        if not math.isfinite(rmse):
            raise RuntimeError(f"validation RMSE is {rmse}")
        return rmse

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=task.seed, n_startup_trials=max(1, task.trials // 2))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.optimize(objective, n_trials=task.trials, n_jobs=1, catch=(RuntimeError, ValueError))
    history = [{"number": t.number, "state": t.state.name, "params": _jsonable(t.params), "config": t.user_attrs.get("config"),
                "val_rmse_N": t.value, "fit_s": t.user_attrs.get("fit_s")} for t in study.trials]
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    best = min(done, key=lambda t: (t.value, t.number)) if done else None
    return {"format": SEARCH_FORMAT, "label": task.label, "estimator": task.estimator, "trials": task.trials, "seed": task.seed,
            "sampler": f"optuna {optuna.__version__} TPESampler(seed={task.seed}, n_startup_trials={max(1, task.trials // 2)})",
            "objective": "validation RMSE (N), all wheels", "trial_train_runs": int(train[RUN_KEY].nunique()),
            "base_config": _jsonable(dict(task.base_config)),
            "fixed": _jsonable(dict(task.fixed)),
            "chosen": None if best is None else best.user_attrs["config"],
            "val_rmse_N": None if best is None else best.value, "best_trial": None if best is None else best.number,
            "history": history, "elapsed_s": time.perf_counter() - started}


def fingerprint(task: SearchTask, data: Mapping[str, Any]) -> str:
    """SHA-256 of what a search depends on: ``data`` (dataset, split), the task, the whole config its trials start from
    (the estimator's defaults under the task's overrides: a changed default searches again) and the source of its space."""
    space = inspect.getsource(SEARCH_SPACES[task.estimator]) + inspect.getsource(_widths) + inspect.getsource(_lr)
    start = estimators.create(task.estimator, **{**task.base_config, **task.fixed}).config
    blob = {**data, "format": SEARCH_FORMAT, "task": _jsonable(dataclasses.asdict(task)), "space": space,
            "start_config": _jsonable(dataclasses.asdict(start)), "optuna": optuna.__version__}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()


Searches = Callable[[list[SearchTask]], Iterable[tuple[SearchTask, dict[str, Any]]]]


def select(tasks: list[SearchTask], has_val: bool, folder: Path, data: Mapping[str, Any], force: bool, searches: Searches,
           log: Callable[[str], None] = print) -> dict[str, dict[str, Any]]:
    """Every task's search record by label: reused from ``folder`` when its fingerprint matches (unless ``force``), else
    run by ``searches`` (the tasks to run in, ``(task, search record)`` out in any order: :func:`search` one after
    another, or on workers) and written there. Without validation runs (``has_val`` False) nothing is searched: each
    record says so and ``chosen`` is None."""
    out: dict[str, dict[str, Any]] = {}
    pending: dict[str, tuple[SearchTask, str, Path]] = {}
    for task in tasks:
        if task.trials < 1:
            continue
        if not has_val:
            out[task.label] = {"label": task.label, "estimator": task.estimator, "trials": 0, "chosen": None,
                               "skipped": "no validation runs in the split: the configs' defaults are used"}
            continue
        key = fingerprint(task, data)
        path = folder / f"{task.label}.json"
        record = _stored(path, key) if not force else None
        if record is not None:
            log(f"{task.label}: search kept from {path.name} (finished earlier)")
            out[task.label] = record
        else:
            log(f"{task.label}: searching {task.trials} configurations on validation")
            pending[task.label] = (task, key, path)
    for task, record in searches([task for task, _, _ in pending.values()]):
        _, key, path = pending[task.label]
        out[task.label] = {**record, "fingerprint": key}
        res.write_json(out[task.label], path)
    for task in tasks:
        record = out.get(task.label)
        if record is None or record.get("skipped"):
            continue
        if record["chosen"] is None:
            log(f"{task.label}: every trial failed; the config's defaults are used")
        else:
            log(f"{task.label}: chosen {_short(record['chosen'])} (validation RMSE {record['val_rmse_N']:.3f} N)")
    return {task.label: out[task.label] for task in tasks if task.label in out}


def chosen_config(record: Mapping[str, Any] | None) -> dict[str, Any]:
    """The config overrides a search chose (tuples for sequences, as configs hold them); {} without one."""
    if not record or not record.get("chosen"):
        return {}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in record["chosen"].items()}


def summary(records: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The part of summary.json: per label the chosen config, its validation RMSE, trials, sampler (no history)."""
    keep = ("estimator", "trials", "seed", "sampler", "objective", "trial_train_runs", "chosen", "val_rmse_N", "best_trial", "elapsed_s",
            "skipped")
    return {label: {k: r[k] for k in keep if k in r} for label, r in records.items()}


def markdown(titles: Mapping[str, str], summaries: list[Mapping[str, Any]]) -> str:
    """report.md section: per scenario the chosen configurations and the estimators not applicable to the inputs."""
    lines = ["", "## Hyperparameter search and inputs", ""]
    for s in summaries:
        scenario = s["scenario"]["title"]
        lines.append(f"- {scenario}: inputs `{s.get('inputs')}`")
        for label, reason in s.get("not_applicable", {}).items():
            lines.append(f"  - {titles.get(label, label)}: n/a ({reason})")
        for label, r in s.get("search", {}).items():
            what = (r["skipped"] if r.get("skipped") else "every trial failed" if r.get("chosen") is None else
                    f"{_short(r['chosen'])}, validation RMSE {r['val_rmse_N']:.3f} N")
            lines.append(f"  - {titles.get(label, label)}: {r.get('trials', 0)} trials: {what}")
    return "\n".join(lines) + "\n"


def _stored(path: Path, key: str) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("fingerprint") == key and "chosen" in record else None


def _short(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in params.items())


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "x".join(map(str, v))
    return str(v)


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))
