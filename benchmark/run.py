"""Run the benchmark: dataset, split, one training per (estimator, seed), scores, outputs.

Each finished (estimator, seed) pair is stored at once under ``pairs/``: its results rows
(``.parquet``), its predictions over the most severe window, its errors and its per test run error
sums for the intervals (``.npz``), every test sample's prediction (``predictions/``), then a JSON
record with a fingerprint of everything it depends on (dataset content, split membership,
estimator and its full config), the estimator's ``fit_record`` (learning curve per epoch and stop
reason ``converged``/``epoch_budget``/``time_cap``, :class:`estimators.base.FitRecord`; null for
estimators without epochs) and the SHA-256 of the pair's files, written last; its model goes to
``models/``. A rerun reuses every pair whose record is present with the same fingerprint and whose
files still have their checksums, unless ``force``; a damaged pair is trained again (scored again
where only its scoring files are damaged and its model still has its checksum). The record
also holds the fingerprint of the scoring (``score_fingerprint``: the fit's, and on the
``unseen-vehicle`` split those of its cross-vehicle folds): a pair whose fit is unchanged but whose
scoring is not keeps its stored model (checked against its checksum) and is scored again.

Cross-vehicle folds (``cross_vehicle``, the ``unseen-vehicle`` split with validation vehicles,
:func:`benchmark.splits.vehicle_folds`): every pair's configuration (the search's choice included)
is trained once more per fold, on the fold's training runs with early stopping on the fold's
validation vehicles, and predicts those vehicles (``pairs/<label>-seed<k>.fold-<vehicle>.npz``
and its ``.json`` record, reused like a pair's). The pair's scoring calibrates its own model on
the pooled held-out scores of every fold (``<label>+xv-conformal``, :mod:`benchmark.uncertainty`).

A scenario runs in three phases: the selection (each learned estimator's hyperparameter search, on the training and
validation runs), the fits (every (estimator, seed) pair, on the training and validation runs; each stores its
model) and, once every fit is done, the scoring (each stored model, checked against its checksum, loaded and
scored on the test runs, with its calibration fitted on the validation runs). The test frames are read after the
last fit: no choice and no model depends on them. Each phase runs in this process or on workers (``executor``,
``workers``; :func:`training_workers`: by default the preset's worker count, else one process per core): a local
pool of spawned processes with one thread each, or Ray tasks (a local Ray, or a cluster at ``ray_address`` whose
nodes have the package and see the dataset cache and the output folder), the costliest tasks first (:data:`COSTS`).
A worker gets a task of names and paths (:class:`SearchJob`, :class:`PairTask`, :class:`ScoreTask`), reads the runs
its phase may read from the cache and writes its own files exactly as here; the parent holds the lock, checks which
pairs to reuse, logs what the workers report and assembles the tables in the serial order. Every pair is seeded by
its own config, budgets are epoch-bound and every fit runs on its config's torch thread count, so the results table
does not depend on the executor or the worker count (a pair stopped by its wall-clock cap aside: the report warns
about those). The generation takes the same executor and worker count.

The output folder is checked writable and locked (:func:`suspension_sim.fileio.exclusive_lock`)
before the dataset step: a second ``bench`` into the same ``--out`` fails at once, naming the
process that holds it. Runs that spun out (``spun`` in the manifest) are kept unless the preset's
``keep_spun`` is False; the summary and the report count them either way.

With ``record`` the Rerun recording is made last, after the tables, summary, report and plots are
written: a recording that fails leaves them in place, is noted in ``summary.json``
(``recording_error``) and raises :class:`RecordingFailed` at the end of :func:`run`. Whether the
installed rerun-sdk can record at all is checked before anything is generated or trained.

Selection comes first and sees the training and validation frames only (:func:`select_configs`: the input set's
applicability, then the hyperparameter search of :mod:`benchmark.search`); the test frames are read after it and
after every fit, once, for the scores. Estimators that cannot work on the chosen input set (``inputs``, ``bench run --inputs``)
are left out with their reason (``not_applicable`` in ``summary.json``; "n/a" in the tables).

With ``data`` (``bench run --data DIR``) nothing is generated: the runs of a dataset made elsewhere
with our schema are scored (:func:`benchmark.data.user_dataset`). Either way the dataset's vehicles
are made loadable by name with the parameters stored in its runs (:func:`benchmark.data.register_vehicles`),
so a vehicle from a user's file reaches the estimators that need its parameters.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np
import pandas as pd
import pyarrow as pa

import estimators
from benchmark import intervals, metrics, report, uncertainty
from benchmark import results as res
from benchmark import search as hp
from benchmark.data import DEFAULT_CACHE, Dataset, ensure_dataset, register_vehicles, user_dataset
from benchmark.presets import BenchScenario, Budget, Candidate, Preset
from benchmark.splits import Fold, Split, make_split, vehicle_folds
from datagen.dataset import sha256_file
from datagen.generate import GenerationProgress, check_executor, process_map, ray_map, ray_session
from datagen.record import check_recording_support
from datagen.schema import RUN_KEY, TARGETS, TIME_KEY, VEHICLE_KEY
from suspension_sim import fileio
from suspension_sim.mjcf import CORNERS
from suspension_sim.provenance import versions

MAX_STORED_ERRORS = 200_000  # rows of errors kept per pair for the histograms
PAIR_FORMAT = 4  # what a pair's files hold (3: per-run sums for the intervals, predictions file; 4: calibrated variants); in the fingerprint
VERSIONED = ("wheel-load-lab", "numpy", "scipy", "pandas", "pyarrow", "torch", "mujoco", "numba", "rerun-sdk")


class RecordingFailed(RuntimeError):
    """Every output but the recording was written; ``results`` is the combined results table."""

    def __init__(self, message: str, results: pd.DataFrame) -> None:
        super().__init__(message)
        self.results = results


@dataclass(frozen=True)
class RunConfig:
    command: str  # "run" or "ablation"
    scenarios: tuple[BenchScenario, ...]
    preset: Preset
    candidates: tuple[Candidate, ...]
    seeds: tuple[int, ...]
    split: str
    out: Path
    cache: Path = DEFAULT_CACHE
    force: bool = False
    record: bool = False
    data: Path | None = None  # a dataset made elsewhere: scored, nothing generated
    executor: str = "process"  # process or ray (EXECUTORS)
    workers: int | None = None  # parallel generation runs, searches, fits and scorings; None: the preset's, else one per core
    ray_address: str | None = None  # join this Ray cluster (executor ray); None: a local Ray
    inputs: str = "full"  # the input set of every estimator (estimators.features.INPUT_SETS)
    search_trials: int | None = None  # hyperparameter-search trials per learned estimator; None: the preset's
    ensemble: bool = False  # also score each candidate's training seeds as one ensemble (rows <label>-ensemble)
    cross_vehicle: bool = True  # unseen-vehicle: fit every pair once more per other non-test vehicle, calibrate across them (+xv-conformal)


@dataclass(frozen=True)
class Pair:
    """Timing of one (estimator, seed) pair."""

    label: str
    seed: int
    reused: bool
    fit_s: float
    predict_s: float
    test_samples: int


class Display(Protocol):
    """How a run reports: lines, and progress around the generation and each training."""

    def log(self, message: str) -> None: ...

    def generation(self, description: str) -> AbstractContextManager[GenerationProgress | None]: ...

    def training(self, description: str) -> AbstractContextManager[Callable[[Any], None] | None]:
        """Yields the per-epoch ``progress`` callback passed to every ``fit`` (or None)."""
        ...


class PlainDisplay:
    """Lines on stdout, no progress bars."""

    def log(self, message: str) -> None:
        print(message, flush=True)

    @contextmanager
    def generation(self, description: str) -> Iterator[None]:
        yield None

    @contextmanager
    def training(self, description: str) -> Iterator[None]:
        self.log(description)
        yield None


def run(config: RunConfig, display: Display | None = None) -> pd.DataFrame:
    """Every scenario of ``config``; returns the combined results table.

    One scenario writes its outputs into ``config.out``; several write one folder each under it
    plus the combined table, summary and report. With ``config.record``:
    :class:`datagen.record.RecordingUnsupported` before any work if this rerun-sdk cannot
    record, :class:`RecordingFailed` after every other output if a recording fails.
    """
    display = display or PlainDisplay()
    check_executor(config.executor, config.workers, config.ray_address)
    if config.record:
        check_recording_support()
    if config.data is None:
        fileio.writable_dir(config.cache, "data-dir")  # before the lock and any long work: one line, not a traceback later
    with fileio.exclusive_lock(config.out, "out", wait=False), _ray_session(config):
        return _run_locked(config, display)


def _run_locked(config: RunConfig, display: Display) -> pd.DataFrame:
    started = time.perf_counter()
    parts, summaries = [], []
    multi = len(config.scenarios) > 1
    for scenario in config.scenarios:
        layout = res.Layout(config.out / scenario.name if multi else config.out)
        table, summary = run_scenario(config, scenario, layout, display)
        parts.append(table)
        summaries.append(summary)
    combined = res.concat(parts)
    if multi:
        layout = res.Layout(config.out)
        res.write(combined, config.out)
        res.write_json({**_header(config), "metrics": report.summary_metrics(combined), "scenarios": summaries,
                        "timing": {"total_s": time.perf_counter() - started}}, layout.summary)
        plots = [(f"{s['scenario']['title']}: {caption}", Path(s["scenario"]["name"]) / path)
                 for s in summaries for caption, path in s["plots"]]
        res.write_text(report.markdown(context(config), config.preset.name, config.split, config.seeds, combined, summaries, plots)
                       + hp.markdown(context(config).titles, summaries), layout.report)
    failures = [f"[{s['scenario']['name']}] {s['recording_error']}" for s in summaries if s.get("recording_error")]
    if failures:
        raise RecordingFailed(f"recording failed: {'; '.join(failures)}", combined)
    return combined


def context(config: RunConfig, scenarios: tuple[BenchScenario, ...] | None = None) -> report.Context:
    """Row and column titles of the tables of ``config`` (or of some of its scenarios)."""
    heading = "Ablation study: force prediction error (N)" if config.command == "ablation" else "Force prediction error (N)"
    return report.Context({c.label: c.title for c in config.candidates},
                          {s.name: s.title for s in (scenarios or config.scenarios)}, heading)


def run_scenario(config: RunConfig, scenario: BenchScenario, layout: res.Layout, display: Display) -> tuple[pd.DataFrame, dict[str, Any]]:
    started, load_average = time.perf_counter(), os.getloadavg()[0]
    if config.data is not None:
        dataset = user_dataset(config.data, scenario, display.log)
    else:
        spec = config.preset.data_spec(scenario)
        with display.generation(f"[{scenario.name}] generating the dataset") as progress:
            dataset = ensure_dataset(spec, config.cache, config.workers or config.preset.workers, display.log, progress,
                                     config.executor, config.ray_address)
    register_vehicles(dataset, display.log)
    dataset_s = time.perf_counter() - started
    spun = _spun_runs(dataset)
    if spun:
        display.log(f"[{scenario.name}] {len(spun)} of {len(dataset.runs)} runs spun out; "
                    f"{'kept' if config.preset.keep_spun else 'left out'} (preset keep_spun={config.preset.keep_spun})")
    runs = dataset.runs if config.preset.keep_spun else dataset.runs[~dataset.runs["run_id"].isin(spun)]
    split = make_split(runs, config.split, config.preset.split)
    folds = vehicle_folds(runs, split) if config.cross_vehicle else ()
    res.write_json(_splits_record(dataset, split, config, folds), layout.splits)
    parts_of_split = (tuple(split.train), tuple(split.val), tuple(split.test))
    parallel = _parallel(config)
    train, val = (None, None) if parallel else (dataset.frames(split.train), dataset.frames(split.val) if split.val else None)
    base = {"dataset": dataset.content_hash, "scenario": scenario.name, "split": _sha256(split.to_dict()), "pair_format": PAIR_FORMAT}
    phase_s = {"dataset": time.perf_counter() - started}
    candidates, not_applicable, chosen = select_configs(config, layout, (dataset, parts_of_split, train, val), base,
                                                        _tagged(display, scenario))
    done: dict[tuple[str, int], tuple[pd.DataFrame, Pair]] = {}
    tasks: list[PairTask] = []
    fold_tasks: list[FoldTask] = []
    fitted: dict[tuple[str, int], Fitted] = {}
    to_score: list[tuple[PairTask, tuple[FoldTask, ...]]] = []
    for cand in candidates:
        for seed in config.seeds:
            task = _pair_task(cand, seed, config, scenario, layout, dataset, parts_of_split, base, hp.chosen_config(chosen.get(cand.label)))
            pair_folds = tuple(FoldTask(task, fold) for fold in folds)
            reused = None if config.force else _reuse_pair(task, _score_fingerprint(task, pair_folds), layout, display)
            if reused is not None:
                done[cand.label, seed] = reused
                continue
            fold_tasks += [f for f in pair_folds if config.force or not _reuse_fold(f, display)]
            fit = None if config.force else _reuse_fit(task, display)
            if fit is None:
                tasks.append(task)
            else:
                fitted[cand.label, seed] = fit
            to_score.append((task, pair_folds))
    phase_s["selection"] = time.perf_counter() - started - sum(phase_s.values())
    fitted.update((key, fit) for key, fit in _fit_pairs([*tasks, *fold_tasks], config, display, (train, val)) if fit is not None)
    phase_s["fits"] = time.perf_counter() - started - sum(phase_s.values())
    test = dataset.frames(split.test)  # after the selection and every fit: no choice and no model has seen a test frame
    display.log(f"[{scenario.name}] split '{split.kind}': {len(split.train)} train, {len(split.val)} val, {len(split.test)} test runs "
                f"({_rows(dataset, split.train)} / {_rows(dataset, split.val)} / {len(test)} samples)")
    truth = test[list(TARGETS)].to_numpy(float)
    window = report.severe_window(test, truth)
    rows = slice(*window)
    ay_edges = metrics.bin_edges(np.abs(test[report.AY_COLUMN].to_numpy(float)), report.AY_STEP)
    fileio.atomic_write(layout.window, lambda tmp: np.savez(tmp, time=test[TIME_KEY].to_numpy()[rows], truth=truth[rows],
                                                            run_id=np.array(test[RUN_KEY].iloc[window[0]]), rows=np.array(window),
                                                            imu_acc_y=test[report.AY_COLUMN].to_numpy(float)[rows],
                                                            steering_wheel_angle=test[report.STEER_COLUMN].to_numpy(float)[rows],
                                                            ay_edges=ay_edges))
    scoring = [ScoreTask(task, (int(window[0]), int(window[1])), tuple(float(e) for e in ay_edges), fitted[task.cand.label, task.seed],
                         pair_folds) for task, pair_folds in to_score]
    if val is None and split.val and not parallel:
        val = dataset.frames(split.val)
    for task, outcome in _score_pairs(scoring, config, display, (val, test)):
        done[task.pair.cand.label, task.pair.seed] = outcome
    phase_s["scoring"] = time.perf_counter() - started - sum(phase_s.values())
    frames = [done[c.label, seed][0] for c in candidates for seed in config.seeds]  # the serial order, whoever trained
    pairs = [done[c.label, seed][1] for c in candidates for seed in config.seeds]
    if config.ensemble and val is None and split.val:
        val = dataset.frames(split.val)
    ensembles, ensemble_diag = _ensembles(config, candidates, scenario, layout, val, test, folds)
    table = res.concat([*frames, ensembles])
    res.write(table, layout.root)
    parts = report.breakdown(layout, context(config), config.seeds)
    ivals = report.interval_summary(layout, context(config), scenario.name, config.seeds)
    plots = [(caption, path.relative_to(layout.root))
             for caption, path in [*report.scenario_plots(layout, context(config), scenario.title, min(config.seeds), parts),
                                   *_uncertainty_plots(config, candidates, layout, scenario, ensemble_diag)]]
    training = report.fit_records(layout, context(config), config.seeds)
    plots += [(caption, path.relative_to(layout.root)) for caption, path in report.learning_curve_plots(layout, scenario.title, training)]
    summary = {**_header(config), "scenario": dataclasses.asdict(scenario),
               "dataset": {"config_hash": dataset.config_hash, "content_hash": dataset.content_hash, "root": str(dataset.root),
                           "spec": dataclasses.asdict(dataset.spec), "runs": len(dataset.runs),
                           "generated_runs": dataset.generated},
               "split_counts": {"train": len(split.train), "val": len(split.val), "test": len(split.test),
                                "train_samples": _rows(dataset, split.train), "test_samples": len(test),
                                "test_vehicles": list(split.test_vehicles), "val_vehicles": list(split.val_vehicles),
                                "cross_vehicle_folds": [list(f.val_vehicles) for f in folds]},
               "spun_runs": {"count": len(spun), "kept": config.preset.keep_spun, "run_ids": spun,
                             **{part: sum(r in spun for r in split.part(part)) for part in ("train", "val", "test")}},
               "timing": {"dataset_s": dataset_s, "phases_s": phase_s, "workers_used": training_workers(config) if _parallel(config) else 1,
                          "pairs": [dataclasses.asdict(p) for p in pairs],
                          "total_s": time.perf_counter() - started, "load_average_start": load_average,
                          "executor": config.executor, "workers": config.workers, "ray_address": config.ray_address},
               "inputs": config.inputs, "not_applicable": not_applicable, "search": hp.summary(chosen),
               "metrics": report.summary_metrics(table), **({} if parts is None else parts.to_dict()), "intervals": ivals,
               "training": training,
               "recording": None,
               "plots": [[caption, path.as_posix()] for caption, path in plots]}
    res.write_json(summary, layout.summary)
    res.write_text(report.markdown(context(config, (scenario,)), config.preset.name,
                                   config.split, config.seeds, table, [summary], plots) + hp.markdown(context(config).titles, [summary]),
                   layout.report)
    if config.record:  # last: a failing recording leaves every other output written
        try:
            summary["recording"] = _record(config, scenario, layout, dataset, display).relative_to(layout.root).as_posix()
        except Exception as exc:  # reported in one line, the run still writes everything else
            summary["recording_error"] = " ".join(f"{type(exc).__name__}: {exc}".split())
        res.write_json(summary, layout.summary)
    return table, summary


def estimator_config(cand: Candidate, preset: Preset, seed: int, inputs: str = "full", chosen: dict[str, Any] | None = None,
                     budget: Budget | None = None) -> dict[str, Any]:
    """Config overrides of a candidate: the seed, the input set, the preset's budget (or ``budget``) where the config has
    the field, the preset's settings for this estimator, the search's choice, the candidate's own (an ablation switch)."""
    fields = {f.name for f in dataclasses.fields(estimators.get(cand.estimator).config_class)}
    limits = {k: v for k, v in (budget or preset.budget).fields().items() if k in fields}
    return {"seed": seed, "inputs": inputs, **limits, **preset.overrides_for(cand.estimator), **(chosen or {}), **dict(cand.overrides)}


Frames = tuple[Dataset, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]], pd.DataFrame | None, pd.DataFrame | None]


def select_configs(config: RunConfig, layout: res.Layout, frames: Frames, data: dict[str, Any],
                   log: Callable[[str], None]) -> tuple[tuple[Candidate, ...], dict[str, str], dict[str, dict[str, Any]]]:
    """The selection phase, on training and validation frames only: the candidates applicable to the input set, the
    reason of each one that is not, and the search record of each searched candidate (:func:`benchmark.search.select`).
    ``frames`` is the dataset, the split's run ids and, for a search here, the train and validation frames (a search on
    workers reads the training and validation runs itself)."""
    applicable, not_applicable = [], {}
    for cand in config.candidates:
        try:
            estimators.create(cand.estimator, **estimator_config(cand, config.preset, min(config.seeds), config.inputs)).check_applicable()
        except estimators.NotApplicableError as exc:
            not_applicable[cand.label] = str(exc)
            log(f"{cand.label}: n/a ({exc})")
            continue
        applicable.append(cand)
    trials = config.preset.search_trials if config.search_trials is None else config.search_trials
    trial_budget = config.preset.search_budget or config.preset.budget
    tasks = [hp.SearchTask(c.label, c.estimator, estimator_config(Candidate(c.label, c.estimator, c.title), config.preset,
                                                                   min(config.seeds), config.inputs, budget=trial_budget),
                           dict(c.overrides), trials, config.preset.split.seed, config.preset.search_runs_per_stratum)
             for c in applicable if hp.searchable(c.estimator)]
    dataset, split, train, val = frames

    def searches(pending: list[hp.SearchTask]) -> Iterator[tuple[hp.SearchTask, dict[str, Any]]]:
        if train is not None:
            yield from ((task, hp.search(task, train, val, log)) for task in pending)
            return
        jobs = [SearchJob(task, dataset, split, _origin(task.estimator)) for task in pending]
        for job, (record, lines) in _parallel_map(_search_job, jobs, config, log, f"searching {len(jobs)} estimators"):
            for line in lines:
                log(line)
            yield job.task, record

    return tuple(applicable), not_applicable, hp.select(tasks, bool(split[1]), layout.root / "search", data, config.force, searches, log)


@dataclass(frozen=True)
class SearchJob:
    """One estimator's search on a worker: it reads the split's training and validation runs (never its test runs)."""

    task: hp.SearchTask
    dataset: Dataset
    split: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]
    origin: str  # module:Class of the estimator, registered again in the worker (a plug-in)

    @property
    def cost(self) -> float:
        return COSTS.get(self.task.estimator, 1.0)


def _search_job(job: SearchJob) -> tuple[dict[str, Any], list[str]]:
    _in_worker(job.dataset, job.task.estimator, job.origin)
    train, val = _frames(job.dataset, job.split, ("train", "val"))
    lines: list[str] = []
    return hp.search(job.task, train, val, lines.append), lines


@dataclass(frozen=True)
class PairTask:
    """Everything one (estimator, seed) training needs, by name and path (cheap to send to a worker): it reads
    its training and validation frames from the dataset cache, trains and stores its model under ``root``."""

    cand: Candidate
    seed: int
    config: RunConfig
    scenario: BenchScenario
    root: Path  # the scenario's output folder (res.Layout)
    dataset: Dataset
    split: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]  # train, val, test run ids
    fingerprint: str
    est_config: dict[str, Any]  # the estimator's full config, as JSON (the record's)
    overrides: dict[str, Any]  # what the estimator is created with (:func:`estimator_config`, the search's choice included)
    origin: str  # module:Class of the estimator, registered again in a worker (a plug-in)

    @property
    def tag(self) -> str:
        return f"[{self.scenario.name}] {self.cand.label} seed {self.seed}"

    @property
    def cost(self) -> float:
        return COSTS.get(self.cand.estimator, 1.0)


@dataclass(frozen=True)
class Fitted:
    """A trained pair: its model file's SHA-256, the fit's wall time and its learning curve (JSON-ready or None)."""

    model_sha256: str
    fit_s: float
    fit_record: dict[str, Any] | None
    note: str  # ", 23 epochs, converged" (learned estimators) or ""


@dataclass(frozen=True)
class FoldTask:
    """One cross-vehicle fold of a pair (module docstring): the pair's configuration trained on the fold's training
    runs (early stopping on its validation vehicles); it stores its prediction of those vehicles, never a test frame."""

    pair: PairTask
    fold: Fold

    @property
    def fingerprint(self) -> str:
        return _sha256({"pair": self.pair.fingerprint, "fold": self.fold.to_dict()})

    @property
    def tag(self) -> str:
        return f"{self.pair.tag} fold {self.fold.name}"

    @property
    def cost(self) -> float:
        return self.pair.cost

    def files(self) -> dict[str, Path]:
        layout = res.Layout(self.pair.root)
        return {name: self.path(layout, self.pair.cand.label, self.pair.seed, self.fold, suffix)
                for name, suffix in (("record", ".json"), ("arrays", ".npz"))}

    @staticmethod
    def path(layout: res.Layout, label: str, seed: int, fold: Fold, suffix: str) -> Path:
        """``pairs/<label>-seed<k>.fold-<vehicles><suffix>``: a fold's record (.json) or its arrays (.npz)."""
        return layout.pair(label, seed, f".fold-{fold.name}{suffix}")


@dataclass(frozen=True)
class ScoreTask:
    """Scoring a trained pair on the test split (after every fit): the pair, the severe window and |a_y| bins of the
    test frames, the stored model's checksum and the pair's cross-vehicle folds (their stored predictions)."""

    pair: PairTask
    window: tuple[int, int]  # rows of the test frames: the most severe window
    ay_edges: tuple[float, ...]
    fitted: Fitted
    folds: tuple[FoldTask, ...] = ()

    @property
    def score_fingerprint(self) -> str:
        return _score_fingerprint(self.pair, self.folds)

    @property
    def cost(self) -> float:
        return self.pair.cost


# Relative CPU cost of a fit or a search (the costliest are started first on a pool); unlisted: 1.
COSTS = {"lstm": 10.0, "dbpnet-cal": 4.0, "dbpnet": 4.0, "bpinn": 2.0, "pinn": 1.5, "apinn": 1.5, "sllm": 1.5}


def _origin(name: str) -> str:
    cls = estimators.get(name)
    return f"{cls.__module__}:{cls.__qualname__}"


def _register(name: str, origin: str) -> None:
    """Make ``name`` creatable in this process (a plug-in registered in the parent is imported again in a worker)."""
    try:
        estimators.get(name)
    except ValueError:
        estimators.plug_in(origin)


def _pair_task(cand: Candidate, seed: int, config: RunConfig, scenario: BenchScenario, layout: res.Layout, dataset: Dataset,
               split: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]], base: dict[str, Any], chosen: dict[str, Any]) -> PairTask:
    overrides = estimator_config(cand, config.preset, seed, config.inputs, chosen)
    est = estimators.create(cand.estimator, **overrides)
    est_config = json.loads(json.dumps(dataclasses.asdict(est.config), default=str))
    fingerprint = _sha256({**base, "estimator": cand.estimator, "config": est_config})
    return PairTask(cand, seed, config, scenario, layout.root, dataset, split, fingerprint, est_config, overrides, _origin(cand.estimator))


def _pair_files(task: PairTask) -> dict[str, Path]:
    layout = res.Layout(task.root)
    return {"record": layout.pair(task.cand.label, task.seed, ".json"), "rows": layout.pair(task.cand.label, task.seed, ".parquet"),
            "model": layout.model(task.cand.label, task.seed), "arrays": layout.pair(task.cand.label, task.seed, ".npz"),
            "predictions": layout.predictions(task.cand.label, task.seed), "uncertainty": layout.pair(task.cand.label, task.seed, uncertainty.SUFFIX)}


def _score_fingerprint(task: PairTask, folds: Sequence[FoldTask]) -> str:
    """What a pair's scoring depends on: its fit, and its cross-vehicle folds (none: the fit's fingerprint)."""
    return task.fingerprint if not folds else _sha256({"fit": task.fingerprint, "folds": [f.fingerprint for f in folds]})


def _reuse_pair(task: PairTask, score_fingerprint: str, layout: res.Layout, display: Display) -> tuple[pd.DataFrame, Pair] | None:
    files = _pair_files(task)
    reused = _reuse(files.pop("record"), task.fingerprint, files, task.tag, display, score_fingerprint)
    if reused is None:
        return None
    record, rows = reused
    return rows, Pair(task.cand.label, task.seed, True, record["fit_s"], record["predict_s"], record["test_samples"])


def _reuse_fit(task: PairTask, display: Display) -> Fitted | None:
    """The stored fit of a pair whose fit is unchanged but whose scoring is not (its record's ``fingerprint`` matches
    and its model still has the recorded checksum): scored again without training; else None (train it)."""
    files = _pair_files(task)
    try:
        record = json.loads(files["record"].read_text())
        model_sha = record["files_sha256"]["model"] if record.get("fingerprint") == task.fingerprint else None
    except (OSError, ValueError, TypeError, KeyError):
        return None
    if model_sha is None or not files["model"].is_file() or sha256_file(files["model"]) != model_sha:
        return None
    display.log(f"{task.tag}: fit reused, scoring again")
    fit_record = record.get("fit_record")
    return Fitted(model_sha, float(record["fit_s"]), fit_record, _stop_note(fit_record))


def _reuse_fold(task: FoldTask, display: Display) -> bool:
    """Whether a fold's stored prediction can be reused: its record has the fold's fingerprint and its arrays their checksum."""
    files = task.files()
    try:
        record = json.loads(files["record"].read_text())
        ok = record.get("fingerprint") == task.fingerprint and sha256_file(files["arrays"]) == record["files_sha256"]["arrays"]
    except (OSError, ValueError, TypeError, KeyError):
        return False
    if ok:
        display.log(f"{task.tag}: reused (finished earlier)")
    return ok


def fit_fold(task: FoldTask, display: Display | None = None) -> list[str]:
    """Train one cross-vehicle fold (in this process or a worker) and store its prediction of the fold's validation
    vehicles with their truths and run ids (:func:`benchmark.uncertainty.save_fold`); its record last. No test frame is read."""
    pair, fold = task.pair, task.fold
    _register(pair.cand.estimator, pair.origin)
    train, val = _frames(pair.dataset, (fold.train, fold.val, ()), ("train", "val"))
    est, fit_s = _train(pair, train, val, task.tag, display)
    files = task.files()
    uncertainty.save_fold(files["arrays"], val[list(TARGETS)].to_numpy(float), est.predict(val), val[RUN_KEY].to_numpy(dtype=str))
    fit_record = _fit_record(est)
    res.write_json({"label": pair.cand.label, "seed": pair.seed, "fingerprint": task.fingerprint, "fold": fold.to_dict(), "fit_s": fit_s,
                    "fit_record": fit_record, "files_sha256": {"arrays": sha256_file(files["arrays"])}}, files["record"])
    note = _stop_note(fit_record)
    return [f"{task.tag}: trained ({fit_s:.1f} s{note}{'' if display is not None else f', worker {os.getpid()}'})"]


def _fold_scores(task: FoldTask) -> tuple[np.ndarray, estimators.Prediction, np.ndarray]:
    """A fold's stored (truths, prediction, run ids) on its validation vehicles, checked against its record."""
    files = task.files()
    record = json.loads(files["record"].read_text())
    if record.get("fingerprint") != task.fingerprint or sha256_file(files["arrays"]) != record["files_sha256"]["arrays"]:
        raise RuntimeError(f"{task.tag}: {files['arrays']} changed between its training and the pair's scoring")
    return uncertainty.load_fold(files["arrays"])


_FRAMES: dict[tuple[str, str, tuple[str, ...]], pd.DataFrame] = {}


def _frames(dataset: Dataset, split: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]], parts: tuple[str, ...]) -> list[pd.DataFrame | None]:
    """The split's frames of ``parts`` (train, val, test), read (verified) once per worker process; None for an empty part."""
    out: list[pd.DataFrame | None] = []
    for part in parts:
        ids = split[("train", "val", "test").index(part)]
        key = (str(dataset.root), dataset.content_hash, ids)
        if key not in _FRAMES and ids:
            if len(_FRAMES) > 3:
                _FRAMES.clear()  # two splits at a time (a pair's and a cross-vehicle fold's)
            _FRAMES[key] = dataset.frames(ids)
        out.append(_FRAMES.get(key))
    return out


def _train(task: PairTask, train: pd.DataFrame, val: pd.DataFrame | None, tag: str,
           display: Display | None) -> tuple[estimators.Estimator, float]:
    """The pair's estimator, created with its overrides and fitted on ``train`` / ``val`` (with the display's progress
    if any), and the fit's wall time (s)."""
    est = estimators.create(task.cand.estimator, **task.overrides)
    t0 = time.perf_counter()
    if display is not None:
        with display.training(f"{tag}: training") as progress:
            est.fit(train, val, progress=progress)
    else:
        est.fit(train, val)
    return est, time.perf_counter() - t0


def fit_pair(task: PairTask, data: tuple[pd.DataFrame, pd.DataFrame | None] | None = None,
             display: Display | None = None) -> tuple[Fitted, list[str]]:
    """Train one pair on its training and validation frames (in this process or a worker) and store its model; its
    checksum, timing and learning curve, and the lines it logged. No test frame is read here."""
    _register(task.cand.estimator, task.origin)
    train, val = data if data is not None else _frames(task.dataset, task.split, ("train", "val"))
    est, fit_s = _train(task, train, val, task.tag, display)
    model = est.save(_pair_files(task)["model"])
    fit_record = _fit_record(est)
    fitted = Fitted(sha256_file(model), fit_s, fit_record, _stop_note(fit_record))
    return fitted, [f"{task.tag}: trained ({fit_s:.1f} s{fitted.note}{'' if display is not None else f', worker {os.getpid()}'})"]


def score_pair(task: ScoreTask, data: tuple[pd.DataFrame | None, pd.DataFrame] | None = None) -> tuple[pd.DataFrame, Pair, list[str]]:
    """Score and store one trained pair (in this process or a worker): its stored model (checked against the fit's
    checksum) on the test frames, calibrated on the validation frames; returns its results rows, its timing and the
    lines it logged. The pair's record is written last: the pair counts as finished once it is there."""
    pair = task.pair
    _register(pair.cand.estimator, pair.origin)
    val, test = data if data is not None else _frames(pair.dataset, pair.split, ("val", "test"))
    files = _pair_files(pair)
    if sha256_file(files["model"]) != task.fitted.model_sha256:
        raise RuntimeError(f"{pair.tag}: {files['model']} changed between its training and its scoring")
    est = estimators.Estimator.load(files["model"])
    truth = test[list(TARGETS)].to_numpy(float)
    window = slice(*task.window)
    t0 = time.perf_counter()
    pred = est.predict(test)
    predict_s = time.perf_counter() - t0
    names = metrics.metric_names(pair.cand.estimator, pred.std is not None)
    keys = {"estimator": pair.cand.label, "scenario": pair.scenario.name, "split": pair.config.split, "seed": pair.seed}
    table = res.frame(metrics.score(truth, pred.mean, pred.std, test[VEHICLE_KEY].to_numpy(), names, **keys)
                      + _calibrated_rows(est, val, test, pred, files["uncertainty"], keys, [_fold_scores(f) for f in task.folds]))
    res.write_parquet(table, files["rows"])
    arrays = {"window_mean": pred.mean[window], "errors": (pred.mean - truth)[:: max(1, -(-len(truth) // MAX_STORED_ERRORS))].astype(np.float32)}
    manoeuvres, by_manoeuvre, samples = metrics.grouped_rmse(truth, pred.mean, test["scenario"].to_numpy())
    binned = metrics.binned_errors(truth, pred.mean, np.abs(test[report.AY_COLUMN].to_numpy(float)), np.array(task.ay_edges))
    arrays.update(manoeuvres=np.array(manoeuvres), manoeuvre_rmse=by_manoeuvre, manoeuvre_samples=samples,
                  ay_rmse=binned["rmse"], ay_mae=binned["mae"], ay_samples=binned["count"])
    if pred.std is not None:
        arrays["window_std"] = pred.std[window]
    arrays.update(_run_sums(test, truth, pred.mean))
    fileio.atomic_write(files["arrays"], lambda tmp: np.savez(tmp, **arrays))
    res.write_predictions(files["predictions"], pair.cand.label, pair.seed, test[list(res.PREDICTION_KEYS[2:])], CORNERS,
                          truth, pred.mean, pred.std)
    rmse = float(table[(table.metric == "rmse") & (table.vehicle == res.ALL) & (table.wheel == res.ALL)].value.iloc[0])
    sha = {name: sha256_file(files[name]) for name in ("rows", "model", "arrays", "predictions", "uncertainty")}
    res.write_json({"label": pair.cand.label, "estimator": pair.cand.estimator, "seed": pair.seed, "fingerprint": pair.fingerprint,
                    "score_fingerprint": task.score_fingerprint, "config": pair.est_config, "fit_s": task.fitted.fit_s, "predict_s": predict_s, "test_samples": len(test), "rmse_N": rmse,
                    "fit_record": task.fitted.fit_record, "files_sha256": sha}, files["record"])
    lines = [f"{pair.tag}: RMSE {rmse:.3f} N (fit {task.fitted.fit_s:.1f} s{task.fitted.note})"]
    return table, Pair(pair.cand.label, pair.seed, False, task.fitted.fit_s, predict_s, len(test)), lines


def _run_sums(test: pd.DataFrame, truth: np.ndarray, mean: np.ndarray) -> dict[str, np.ndarray]:
    """Per test run and wheel: sum of squared errors, samples and largest |error| (the intervals' statistics)."""
    runs = intervals.PairRuns.from_errors(mean - truth, test[RUN_KEY].to_numpy())
    return {"run_ids": runs.run_ids, "run_sse": runs.sse, "run_samples": runs.samples, "run_max_abs": runs.max_abs}


def _fit_record(est: estimators.Estimator) -> dict[str, Any] | None:
    """The pair's learning curve and stop reason (:class:`estimators.base.FitRecord`), JSON-ready; None if nothing was trained by epochs."""
    record = getattr(est, "fit_record_", None)
    return None if record is None else record.to_dict()


def _stop_note(record: dict[str, Any] | None) -> str:
    """``, 23 epochs, converged`` for the log line of a learned estimator from its fit record (:func:`_fit_record`; '' for None)."""
    return "" if record is None else f", {record['epochs']} epochs, {record['stop_reason']}"


# ---------------------------------------------------------------------------------------------
# Calibrated uncertainty (benchmark.uncertainty): validation first, the test split after
# ---------------------------------------------------------------------------------------------

def _calibrated_rows(est: estimators.Estimator, val: pd.DataFrame | None, test: pd.DataFrame, pred: estimators.Prediction,
                     path: Path, keys: dict[str, Any],
                     folds: Sequence[tuple[np.ndarray, estimators.Prediction, np.ndarray]] = ()) -> list[dict[str, Any]]:
    """The calibration step of one pair: calibrators fitted on the validation runs' predictions alone (and with
    ``folds``, the other folds' held-out scores: the cross-vehicle conformal), then applied to the test prediction
    ``pred``; writes the pair's uncertainty file and returns the calibrated variants' rows."""
    truth = test[list(TARGETS)].to_numpy(float)
    val_pred, calibrators = None, {}
    if val is not None and len(val):
        val_pred = est.predict(val)
        val_truth, val_runs = val[list(TARGETS)].to_numpy(float), val[RUN_KEY].to_numpy()
        calibrators = uncertainty.fit_calibrators(val_truth, val_pred, val_runs)
        if folds:
            calibrators[uncertainty.CROSS_VEHICLE] = uncertainty.fit_cross_vehicle([(val_truth, val_pred, val_runs), *folds])
    dists = uncertainty.variants(keys["estimator"], pred, calibrators)
    uncertainty.save_pair(path, calibrators, val_pred, pred, uncertainty.diagnostics(truth, dists))
    return uncertainty.score_variants(truth, test[VEHICLE_KEY].to_numpy(), dists, skip=(keys["estimator"],), **keys)


ENSEMBLE_SEED = -1  # the seed column of an ensemble's rows: every training seed combined


def _ensembles(config: RunConfig, candidates: Sequence[Candidate], scenario: BenchScenario, layout: res.Layout,
               val: pd.DataFrame | None, test: pd.DataFrame, folds: Sequence[Fold] = ()) -> tuple[pd.DataFrame, dict[str, np.ndarray]]:
    """With ``config.ensemble`` and several seeds: every candidate's seeds as one ensemble, calibrated on validation
    (and across vehicles with ``folds``, each fold's seeds as one ensemble: :func:`benchmark.uncertainty.ensemble_variants`);
    its results rows and reliability / PIT diagnostics."""
    if not config.ensemble or len(config.seeds) < 2 or val is None or not len(val):
        return res.frame([]), {}
    truth = test[list(TARGETS)].to_numpy(float)
    val_truth, val_runs = val[list(TARGETS)].to_numpy(float), val[RUN_KEY].to_numpy()
    rows: list[dict[str, Any]] = []
    diag: dict[str, np.ndarray] = {}
    for cand in candidates:
        paths = [layout.pair(cand.label, seed, uncertainty.SUFFIX) for seed in config.seeds]
        fold_paths = [[FoldTask.path(layout, cand.label, seed, fold, ".npz") for seed in config.seeds] for fold in folds]
        dists = uncertainty.ensemble_variants(cand.label, paths, val_truth, val_runs, fold_paths)
        rows += uncertainty.score_variants(truth, test[VEHICLE_KEY].to_numpy(), dists, errors=(cand.label + uncertainty.ENSEMBLE,),
                                           estimator=cand.label, scenario=scenario.name, split=config.split, seed=ENSEMBLE_SEED)
        diag.update(uncertainty.diagnostics(truth, dists))
    return res.frame(rows), diag


def _uncertainty_plots(config: RunConfig, candidates: Sequence[Candidate], layout: res.Layout, scenario: BenchScenario,
                       ensemble_diag: dict[str, np.ndarray]) -> list[tuple[str, Path]]:
    """Reliability diagram and PIT histograms of every variant (first training seed, and the ensembles)."""
    seed = min(config.seeds)
    diag: dict[str, np.ndarray] = {}
    for cand in candidates:
        path = layout.pair(cand.label, seed, uncertainty.SUFFIX)
        if path.is_file():
            with np.load(path) as f:
                diag.update({k: f[k] for k in f.files if k.startswith(("reliability/", "pit/"))})
    diag.update(ensemble_diag)
    titles = {k: t for k, t in report.variant_titles(context(config).titles, [k.split("/", 1)[1] for k in diag if k.startswith("pit/")]).items()
              if f"pit/{k}" in diag}
    if not titles:
        return []
    where = f"{scenario.title}, split '{config.split}' (test; seed {seed}, ensembles over every seed)"
    return [("Reliability diagram: nominal against observed coverage of the central intervals",
             report.plot_reliability(layout.plots / "reliability.png", f"Reliability, {where}", metrics.ECE_LEVELS,
                                     {t: diag[f"reliability/{k}"] for k, t in titles.items()})),
            ("PIT histograms (flat when calibrated)",
             report.plot_pit(layout.plots / "pit.png", f"PIT, {where}", {t: diag[f"pit/{k}"] for k, t in titles.items()}))]


# ---------------------------------------------------------------------------------------------
# Executors: the pairs one after another here, on local processes or on Ray
# ---------------------------------------------------------------------------------------------

def _worker_init() -> None:
    """One thread per worker: OMP & co. come from the environment (set before the spawn), torch's here."""
    import torch

    torch.set_num_threads(1)


def _parallel(config: RunConfig) -> bool:
    """Whether the searches and pairs go to workers: Ray, or more than one local process (:func:`training_workers`)."""
    return config.executor == "ray" or training_workers(config) > 1


def training_workers(config: RunConfig) -> int:
    """Local processes for the searches and pairs: ``workers``, else the preset's, else one per core."""
    return config.workers or config.preset.workers or os.cpu_count() or 1


T = TypeVar("T")


def _parallel_map(fn: Callable[[T], Any], tasks: list[T], config: RunConfig, log: Callable[[str], None], what: str) -> Iterator[tuple[T, Any]]:
    """``(task, fn(task))`` on the workers (local processes, or Ray tasks), the costliest tasks started first, in the
    order they finish; the first failure cancels the rest and is raised."""
    if not tasks:
        return
    order = sorted(range(len(tasks)), key=lambda i: (-getattr(tasks[i], "cost", 1.0), i))
    queued = [tasks[i] for i in order]
    workers = config.workers or (None if config.executor == "ray" else training_workers(config))
    log(f"{what} on " + (f"{min(workers or 1, len(tasks))} local processes" if config.executor == "process" else
                         f"Ray ({config.ray_address or 'local'}{'' if workers is None else f', {workers} at a time'})"))
    if config.executor == "ray":
        import ray

        runner = ray_map(ray, fn, queued, workers)
    else:
        position = {id(task): i for i, task in enumerate(queued)}
        runner = process_map(fn, queued, workers or 1, order=lambda task: position[id(task)], initializer=_worker_init)
    try:
        for task, outcome in runner:
            if isinstance(outcome, BaseException):
                raise outcome
            yield task, outcome
    finally:
        runner.close()


def _tagged(display: Display, scenario: BenchScenario) -> Callable[[str], None]:
    return lambda line: display.log(f"[{scenario.name}] {line}")


def _pair_of(task: PairTask | FoldTask) -> PairTask:
    return task.pair if isinstance(task, FoldTask) else task


def _fit_job(task: PairTask | FoldTask) -> tuple[Fitted | None, list[str]]:
    pair = _pair_of(task)
    _in_worker(pair.dataset, pair.cand.estimator, pair.origin)
    return (None, fit_fold(task)) if isinstance(task, FoldTask) else fit_pair(task)


def _score_job(task: ScoreTask) -> tuple[pd.DataFrame, Pair, list[str]]:
    _in_worker(task.pair.dataset, task.pair.cand.estimator, task.pair.origin)
    return score_pair(task)


_VEHICLES_READY: set[tuple[str, str]] = set()  # datasets whose vehicles this process has registered


def _in_worker(dataset: Dataset, name: str, origin: str) -> None:
    """A worker's set-up for a task: one torch thread, the dataset's vehicles loadable by name with the parameters
    stored in its runs (as :func:`run_scenario` made them in the parent), the estimator registered."""
    _worker_init()
    key = (str(dataset.root), dataset.content_hash)
    if key not in _VEHICLES_READY:
        register_vehicles(dataset, lambda line: None)
        _VEHICLES_READY.add(key)
    _register(name, origin)


def _fit_pairs(tasks: list[PairTask | FoldTask], config: RunConfig, display: Display,
               data: tuple[pd.DataFrame | None, pd.DataFrame | None]) -> Iterator[tuple[tuple[str, int], Fitted | None]]:
    """Train every pair and cross-vehicle fold (here one after another, or on the workers); ``((label, seed), Fitted)``
    as they finish (None for a fold)."""
    if not tasks:
        return
    if not _parallel(config):
        for task in tasks:
            fitted, lines = ((None, fit_fold(task, display)) if isinstance(task, FoldTask)
                             else fit_pair(task, data, display))  # type: ignore[arg-type]
            for line in lines:
                display.log(line)
            yield (_pair_of(task).cand.label, _pair_of(task).seed), fitted
        return
    n_folds = sum(isinstance(t, FoldTask) for t in tasks)
    what = f"training {len(tasks) - n_folds} pairs" + (f" and {n_folds} cross-vehicle folds" if n_folds else "")
    for task, (fitted, lines) in _parallel_map(_fit_job, tasks, config, _tagged(display, _pair_of(tasks[0]).scenario), what):
        for line in lines:
            display.log(line)
        yield (_pair_of(task).cand.label, _pair_of(task).seed), fitted


def _score_pairs(tasks: list[ScoreTask], config: RunConfig, display: Display,
                 data: tuple[pd.DataFrame | None, pd.DataFrame]) -> Iterator[tuple[ScoreTask, tuple[pd.DataFrame, Pair]]]:
    """Score every trained pair on the test split (here, or on the workers); ``(task, (rows, timing))`` as they finish."""
    if not tasks:
        return
    runner = (((task, score_pair(task, data)) for task in tasks) if not _parallel(config) else
              _parallel_map(_score_job, tasks, config, _tagged(display, tasks[0].pair.scenario), f"scoring {len(tasks)} pairs"))
    for task, (table, pair, lines) in runner:
        for line in lines:
            display.log(line)
        yield task, (table, pair)


@contextmanager
def _ray_session(config: RunConfig) -> Iterator[None]:
    """With the ray executor, one Ray (:func:`datagen.generate.ray_session`) for the generation and the pairs."""
    if config.executor != "ray":
        yield
        return
    with ray_session(config.ray_address, config.workers):
        yield


def _reuse(record_path: Path, fingerprint: str, files: dict[str, Path], tag: str,
           display: Display, score_fingerprint: str | None = None) -> tuple[dict[str, Any], pd.DataFrame] | None:
    """A finished pair's record and results rows, or None (train it): no record, another fingerprint (or scoring
    fingerprint: a record without one was scored on its fit alone), or a file missing, changed since it was written
    or unreadable (a line says why; the pair is then trained again, or scored again where its model is intact:
    :func:`_reuse_fit`)."""
    if not record_path.is_file():
        return None
    try:
        record = json.loads(record_path.read_text())
        if not isinstance(record, dict):
            raise TypeError("not a JSON object")
    except (OSError, ValueError, TypeError) as exc:
        display.log(f"{tag}: not reused (its record is unreadable: {exc})")
        return None
    if record.get("fingerprint") != fingerprint:
        return None
    if score_fingerprint is not None and record.get("score_fingerprint", fingerprint) != score_fingerprint:
        return None
    expected = record.get("files_sha256")
    if not isinstance(expected, dict) or set(expected) != set(files):
        display.log(f"{tag}: not reused (its record has no file checksums)")
        return None
    for name, path in files.items():
        if not path.is_file() or sha256_file(path) != expected[name]:
            display.log(f"{tag}: not reused ({path.name} is missing or changed since it was written)")
            return None
    try:
        rows = res.read(files["rows"])
    except (OSError, ValueError, pa.ArrowException) as exc:
        display.log(f"{tag}: not reused ({files['rows'].name} is unreadable: {' '.join(str(exc).split())})")
        return None
    display.log(f"{tag}: reused (finished earlier)")
    return record, rows


def _rows(dataset: Dataset, run_ids: Sequence[str]) -> int | None:
    """Samples in the runs, from the manifest (None where it does not say)."""
    rows = dataset.runs.set_index("run_id").loc[list(run_ids), "rows"] if "rows" in dataset.runs.columns else None
    return None if rows is None or rows.isna().any() else int(rows.sum())


def _spun_runs(dataset: Dataset) -> list[str]:
    """Run ids of the dataset's runs that spun out (manifest ``spun``), sorted."""
    if "spun" not in dataset.runs.columns:
        return []
    return sorted(dataset.runs.loc[dataset.runs["spun"].fillna(False).astype(bool), "run_id"].astype(str))


def _record(config: RunConfig, scenario: BenchScenario, layout: res.Layout, dataset: Dataset, display: Display) -> Path:
    """A Rerun recording of the test run holding the most severe window: the vehicle in 3D (the run simulated
    again, a pure function of vehicle, scenario and seed) and truth against every estimator (first seed)."""
    from datagen.record import record_predictions
    from scenarios.runner import simulate
    from suspension_sim.variation import instance_for_run
    from suspension_sim.vehicle import load_vehicle

    run_id = str(np.load(layout.window)["run_id"])
    row = dataset.runs.set_index("run_id").loc[run_id]
    display.log(f"[{scenario.name}] simulating {run_id} again for the recording")
    vehicle = load_vehicle(row["vehicle"])
    level = row["variation"] if "variation" in row and isinstance(row["variation"], str) else "none"  # a dataset from before variation: none
    instance = instance_for_run(vehicle, level, row["scenario"], int(row["seed"]))
    raw = simulate(instance.vehicle, row["scenario"], int(row["seed"]), duration_s=dataset.spec.duration_s)
    frames = dataset.frames([run_id])
    seed = min(config.seeds)
    predictions = {c.label: estimators.Estimator.load(layout.model(c.label, seed)).predict(frames) for c in config.candidates}
    path = record_predictions(layout.root / "recordings" / f"{run_id.replace('/', '_')}.rrd", raw, frames, predictions,
                              vehicle=instance.vehicle)
    display.log(f"[{scenario.name}] recorded {run_id} to {path}")
    return path


def _splits_record(dataset: Dataset, split: Split, config: RunConfig, folds: Sequence[Fold] = ()) -> dict[str, Any]:
    return {"dataset": {"config_hash": dataset.config_hash, "content_hash": dataset.content_hash, "root": str(dataset.root)},
            "config": dataclasses.asdict(config.preset.split), **split.to_dict(),
            **({"cross_vehicle_folds": [f.to_dict() for f in folds]} if folds else {})}


def _sha256(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def _header(config: RunConfig) -> dict[str, Any]:
    return {"command": config.command, "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "argv": sys.argv, "preset": dataclasses.asdict(config.preset), "split": config.split, "seeds": list(config.seeds),
            "candidates": [dataclasses.asdict(c) for c in config.candidates], "versions": versions(VERSIONED, interpreter=True)}
