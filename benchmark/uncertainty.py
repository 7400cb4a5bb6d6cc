"""The benchmark's calibration step and seed ensembles: calibrated variants of every estimator, their rows and diagnostics.

For every trained (estimator, seed) pair, :func:`fit_calibrators` fits one
:class:`estimators.calibration.Calibrator` per method of :data:`CALIBRATIONS` on the *validation*
runs alone (it receives the validation truths, predictions and run ids, nothing of the test split);
the test predictions are read only afterwards, by :func:`variants`, which gives the raw predictive
distribution (probabilistic estimators only) and the calibrated ones under the labels
``<label>+conformal`` and ``<label>+scaled``. Point estimators get intervals this way.

On the ``unseen-vehicle`` split the pair also gets ``<label>+xv-conformal`` (:func:`fit_cross_vehicle`):
one validation vehicle is one draw of "a car no fit has seen", so the benchmark trains the same
configuration once more per other non-test vehicle (:func:`benchmark.splits.vehicle_folds`), scores
each of those fits on the vehicle it left out, and calibrates the pair's own model on the pooled
scores of every fold, each held-out vehicle weighted equally (the K-fold cross-conformal of Vovk
2015 and Barber et al. 2021, with the pair's model rather than the fold models predicting the test
split). The fold fits see no test frame either.

With ``ensemble`` (``bench run --ensemble``), the training seeds of one candidate become one
predictive distribution (:func:`estimators.calibration.ensemble`), scored as ``<label>-ensemble``
and calibrated on the ensemble's validation predictions like a single model.

Per pair, :func:`save_pair` writes ``pairs/<label>-seed<k>.uncertainty.npz``: the calibrators
(``calibrator/<method>/<field>``, read back by :func:`load_calibrators`, so
``calibrated_online(Estimator.load(model), calibrators[method])`` serves the calibrated std), the
validation and test predictions (float32; for the ensembles) and per variant the reliability curve
(observed coverage at :data:`benchmark.metrics.ECE_LEVELS`) and the PIT histogram of the test split.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmark import metrics
from estimators.base import Prediction
from estimators.calibration import Calibrator, Predictive, ensemble, gaussian
from suspension_sim import fileio

CALIBRATIONS = {"conformal": "+conformal", "variance-scaling": "+scaled"}  # method -> label suffix
CROSS_VEHICLE = "cross-vehicle"  # the calibrator key of the cross-vehicle conformal (a conformal Calibrator fitted with groups)
SUFFIXES = {**CALIBRATIONS, CROSS_VEHICLE: "+xv-conformal"}  # calibrator key -> label suffix
TITLE_SUFFIXES = {"+conformal": " + conformal", "+scaled": " + var. scaling", "+xv-conformal": " + cross-vehicle conformal",
                  "-ensemble": " ensemble"}
ENSEMBLE = "-ensemble"
SUFFIX = ".uncertainty.npz"
MIN_POINT_SEEDS = 3  # seeds a point estimator's ensemble needs (its spread is the seeds' disagreement alone)


def fit_calibrators(val_truth: np.ndarray, val_pred: Prediction, val_runs: np.ndarray) -> dict[str, Calibrator]:
    """One calibrator per method, from the validation split alone."""
    return {method: Calibrator.fit(val_truth, val_pred, val_runs, method) for method in CALIBRATIONS}


def fit_cross_vehicle(folds: Sequence[tuple[np.ndarray, Prediction, np.ndarray]]) -> Calibrator:
    """The cross-vehicle conformal calibrator (module docstring) from every fold's (truths, prediction, run ids) on
    the vehicles it held out, the pair's own validation first; each fold weighs the same."""
    truth = np.concatenate([t for t, _, _ in folds])
    mean = np.concatenate([p.mean for _, p, _ in folds])
    stds = [p.std for _, p, _ in folds]
    if any(s is None for s in stds) and not all(s is None for s in stds):
        raise ValueError("cross-vehicle calibration: some folds have a std and some do not")
    std = None if stds[0] is None else np.concatenate(stds)  # type: ignore[arg-type]
    runs = np.concatenate([np.asarray(r).astype(str) for _, _, r in folds])
    groups = np.concatenate([np.full(len(t), i) for i, (t, _, _) in enumerate(folds)])
    return Calibrator.fit(truth, Prediction(mean, std), runs, "conformal", groups=groups)


def variants(label: str, pred: Prediction, calibrators: Mapping[str, Calibrator]) -> dict[str, Predictive]:
    """Variant label -> predictive distribution of ``pred``: the raw one (if it has a std), then each calibrated one."""
    out: dict[str, Predictive] = {} if pred.std is None else {label: gaussian(pred)}
    for method, cal in calibrators.items():
        out[label + SUFFIXES[method]] = cal.apply(pred)
    return out


def variant_labels(label: str, ensemble_too: bool = True) -> list[str]:
    """Every label a candidate's rows may have, in the report's order: raw, calibrated, ensemble, calibrated ensemble."""
    bases = [label, label + ENSEMBLE] if ensemble_too else [label]
    return [b + s for b in bases for s in ("", *SUFFIXES.values())]


def variant_title(label: str, base_label: str, base_title: str) -> str:
    """The row title of a variant label of the candidate ``base_label`` (titled ``base_title``)."""
    rest, title = label[len(base_label):], base_title
    for suffix in (ENSEMBLE, *SUFFIXES.values()):
        if rest.startswith(suffix):
            title += TITLE_SUFFIXES[suffix]
            rest = rest[len(suffix):]
    return title


def score_variants(truth: np.ndarray, vehicles: np.ndarray, dists: Mapping[str, Predictive], skip: Sequence[str] = (),
                   errors: Sequence[str] = (), **keys: Any) -> list[dict[str, Any]]:
    """Results rows of the uncertainty metrics of every variant but ``skip`` (the raw rows the pair already has);
    the variants in ``errors`` (an ensemble's own mean) get RMSE and MaxError too."""
    rows: list[dict[str, Any]] = []
    for label, dist in dists.items():
        if label not in skip:
            names = (metrics.POINT_METRICS if label in errors else ()) + metrics.PROBABILISTIC_METRICS
            rows += metrics.score(truth, dist.mean, dist.std, vehicles, names, dist, **{**keys, "estimator": label})
    return rows


def diagnostics(truth: np.ndarray, dists: Mapping[str, Predictive]) -> dict[str, np.ndarray]:
    """Per variant: the reliability curve and the PIT histogram of the truths (all wheels pooled)."""
    out: dict[str, np.ndarray] = {}
    for label, dist in dists.items():
        out[f"reliability/{label}"] = metrics.reliability(truth, dist)
        out[f"pit/{label}"] = metrics.pit_histogram(truth, dist)
    return out


def save_pair(path: Path, calibrators: Mapping[str, Calibrator], val_pred: Prediction | None, test_pred: Prediction,
              diag: Mapping[str, np.ndarray]) -> Path:
    """The pair's uncertainty file (module docstring), written atomically; without validation: no calibrators."""
    arrays: dict[str, np.ndarray] = dict(diag)
    for part, pred in (("val", val_pred), ("test", test_pred)):
        if pred is not None:
            arrays[f"{part}_mean"] = pred.mean.astype(np.float32)
            if pred.std is not None:
                arrays[f"{part}_std"] = pred.std.astype(np.float32)
    for method, cal in calibrators.items():
        for field, value in cal.state().items():
            arrays[f"calibrator/{method}/{field}"] = np.asarray(value)
    return fileio.atomic_write(path, lambda tmp: np.savez(tmp, **arrays))


def load_calibrators(path: Path) -> dict[str, Calibrator]:
    """The calibrators of a pair's uncertainty file, by method."""
    with np.load(path) as f:
        states: dict[str, dict[str, Any]] = {}
        for key in f.files:
            if key.startswith("calibrator/"):
                _, method, field = key.split("/")
                states.setdefault(method, {})[field] = f[key][()] if f[key].ndim == 0 else f[key]
    return {method: Calibrator.from_state(state) for method, state in states.items()}


def load_predictions(path: Path, part: str) -> Prediction:
    """The stored ``val`` or ``test`` prediction of a pair (float64 again)."""
    with np.load(path) as f:
        std = f[f"{part}_std"].astype(float) if f"{part}_std" in f.files else None
        return Prediction(f[f"{part}_mean"].astype(float), std)


def save_fold(path: Path, truth: np.ndarray, pred: Prediction, runs: np.ndarray) -> Path:
    """A cross-vehicle fold's prediction of its held-out vehicles with their truths and run ids (float32, like the
    pairs' stored predictions; run ids as a table and an index), written atomically."""
    run_ids, run_index = np.unique(np.asarray(runs).astype(str), return_inverse=True)
    arrays = {"mean": pred.mean.astype(np.float32), "truth": np.asarray(truth, np.float32), "run_ids": run_ids,
              "run_index": run_index.astype(np.int32), **({} if pred.std is None else {"std": pred.std.astype(np.float32)})}
    return fileio.atomic_write(path, lambda tmp: np.savez(tmp, **arrays))


def load_fold(path: Path) -> tuple[np.ndarray, Prediction, np.ndarray]:
    """A fold file's (truths, prediction, run ids), float64 again (:func:`save_fold`)."""
    with np.load(path) as f:
        std = f["std"].astype(float) if "std" in f.files else None
        return f["truth"].astype(float), Prediction(f["mean"].astype(float), std), f["run_ids"][f["run_index"]]


def ensemble_variants(label: str, paths: Sequence[Path], val_truth: np.ndarray, val_runs: np.ndarray,
                      folds: Sequence[Sequence[Path]] = ()) -> dict[str, Predictive]:
    """The seed ensemble of one candidate (one stored pair per seed) and its calibrations on the validation runs;
    empty where the seeds do not differ (static, SLLM, EKF: the seed changes nothing), or for a point estimator with
    fewer than :data:`MIN_POINT_SEEDS` seeds: its only spread is the seeds' disagreement, which two seeds estimate
    as |m1 - m2| / 2, zero wherever they agree (a PINN pair on the reduced default gave 95 % intervals of 88 kN)."""
    vals, tests = [load_predictions(p, "val") for p in paths], [load_predictions(p, "test") for p in paths]
    if all(np.array_equal(p.mean, tests[0].mean) for p in tests[1:]):
        return {}
    if any(p.std is None for p in tests) and len(tests) < MIN_POINT_SEEDS:
        return {}
    val, test = ensemble(vals), ensemble(tests)
    if not (np.all(val.std > 0.0) and np.all(test.std > 0.0)):
        return {}
    calibrators = fit_calibrators(val_truth, val, val_runs)
    if folds:  # per fold, every seed's file: the fold's ensemble prediction of its held-out vehicles
        scores = [(val_truth, val, val_runs)]
        for fold in folds:
            seeds = [load_fold(p) for p in fold]
            scores.append((seeds[0][0], ensemble([pred for _, pred, _ in seeds]), seeds[0][2]))
        calibrators[CROSS_VEHICLE] = fit_cross_vehicle(scores)
    return variants(label + ENSEMBLE, test, calibrators)
