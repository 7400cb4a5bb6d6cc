"""Paper-style tables (Markdown and rich) and plots from a results table.

Error cells (RMSE, MaxError: the main table, per wheel, per test vehicle, per manoeuvre) are the
mean over training seeds with its 95 % interval, ``mean [low, high]``, from the two-level
bootstrap over test runs and training seeds (:mod:`benchmark.intervals`, computed from the
pairs' per-run sums by :func:`interval_summary`); the best row is bold only when the paired
interval of its difference to the runner-up excludes zero, otherwise no row is marked. Cells
without intervals (the uncertainty metrics, or a results table alone) are mean +- standard
deviation over the training seeds (ddof = 1; a single seed shows the mean alone), the best row
bold and the second best underlined, as in the paper's Table "Simulation results of force
prediction error (N)".
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from rich.table import Table as RichTable

from benchmark import intervals as iv
from benchmark.results import ALL, Layout
from benchmark.uncertainty import ENSEMBLE, variant_labels, variant_title
from datagen.schema import RUN_KEY, TIME_KEY
from suspension_sim.fileio import atomic_write
from suspension_sim.mjcf import CORNERS

DDOF = 1
WINDOW_S = 5.0
DEFINITIONS = f"""\
- **RMSE** (N): the square root of the mean squared error over all test samples and all four wheels
  (per wheel: that wheel's samples), computed per training seed.
- **MaxError** (N): the largest absolute error over the same samples, per training seed.
- RMSE and MaxError cells: mean over the training seeds [95 % interval]: a bootstrap that resamples the
  test runs and the training seeds together and recomputes the cell from per-run sums (RMSE) and
  maxima (MaxError), percentile interval; a deterministic estimator shows the test-run spread alone.
  A resampled maximum cannot exceed the observed one, so MaxError's upper end is the cell's
  largest seed value: read its interval as the spread below, not a bound above.
  **Bold** only where the paired (same resampled runs and seeds) interval of the best-vs-runner-up
  difference excludes zero; no mark: the best two are not told apart by this test set.
- The other cells are the mean ± standard deviation of the per-seed values over the training seeds
  (sample standard deviation, ddof = {DDOF}); a single seed shows its value alone.
- **NLL**: mean Gaussian negative log-likelihood of the truth under N(mean, std²), nats per sample and wheel.
- **CRPS** (N): mean continuous ranked probability score of that Gaussian (closed form).
- **Cov p %**: fraction of truths inside the central p % interval mean ± z·std; **Width p %** (N): its mean width.
- **NEES**: mean over samples of eᵀP⁻¹e with P = diag(std²) over the four wheels (EKF only); 4 when consistent.
- **ECE**: mean over the nominal levels 5, 10, …, 95 % of |observed − nominal coverage| of the central intervals.
- **+ conformal**: split-conformal intervals fitted on the validation runs only (scores |y − mean| / std, std = 1 for a
  point estimator; per wheel; every validation run weighted equally; finite-sample correction), a non-Gaussian predictive
  distribution: its coverage and width from its own intervals, CRPS by the quantile score, NLL of its Gaussian-equivalent
  std (the NLL-optimal scaling on validation). **+ var. scaling**: N(mean, (s·std)²), one factor s per wheel fitted by NLL
  on the validation runs. **+ cross-vehicle conformal** (split unseen-vehicle): the same conformal scores pooled over
  every non-test vehicle, each scored by a fit of the same configuration that never saw it (one more fit per other
  non-test vehicle, validating on it), each vehicle weighted equally; it applies to the pair's own model. **ensemble**: the training seeds as one mixture (mean of means; variance = mean of variances +
  variance of means), seed −1 in the results table. A calibrated row shares its raw row's mean, so its RMSE is the raw one.
- Deterministic estimators have no uncertainty metrics of their own: n/a (their calibrated rows have intervals).
- Bold: best; underlined: second best (RMSE, MaxError, NLL, CRPS, ECE: lowest; coverage: closest to nominal)."""


@dataclass(frozen=True)
class Cell:
    text: str
    mark: str = ""  # "best", "second" or ""


@dataclass(frozen=True)
class Table:
    title: str
    corner: str
    headers: tuple[str, ...]
    rows: tuple[tuple[str, tuple[Cell, ...]], ...]


@dataclass(frozen=True)
class Context:
    """What the tables need besides the numbers: row and column order and titles."""

    titles: Mapping[str, str]  # estimator label -> row heading, in row order
    scenarios: Mapping[str, str]  # benchmark scenario -> column title, in column order
    heading: str = "Force prediction error (N)"  # the main table's title


def aggregate(results: pd.DataFrame) -> pd.DataFrame:
    """Mean, std (ddof = 1) and number of seeds per estimator, scenario, split, vehicle, wheel and metric."""
    keys = ["estimator", "scenario", "split", "vehicle", "wheel", "metric"]
    g = results.groupby(keys, sort=False)["value"]
    return g.agg(mean="mean", std=lambda v: float(np.std(v, ddof=DDOF)) if len(v) > DDOF else float("nan"),
                 n="count").reset_index()


def format_value(mean: float, std: float, n: int) -> str:
    return f"{mean:.3f}" if n <= DDOF or not np.isfinite(std) else f"{mean:.3f} ± {std:.3f}"


_NOMINAL = {"coverage_50": 0.50, "coverage_80": 0.80, "coverage_90": 0.90, "coverage_95": 0.95}
_MARKED = {"rmse", "max_error", "nll", "crps", "ece", *_NOMINAL}
_HEADERS = {"rmse": "RMSE (N)", "max_error": "MaxError (N)", "nll": "NLL", "crps": "CRPS (N)", "ece": "ECE",
            **{f"coverage_{p}": f"Cov {p} %" for p in (50, 80, 90, 95)}, **{f"width_{p}": f"Width {p} % (N)" for p in (50, 80, 90, 95)},
            "nees": "NEES"}
ERROR_METRICS = ("rmse", "max_error")
# width beside coverage at every level, so a method cannot win by being vague
UNCERTAINTY_METRICS = ("nll", "crps", "ece", "coverage_50", "width_50", "coverage_80", "width_80", "coverage_90", "width_90",
                       "coverage_95", "width_95", "nees")


def _column(agg: pd.DataFrame, labels: Sequence[str], scenario: str, metric: str, vehicle: str, wheel: str,
            ivals: IntervalIndex | None = None) -> list[Cell]:
    if ivals is not None and (scenario, metric, vehicle, wheel, ALL) in ivals.cells:
        return _interval_column(ivals, labels, (scenario, metric, vehicle, wheel, ALL))
    sel = agg[(agg.scenario == scenario) & (agg.metric == metric) & (agg.vehicle == vehicle) & (agg.wheel == wheel)]
    by_label = {r.estimator: r for r in sel.itertuples()}
    means = {lab: by_label[lab].mean for lab in labels if lab in by_label}
    marks: dict[str, str] = {}
    if metric in _MARKED and means:
        target = _NOMINAL.get(metric)
        # ranked at the shown precision, so rows that print the same value share a mark
        score = {lab: round(abs(m - target) if target is not None else m, 3) for lab, m in means.items() if np.isfinite(m)}
        for mark, value in zip(("best", "second"), sorted(set(score.values()))):
            marks.update({lab: mark for lab, v in score.items() if v == value})
    return [Cell(format_value(by_label[lab].mean, by_label[lab].std, by_label[lab].n), marks.get(lab, ""))
            if lab in by_label else Cell("n/a") for lab in labels]


def _table(agg: pd.DataFrame, ctx: Context, title: str, columns: Sequence[tuple[str, str, str, str, str]],
           corner: str = "Method", ivals: IntervalIndex | None = None) -> Table:
    """``columns``: (header, scenario, metric, vehicle, wheel) each."""
    labels = list(ctx.titles)
    cols = [_column(agg, labels, s, m, v, w, ivals) for _, s, m, v, w in columns]
    rows = tuple((ctx.titles[lab], tuple(col[i] for col in cols)) for i, lab in enumerate(labels))
    return Table(title, corner, tuple(h for h, *_ in columns), rows)


def tables(results: pd.DataFrame, ctx: Context, ivals: IntervalIndex | None = None) -> list[Table]:
    """The main table, then per wheel, per test vehicle, per manoeuvre (with ``ivals``) and uncertainty tables of every scenario;
    error cells with intervals where ``ivals`` has them (:func:`interval_index`)."""
    agg = aggregate(results)
    multi = len(ctx.scenarios) > 1
    present = set(agg.estimator)
    variants = variant_titles(ctx.titles, present)
    ensembles = {k: t for k, t in variants.items() if k in ctx.titles or (k.endswith(ENSEMBLE) and k in present)}
    err_ctx, unc_ctx = dataclasses.replace(ctx, titles=ensembles), dataclasses.replace(ctx, titles=variants)
    main = [(f"{t} {_HEADERS[m]}" if multi else _HEADERS[m], s, m, ALL, ALL)
            for s, t in ctx.scenarios.items() for m in ERROR_METRICS]
    out = [_table(agg, err_ctx, ctx.heading, main, ivals=ivals)]
    for s, t in ctx.scenarios.items():
        suffix = f": {t}" if multi else ""
        for m in ERROR_METRICS:
            out.append(_table(agg, err_ctx, f"{_HEADERS[m]} per wheel{suffix}", [(w, s, m, ALL, w) for w in CORNERS], ivals=ivals))
        vehicles = sorted(set(agg[(agg.scenario == s)].vehicle) - {ALL})
        if vehicles:
            out.append(_table(agg, err_ctx, f"RMSE per test vehicle (N){suffix}", [(v, s, "rmse", v, ALL) for v in vehicles], ivals=ivals))
        if ivals is not None and ivals.manoeuvres.get(s):
            out.append(_manoeuvre_table(ivals, err_ctx, s, f"RMSE per manoeuvre (N){suffix}"))
        unc = [(_HEADERS[m], s, m, ALL, ALL) for m in UNCERTAINTY_METRICS]
        out.append(_table(agg, unc_ctx, f"Uncertainty, raw and calibrated (width beside coverage){suffix}", unc))
    return out


def variant_titles(titles: Mapping[str, str], present: Sequence[str] | set[str]) -> dict[str, str]:
    """Row label -> title of every candidate and those of its calibrated and ensemble variants found in ``present``,
    each candidate's variants right after it (raw and calibrated side by side)."""
    present = set(present)
    out: dict[str, str] = {}
    for label, title in titles.items():
        for v in variant_labels(label):
            if v == label or v in present:
                out[v] = variant_title(v, label, title)
    return {k: t for k, t in out.items() if k in present or k in titles}


def to_markdown(table: Table) -> str:
    def cell(c: Cell) -> str:
        return f"**{c.text}**" if c.mark == "best" else f"<u>{c.text}</u>" if c.mark == "second" else c.text

    lines = [f"### {table.title}", "", "| " + " | ".join((table.corner, *table.headers)) + " |",
             "| " + " | ".join(["---"] + [":---:"] * len(table.headers)) + " |"]
    lines += ["| " + " | ".join((name, *(cell(c) for c in cells))) + " |" for name, cells in table.rows]
    return "\n".join(lines) + "\n"


def to_rich(table: Table) -> RichTable:
    out = RichTable(title=table.title)
    width = max([len(table.corner), *(len(name) for name, _ in table.rows)])
    out.add_column(table.corner, no_wrap=True, min_width=width)  # row names are never cut or wrapped
    for header in table.headers:
        out.add_column(header, overflow="fold")
    for name, cells in table.rows:
        out.add_row(name, *(f"[bold]{c.text}[/]" if c.mark == "best" else f"[underline]{c.text}[/]" if c.mark == "second"
                            else c.text for c in cells))
    return out


# ---------------------------------------------------------------------------------------------
# Intervals of the error cells (benchmark.intervals) and the per-manoeuvre table
# ---------------------------------------------------------------------------------------------

ColumnKey = tuple[str, str, str, str, str]  # scenario, metric, vehicle, wheel, manoeuvre (ALL: not filtered)


@dataclass(frozen=True)
class IntervalIndex:
    """The intervals of a summary (or several): per column the cell of every estimator label, and the best-vs-runner-up test."""

    cells: dict[ColumnKey, dict[str, iv.Interval]]
    comparisons: dict[ColumnKey, iv.Comparison]
    manoeuvres: dict[str, list[str]]  # scenario -> its test manoeuvres, in column order


def format_interval(cell: iv.Interval) -> str:
    return f"{cell.value:.1f} [{cell.low:.1f}, {cell.high:.1f}]"


def _interval_column(ivals: IntervalIndex, labels: Sequence[str], key: ColumnKey) -> list[Cell]:
    cells, comparison = ivals.cells[key], ivals.comparisons.get(key)
    best = comparison.best if comparison is not None and comparison.significant else None
    return [Cell(format_interval(cells[lab]), "best" if lab == best else "") if lab in cells else Cell("n/a") for lab in labels]


def _manoeuvre_table(ivals: IntervalIndex, ctx: Context, scenario: str, title: str) -> Table:
    labels = list(ctx.titles)
    names = ivals.manoeuvres[scenario]
    cols = [_interval_column(ivals, labels, (scenario, "rmse", ALL, ALL, m)) for m in names]
    return Table(title, "Method", tuple(names), tuple((ctx.titles[lab], tuple(c[i] for c in cols)) for i, lab in enumerate(labels)))


def _pair_runs(layout: Layout, label: str, seed: int) -> iv.PairRuns | None:
    path = layout.pair(label, seed, ".npz")
    if not path.is_file():
        return None
    p = np.load(path)
    if "run_sse" not in p.files:
        return None
    return iv.PairRuns(p["run_ids"], p["run_sse"], p["run_samples"], p["run_max_abs"])


def interval_summary(layout: Layout, ctx: Context, scenario: str, seeds: Sequence[int], level: float = iv.LEVEL,
                     resamples: int = iv.RESAMPLES) -> dict[str, Any] | None:
    """JSON-ready intervals of one scenario's error cells and the paired best-vs-runner-up tests, from the per-run
    sums that every finished pair stored (estimators with a pair missing for some seed are left out; None if none)."""
    runs: dict[str, list[iv.PairRuns]] = {}
    for label in ctx.titles:
        pairs = [_pair_runs(layout, label, seed) for seed in seeds]
        if all(p is not None for p in pairs) and pairs:
            runs[label] = [p for p in pairs if p is not None]
    if not runs:
        return None
    run_ids = next(iter(runs.values()))[0].run_ids
    parts = np.array([str(r).split("/") for r in run_ids])  # run id: group/scenario/vehicle/seed
    manoeuvres, vehicles = sorted(set(parts[:, 1])), sorted(set(parts[:, 2]))
    columns: list[tuple[str, str, str, str, Any, int | None]] = []  # metric, vehicle, wheel, manoeuvre, rows, wheel index
    for m in ERROR_METRICS:
        columns.append((m, ALL, ALL, ALL, slice(None), None))
        columns += [(m, ALL, w, ALL, slice(None), i) for i, w in enumerate(CORNERS)]
    if len(vehicles) > 1:
        columns += [("rmse", v, ALL, ALL, parts[:, 2] == v, None) for v in vehicles]
    columns += [("rmse", ALL, ALL, name, parts[:, 1] == name, None) for name in manoeuvres]
    cells, comparisons = [], []
    for metric, vehicle, wheel, manoeuvre, rows, index in columns:
        key = {"scenario": scenario, "metric": metric, "vehicle": vehicle, "wheel": wheel, "manoeuvre": manoeuvre}
        stats = {label: iv.stack(pairs, rows, index) for label, pairs in runs.items()}
        for label, st in stats.items():
            cell = iv.cell_interval(st, metric, level, resamples)
            cells.append({"estimator": label, **key, **cell.to_dict(), "seeds": int(st.sse.shape[0]), "test_runs": int(st.sse.shape[1])})
        comparison = iv.compare(stats, metric, level, resamples)
        if comparison is not None:
            comparisons.append({**key, **comparison.to_dict()})
    return {"scenario": scenario, "level": level, "resamples": resamples, "method": "bootstrap over test runs x training seeds, percentile",
            "test_runs": len(run_ids), "manoeuvres": manoeuvres, "cells": cells, "comparisons": comparisons}


def interval_index(summaries: Sequence[Mapping[str, Any]]) -> IntervalIndex | None:
    """The :class:`IntervalIndex` of the ``intervals`` of some scenario summaries (None if none has them)."""
    cells: dict[ColumnKey, dict[str, iv.Interval]] = {}
    comparisons: dict[ColumnKey, iv.Comparison] = {}
    manoeuvres: dict[str, list[str]] = {}
    for summary in summaries:
        data = summary.get("intervals")
        if not data:
            continue
        for c in data["cells"]:
            key = (c["scenario"], c["metric"], c["vehicle"], c["wheel"], c["manoeuvre"])
            cells.setdefault(key, {})[c["estimator"]] = iv.Interval(c["value"], c["low"], c["high"], c["level"])
        for c in data["comparisons"]:
            key = (c["scenario"], c["metric"], c["vehicle"], c["wheel"], c["manoeuvre"])
            d = c["difference"]
            comparisons[key] = iv.Comparison(c["best"], c["runner_up"], iv.Interval(d["value"], d["low"], d["high"], d["level"]))
        manoeuvres[data["scenario"]] = list(data["manoeuvres"])
    return IntervalIndex(cells, comparisons, manoeuvres) if cells else None


# ---------------------------------------------------------------------------------------------
# The most severe window and the plots
# ---------------------------------------------------------------------------------------------

def severe_window(frames: pd.DataFrame, truth: np.ndarray, window_s: float = WINDOW_S) -> tuple[int, int]:
    """Rows [start, stop) of the test window with the largest truth load variation.

    The variation of a window is the largest, over the four wheels, max - min of the true load
    inside it; windows stay inside one run.
    """
    from numpy.lib.stride_tricks import sliding_window_view

    best = (-1.0, 0, len(frames))
    run_ids = frames[RUN_KEY].to_numpy()
    bounds = np.flatnonzero(np.r_[True, run_ids[1:] != run_ids[:-1], True])
    time = frames[TIME_KEY].to_numpy()
    for a, b in zip(bounds[:-1], bounds[1:]):
        dt = float(np.median(np.diff(time[a:b]))) if b - a > 1 else 1.0
        size = int(min(b - a, max(1, round(window_s / dt))))
        view = sliding_window_view(truth[a:b], size, axis=0)  # (starts, 4, size)
        spread = (view.max(axis=-1) - view.min(axis=-1)).max(axis=-1)
        j = int(np.argmax(spread))
        if spread[j] > best[0]:
            best = (float(spread[j]), a + j, a + j + size)
    return best[1], best[2]


AY_COLUMN = "imu_acc_y_m_per_s2"
STEER_COLUMN = "steering_wheel_angle_rad"
AY_STEP = 1.0  # m/s^2: the |a_y| bins of the error-against-lateral-acceleration plot
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
           "tab:cyan", "tab:gray")


def _color(i: int) -> str:
    return _COLORS[i % len(_COLORS)]


def _save(fig: Figure, path: Path, dpi: int = 100) -> Path:
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    return path


def plot_window(path: Path, title: str, time: np.ndarray, truth: np.ndarray, predictions: Mapping[str, tuple[np.ndarray, np.ndarray | None]],
                a_y: np.ndarray | None = None, steering: np.ndarray | None = None) -> Path:
    """One figure for every estimator over the most severe window: per wheel the truth and every estimate
    (left column, the ±2 σ band of a probabilistic one shaded) and every residual (right column), then the
    inputs: lateral acceleration (IMU) and steering-wheel angle."""
    inputs = a_y is not None or steering is not None
    fig = Figure(figsize=(14, 2.1 * (len(CORNERS) + inputs) + 1.0), layout="constrained")
    axes = fig.subplots(len(CORNERS) + inputs, 2, sharex=True, squeeze=False)
    for i, wheel in enumerate(CORNERS):
        ax, res_ax = axes[i]
        ax.plot(time, truth[:, i], color="black", lw=1.6, label="truth")
        for j, (name, (mean, std)) in enumerate(predictions.items()):
            ax.plot(time, mean[:, i], color=_color(j), lw=0.9, label=name)
            if std is not None:
                ax.fill_between(time, mean[:, i] - 2 * std[:, i], mean[:, i] + 2 * std[:, i], color=_color(j), alpha=0.12, lw=0)
            res_ax.plot(time, mean[:, i] - truth[:, i], color=_color(j), lw=0.9, label=name)
        res_ax.axhline(0.0, color="black", lw=0.8)
        ax.set_ylabel(f"{wheel.upper()} Fz (N)")
        res_ax.set_ylabel(f"{wheel.upper()} residual (N)")
        for a in (ax, res_ax):
            a.grid(alpha=0.3)
    axes[0, 0].set_title("truth and estimates (shaded: ± 2 σ)", fontsize=10)
    axes[0, 1].set_title("residual = estimate − truth", fontsize=10)
    if inputs:
        ay_ax, st_ax = axes[-1]
        if a_y is not None:
            ay_ax.plot(time, a_y, color="tab:gray", lw=1.0)
        ay_ax.set_ylabel("a_y, IMU (m/s²)")
        if steering is not None:
            st_ax.plot(time, np.degrees(steering), color="tab:gray", lw=1.0)
        st_ax.set_ylabel("steering-wheel angle (deg)")
        for a in (ay_ax, st_ax):
            a.grid(alpha=0.3)
    for a in axes[-1]:
        a.set_xlabel("time (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 9), fontsize=9)
    fig.suptitle(title)
    return _save(fig, path, 100)


def error_bins(errors: Sequence[np.ndarray], count: int = 80) -> np.ndarray:
    """Shared, symmetric histogram bins over the full range of every finite error (none falls outside)."""
    pooled = np.concatenate([np.asarray(e, float).ravel() for e in errors]) if len(errors) else np.zeros(0)
    pooled = pooled[np.isfinite(pooled)]
    reach = float(np.max(np.abs(pooled))) if pooled.size else 0.0
    reach = reach * (1.0 + 1e-9) if reach > 0 else 1.0
    return np.linspace(-reach, reach, count + 1)


def plot_errors(path: Path, title: str, errors: Mapping[str, np.ndarray]) -> Path:
    return _save(errors_figure(title, errors), path, 100)


def errors_figure(title: str, errors: Mapping[str, np.ndarray]) -> Figure:
    """Per-wheel histograms of the prediction errors, every estimator as a step line, log counts. The bins span
    the full range of all errors (nothing is clipped into an end bin); the extremes are written on each panel."""
    stacked = [np.asarray(e, float).reshape(-1, len(CORNERS)) for e in errors.values()]
    bins = error_bins(stacked)
    fig = Figure(figsize=(13, 8), layout="constrained")
    axes = fig.subplots(2, 2, squeeze=False)
    for i, (ax, wheel) in enumerate(zip(axes.flat, CORNERS)):
        lines = []
        for j, (name, err) in enumerate(zip(errors, stacked)):
            e = err[:, i][np.isfinite(err[:, i])]
            ax.hist(e, bins=bins, histtype="step", color=_color(j), lw=1.2, label=name)
            if e.size:
                lines.append(f"{name}: {e.min():+.0f} … {e.max():+.0f} N")
        ax.set_yscale("log")
        ax.set_xlim(bins[0], bins[-1])
        ax.set_title(f"{wheel.upper()}", fontsize=10)
        ax.set_xlabel("error = estimate − truth (N)")
        ax.set_ylabel("samples (log scale)")
        ax.grid(alpha=0.3)
        ax.text(0.01, 0.98, "range:\n" + "\n".join(lines), transform=ax.transAxes, va="top", ha="left", fontsize=7,
                bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8, "lw": 0.5})
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 9), fontsize=9)
    fig.suptitle(f"{title}; bins of {bins[1] - bins[0]:.3g} N over the full range")
    return fig


def _nanmean(values: np.ndarray) -> np.ndarray:
    """Mean over seeds (axis 0) ignoring nan; an empty bin stays nan (without numpy's warning)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(values, axis=0)


def _mean_std(values: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Mean and sample std (ddof = 1) over seeds (axis 0); std None for one seed."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _nanmean(values), (np.nanstd(values, axis=0, ddof=DDOF) if len(values) > DDOF else None)


def plot_by_manoeuvre(path: Path, title: str, manoeuvres: Sequence[str], rmse: Mapping[str, np.ndarray]) -> Path:
    """Grouped bars: RMSE (N) per manoeuvre (scenario), one bar per estimator (mean over seeds, ± std whiskers)."""
    n, m = len(manoeuvres), max(1, len(rmse))
    width = 0.8 / m
    fig = Figure(figsize=(min(14.0, max(8.0, 1.1 * n * (1 + 0.35 * m))), 5.0), layout="constrained")
    ax = fig.subplots()
    x = np.arange(n)
    for j, (name, values) in enumerate(rmse.items()):
        mean, std = _mean_std(values)
        ax.bar(x + (j - (m - 1) / 2) * width, mean, width, yerr=std, capsize=2, color=_color(j), label=name)
    ax.set_xticks(x, list(manoeuvres), rotation=20 if n > 4 else 0, ha="right" if n > 4 else "center")
    ax.set_xlabel("manoeuvre (scenario)")
    ax.set_ylabel("RMSE (N)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncol=min(m, 4))
    ax.set_title(title)
    return _save(fig, path, 100)


def plot_error_vs_ay(path: Path, title: str, edges: np.ndarray, rmse: Mapping[str, np.ndarray], counts: np.ndarray) -> Path:
    """RMSE (N) per |a_y| bin, one line per estimator (mean over seeds), the samples per bin below."""
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    ax, count_ax = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    for j, (name, values) in enumerate(rmse.items()):
        mean, std = _mean_std(values)
        ax.errorbar(centres, mean, yerr=std, color=_color(j), marker="o", ms=4, lw=1.2, capsize=2, label=name)
    ax.set_ylabel("RMSE (N)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    ax.set_title(title)
    count_ax.bar(centres, counts, width=0.9 * np.diff(edges), color="tab:gray")
    count_ax.set_yscale("log")
    count_ax.set_ylabel("test samples")
    count_ax.set_xlabel("|a_y|, IMU lateral acceleration (m/s²), bins of "
                        f"{edges[1] - edges[0]:g} m/s²")
    count_ax.set_xticks(edges)
    count_ax.grid(alpha=0.3)
    return _save(fig, path, 100)


def plot_reliability(path: Path, title: str, levels: Sequence[float], observed: Mapping[str, np.ndarray]) -> Path:
    """Reliability diagram: observed against nominal coverage of the central intervals, one line per estimator."""
    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], color="black", lw=1.0, ls="--", label="calibrated")
    for j, (name, cov) in enumerate(observed.items()):
        ax.plot(levels, cov, color=_color(j), marker="o", ms=3, lw=1.2, ls="-" if " + " in name else ":",
                label=name)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xlabel("nominal coverage of the central interval")
    ax.set_ylabel("observed coverage (test)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    ax.set_title(title, fontsize=9)
    return _save(fig, path, 100)


def plot_pit(path: Path, title: str, counts: Mapping[str, np.ndarray]) -> Path:
    """PIT histograms (density over [0, 1]; flat at 1 when calibrated), one panel per estimator."""
    n = max(1, len(counts))
    cols = min(4, n)
    rows = -(-n // cols)
    fig = Figure(figsize=(3.2 * cols, 2.4 * rows + 0.6), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for j, (ax, (name, c)) in enumerate(zip(axes.flat, counts.items())):
        c = np.asarray(c, float)
        edges = np.linspace(0.0, 1.0, len(c) + 1)
        density = c / max(c.sum(), 1.0) * len(c)
        ax.bar(edges[:-1], density, width=np.diff(edges), align="edge", color=_color(j), alpha=0.8)
        ax.axhline(1.0, color="black", lw=0.8, ls="--")
        ax.set_title(name, fontsize=8)
        ax.set_xlim(0, 1)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("PIT")
    fig.suptitle(title, fontsize=9)
    return _save(fig, path, 100)


@dataclass(frozen=True)
class Breakdown:
    """Per-pair error breakdowns of one scenario, by estimator title, stacked over the seeds (rows)."""

    manoeuvres: tuple[str, ...]
    manoeuvre_rmse: dict[str, np.ndarray]  # (seeds, manoeuvres)
    manoeuvre_samples: np.ndarray
    ay_edges: np.ndarray
    ay_rmse: dict[str, np.ndarray]  # (seeds, bins)
    ay_mae: dict[str, np.ndarray]
    ay_samples: np.ndarray
    seeds: dict[str, list[int]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (nan -> None): mean and per-seed values per estimator."""
        def clean(a: np.ndarray) -> Any:
            return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float).ravel()]

        return {"by_manoeuvre": {"manoeuvres": list(self.manoeuvres), "samples": self.manoeuvre_samples.tolist(), "unit": "N",
                                 "rmse": {k: {"mean": clean(_nanmean(v)), "per_seed": [clean(r) for r in v],
                                              "seeds": self.seeds[k]} for k, v in self.manoeuvre_rmse.items()}},
                "by_lateral_acceleration": {"column": AY_COLUMN, "abs_edges_m_per_s2": clean(self.ay_edges), "samples": self.ay_samples.tolist(),
                                            "unit": "N", "rmse": {k: {"mean": clean(_nanmean(v)), "per_seed": [clean(r) for r in v]}
                                                                  for k, v in self.ay_rmse.items()},
                                            "mae": {k: {"mean": clean(_nanmean(v))} for k, v in self.ay_mae.items()}}}


def breakdown(layout: Layout, ctx: Context, seeds: Sequence[int]) -> Breakdown | None:
    """The per-manoeuvre and per-|a_y| errors stored by every finished pair of one scenario (None if none)."""
    window = np.load(layout.window)
    by: dict[str, dict[str, list[np.ndarray]]] = {k: {} for k in ("m", "ay", "mae")}
    used: dict[str, list[int]] = {}
    names, m_count, ay_count = None, None, None
    for label, title in ctx.titles.items():
        for seed in seeds:
            pair = layout.pair(label, seed, ".npz")
            if not pair.is_file():
                continue
            p = np.load(pair)
            names, m_count, ay_count = tuple(p["manoeuvres"].tolist()), p["manoeuvre_samples"], p["ay_samples"]
            by["m"].setdefault(title, []).append(p["manoeuvre_rmse"])
            by["ay"].setdefault(title, []).append(p["ay_rmse"])
            by["mae"].setdefault(title, []).append(p["ay_mae"])
            used.setdefault(title, []).append(int(seed))
    if names is None:
        return None
    stack = {k: {t: np.stack(v) for t, v in d.items()} for k, d in by.items()}
    return Breakdown(names, stack["m"], m_count, window["ay_edges"], stack["ay"], stack["mae"], ay_count, used)


def scenario_plots(layout: Layout, ctx: Context, scenario_title: str, seed: int,
                   parts: Breakdown | None = None) -> list[tuple[str, Path]]:
    """The plots of one scenario's outputs: all estimators over the most severe window (training seed ``seed``),
    per-wheel error histograms (seed ``seed``), RMSE per manoeuvre and against |a_y| (every seed)."""
    window = np.load(layout.window)
    time = window["time"]  # the run's own time, so the window can be found in the run
    predictions, errors = {}, {}
    for label, title in ctx.titles.items():
        pair = layout.pair(label, seed, ".npz")
        if not pair.is_file():
            continue
        p = np.load(pair)
        predictions[title] = (p["window_mean"], p["window_std"] if "window_std" in p.files else None)
        errors[title] = p["errors"]
    out = []
    if predictions:
        a_y = window["imu_acc_y"] if "imu_acc_y" in window.files else None
        steering = window["steering_wheel_angle"] if "steering_wheel_angle" in window.files else None
        path = plot_window(layout.plots / "window.png", f"{scenario_title}: most severe {time[-1] - time[0]:.1f} s window of "
                           f"{window['run_id']} (seed {seed})", time, window["truth"], predictions, a_y, steering)
        out.append(("Most severe window: truth, every estimate, residuals and inputs", path))
        out.append(("Error histograms per wheel", plot_errors(layout.plots / "errors.png",
                                                             f"Prediction error per wheel, {scenario_title} (seed {seed})", errors)))
    if parts is not None:
        out.append(("RMSE per manoeuvre", plot_by_manoeuvre(layout.plots / "rmse_by_manoeuvre.png",
                                                            f"RMSE per manoeuvre, {scenario_title}", parts.manoeuvres, parts.manoeuvre_rmse)))
        out.append(("RMSE against lateral acceleration", plot_error_vs_ay(layout.plots / "rmse_by_lateral_acceleration.png",
                                                                          f"RMSE against |a_y|, {scenario_title}", parts.ay_edges,
                                                                          parts.ay_rmse, parts.ay_samples)))
    return out


def fit_records(layout: Layout, ctx: Context, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Every finished pair's fit record (:class:`estimators.base.FitRecord` as a dict: learning curve, stop reason;
    None for estimators without epochs), read from its record file, in table order."""
    out = []
    for label, title in ctx.titles.items():
        for seed in seeds:
            path = layout.pair(label, seed, ".json")
            if path.is_file():
                out.append({"label": label, "title": title, "seed": int(seed), "fit_record": json.loads(path.read_text()).get("fit_record")})
    return out


def learning_curves_figure(title: str, records: Sequence[Mapping[str, Any]]) -> Figure:
    """One panel per learned estimator: validation RMSE (solid) and training-subset RMSE (dashed) per epoch, one
    colour per seed, the kept epoch marked; a panel whose fit a time cap stopped is titled in red."""
    by_title: dict[str, list[Mapping[str, Any]]] = {}
    for r in records:
        if r["fit_record"] is not None:
            by_title.setdefault(r["title"], []).append(r)
    cols = min(3, max(1, len(by_title)))
    rows = max(1, -(-len(by_title) // cols))
    fig = Figure(figsize=(5.0 * cols, 3.6 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[len(by_title):]:
        ax.set_visible(False)
    for ax, (name, pairs) in zip(axes.flat, by_title.items()):
        capped = False
        for j, pair in enumerate(pairs):
            rec = pair["fit_record"]
            epochs = np.arange(1, rec["epochs"] + 1)
            val = np.array([np.nan if v is None else v for v in rec["val_rmse_N"]], float)
            trn = np.array([np.nan if v is None else v for v in rec["train_rmse_N"]], float)
            ax.plot(epochs, val, color=_color(j), lw=1.3, label=f"seed {pair['seed']}: {rec['stop_reason']}")
            ax.plot(epochs, trn, color=_color(j), lw=0.9, ls="--")
            best = rec["best_epoch"]
            if np.isfinite(val[best - 1]):
                ax.plot([best], [val[best - 1]], "o", color=_color(j), ms=5)
            capped |= rec["stop_reason"] == "time_cap"
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("RMSE (N)")
        ax.set_title(name + (": stopped by the time cap" if capped else ""), fontsize=10, color="tab:red" if capped else "black")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(f"{title}: solid validation, dashed training subset; dot: the epoch whose weights were kept")
    return fig


def learning_curve_plots(layout: Layout, scenario_title: str, records: Sequence[Mapping[str, Any]]) -> list[tuple[str, Path]]:
    """The learning-curve plot of one scenario's pairs (none when no pair trained by epochs)."""
    if not any(r["fit_record"] is not None for r in records):
        return []
    path = _save(learning_curves_figure(f"Learning curves, {scenario_title}", records), layout.plots / "learning_curves.png", 100)
    return [("Learning curves: RMSE per epoch, validation and training subset", path)]


def time_cap_warning(summaries: Sequence[Mapping[str, Any]]) -> list[str]:
    """A bold line naming every pair whose fit the wall-clock cap stopped (none: no line)."""
    capped = [f"{s['scenario']['title']}: {r['title']} seed {r['seed']} (epoch {r['fit_record']['epochs']} of "
              f"{r['fit_record']['max_epochs']})" for s in summaries for r in s.get("training", ())
              if r["fit_record"] is not None and r["fit_record"]["stop_reason"] == "time_cap"]
    if not capped:
        return []
    return [f"**Warning: the wall-clock cap (max_minutes) stopped {len(capped)} fit{'s' if len(capped) > 1 else ''} before "
            f"convergence or the epoch budget: {'; '.join(capped)}. Those results depend on the machine's speed and load "
            "and are not reproducible; rerun with a larger max_minutes or on a quieter machine.**", ""]


def training_table(ctx: Context, summaries: Sequence[Mapping[str, Any]]) -> list[str]:
    """Markdown lines: per learned pair the epochs, the kept epoch, its validation RMSE, the stop reason and the fit time."""
    rows = [(s["scenario"]["title"], r) for s in summaries for r in s.get("training", ()) if r["fit_record"] is not None]
    if not rows:
        return []
    lines = ["## Training", "", "| Scenario | Method | seed | epochs | kept epoch | val RMSE (N) | stop | fit (s) |",
             "| --- | --- | ---: | ---: | ---: | ---: | --- | ---: |"]
    for scenario, r in rows:
        rec = r["fit_record"]
        val = rec["val_rmse_N"][rec["best_epoch"] - 1] if rec["epochs"] else None
        stop = f"**{rec['stop_reason']}**" if rec["stop_reason"] == "time_cap" else rec["stop_reason"]
        lines.append(f"| {scenario} | {ctx.titles.get(r['label'], r['title'])} | {r['seed']} | {rec['epochs']} / {rec['max_epochs']} | "
                     f"{rec['best_epoch']} | {'n/a' if val is None else f'{val:.3f}'} | {stop} | {rec['wall_s']:.1f} |")
    return lines + [""]


def summary_metrics(results: pd.DataFrame) -> list[dict[str, Any]]:
    """Every aggregated metric (mean, std over seeds with ddof = 1, seeds) as JSON-ready rows."""
    agg = aggregate(results)
    return [{"estimator": r.estimator, "scenario": r.scenario, "split": r.split, "vehicle": r.vehicle, "wheel": r.wheel,
             "metric": r.metric, "mean": float(r.mean), "std": float(r.std) if np.isfinite(r.std) else None, "seeds": int(r.n)}
            for r in agg.itertuples()]


def _marks_note(with_intervals: bool) -> str:
    if not with_intervals:
        return "Note: the **bold** value is the best and the <u>underlined</u> one the second best."
    return ("Note: error cells are mean [95 % interval] (bootstrap over test runs and training seeds); **bold**: best, "
            "where its paired difference to the runner-up excludes zero (no mark: a tie on this test set). "
            "Uncertainty columns: **bold** best, <u>underlined</u> second.")


def markdown(ctx: Context, preset: str, split: str, seeds: Sequence[int], results: pd.DataFrame,
             summaries: Sequence[Mapping[str, Any]], plots: Sequence[tuple[str, Path]]) -> str:
    """report.md: what was run, the tables, the definitions, timing and plots (paths relative to the report)."""
    lines = [f"# Wheel-load benchmark: {', '.join(ctx.scenarios.values())} ({preset} preset)", "",
             f"- split: `{split}`; training seeds: {', '.join(map(str, seeds))}"]
    for s in summaries:
        d, c = s["dataset"], s["split_counts"]
        lines.append(f"- {s['scenario']['title']}: dataset `{d['config_hash']}` (content SHA-256 `{d['content_hash'][:16]}`, "
                     f"{d['runs']} runs); {c['train']} train, {c['val']} val, {c['test']} test runs "
                     f"({c['train_samples']} training, {c['test_samples']} test samples)")
        if c.get("test_vehicles"):
            lines.append(f"  - held out: test vehicles {', '.join(c['test_vehicles'])}; validation "
                         + (f"vehicles {', '.join(c['val_vehicles'])}" if c.get("val_vehicles") else "by seed of the training vehicles"))
        spun = s.get("spun_runs")
        if spun and spun["count"]:
            lines.append(f"  - {spun['count']} runs spun out (body slip beyond 30 deg), "
                         + (f"kept: {spun['train']} train, {spun['val']} val, {spun['test']} test" if spun["kept"] else "left out"))
    lines += [f"- versions: {', '.join(f'{k} {v}' for k, v in summaries[0]['versions'].items() if k != 'platform')}", ""]
    ivals = interval_index(summaries)
    lines += time_cap_warning(summaries)
    lines += [to_markdown(t) for t in tables(results, ctx, ivals)]
    lines += [_marks_note(ivals is not None), "",
              "## Definitions", "", DEFINITIONS, "", "## Timing", "",
              "| Scenario | Method | seed | fit (s) | predict (µs/sample) | reused |", "| --- | --- | ---: | ---: | ---: | :---: |"]
    for s in summaries:
        for p in s["timing"]["pairs"]:
            lines.append(f"| {s['scenario']['title']} | {ctx.titles[p['label']]} | {p['seed']} | {p['fit_s']:.2f} | "
                         f"{1e6 * p['predict_s'] / max(1, p['test_samples']):.2f} | {'yes' if p['reused'] else 'no'} |")
    lines += ["", *training_table(ctx, summaries)]
    if plots:
        lines += ["", "## Plots", ""] + [f"![{caption}]({Path(path).as_posix()})" for caption, path in plots]
    return "\n".join(lines) + "\n"
