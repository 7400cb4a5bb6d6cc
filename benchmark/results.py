"""The results table: the one schema every benchmark output is written in and read back with.

Tidy (one row per number): ``estimator, scenario, split, vehicle, seed, wheel, metric, value, unit``.

Beside it, the per-sample predictions of every (estimator, training seed) pair
(:func:`write_predictions`, ``predictions/<label>-seed<seed>.parquet``): one row per test sample
with its run id (and the run's vehicle, scenario and data seed), time, the true load, the estimate
and, for a probabilistic estimator, its standard deviation per wheel (:func:`predictions_schema`),
so any metric can be recomputed.

* ``estimator``: the row label of the table (a registry name, or an ablation variant's label);
* ``scenario``: the benchmark scenario (:data:`benchmark.presets.SCENARIOS`);
* ``split``: ``runs`` or ``unseen-vehicle`` (:data:`benchmark.splits.SPLITS`);
* ``vehicle``: a test vehicle, or :data:`ALL` for the whole test split;
* ``seed``: the training seed;
* ``wheel``: ``fl``, ``fr``, ``rl``, ``rr``, or :data:`ALL` for the four wheels pooled;
* ``metric`` and ``unit``: a name of :data:`METRICS` and its unit.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from suspension_sim import fileio

ALL = "all"
COLUMNS = ("estimator", "scenario", "split", "vehicle", "seed", "wheel", "metric", "value", "unit")
SCHEMA = pa.schema([
    pa.field("estimator", pa.string(), nullable=False),
    pa.field("scenario", pa.string(), nullable=False),
    pa.field("split", pa.string(), nullable=False),
    pa.field("vehicle", pa.string(), nullable=False),
    pa.field("seed", pa.int64(), nullable=False),
    pa.field("wheel", pa.string(), nullable=False),
    pa.field("metric", pa.string(), nullable=False),
    pa.field("value", pa.float64(), nullable=False),
    pa.field("unit", pa.string(), nullable=False),
])
# metric name -> unit ("1": dimensionless); the order is the report's column order.
METRICS: Mapping[str, str] = {
    "rmse": "N",
    "max_error": "N",
    "nll": "1",
    "crps": "N",
    "ece": "1",
    "coverage_50": "1",
    "width_50": "N",
    "coverage_80": "1",
    "width_80": "N",
    "coverage_90": "1",
    "width_90": "N",
    "coverage_95": "1",
    "width_95": "N",
    "nees": "1",
}
PREDICTION_KEYS = ("estimator", "training_seed", "run_id", "vehicle", "scenario", "seed", "time_s")
PARQUET_NAME = "results.parquet"
CSV_NAME = "results.csv"


def frame(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """Rows (dicts with the :data:`COLUMNS` keys, ``unit`` optional) as a checked results frame."""
    records = []
    for row in rows:
        metric = row["metric"]
        if metric not in METRICS:
            raise ValueError(f"unknown metric '{metric}'; valid: {', '.join(METRICS)}")
        records.append({**row, "unit": METRICS[metric]})
    df = pd.DataFrame.from_records(records, columns=list(COLUMNS))
    return check(df)


def check(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with exactly the schema's columns and dtypes; raises one line on a mismatch."""
    if list(df.columns) != list(COLUMNS):
        raise ValueError(f"results table: columns {list(df.columns)}, expected {list(COLUMNS)}")
    out = df.astype({"seed": "int64", "value": "float64"})
    for name in ("estimator", "scenario", "split", "vehicle", "wheel", "metric", "unit"):
        out[name] = out[name].astype(str)
    return out.reset_index(drop=True)


def concat(frames: Iterable[pd.DataFrame]) -> pd.DataFrame:
    parts = [f for f in frames if len(f)]
    return check(pd.concat(parts, ignore_index=True)) if parts else frame([])


def write_parquet(df: pd.DataFrame, path: str | Path) -> Path:
    """Write ``df`` as Parquet atomically (temporary file in the same folder, then rename)."""
    table = pa.Table.from_pandas(check(df), schema=SCHEMA, preserve_index=False)
    return fileio.atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def predictions_schema(corners: Iterable[str], with_std: bool) -> pa.Schema:
    """Columns of a predictions file: :data:`PREDICTION_KEYS`, then per wheel ``<c>_fz_N`` (truth),
    ``<c>_fz_pred_N`` (estimate) and, with ``with_std``, ``<c>_fz_std_N``."""
    keys = [pa.field("estimator", pa.string(), nullable=False), pa.field("training_seed", pa.int64(), nullable=False),
            pa.field("run_id", pa.string(), nullable=False), pa.field("vehicle", pa.string(), nullable=False),
            pa.field("scenario", pa.string(), nullable=False), pa.field("seed", pa.int64(), nullable=False),
            pa.field("time_s", pa.float64(), nullable=False)]
    kinds = ("", "_pred", "_std") if with_std else ("", "_pred")
    return pa.schema(keys + [pa.field(f"{c}_fz{k}_N", pa.float64(), nullable=False) for c in corners for k in kinds])


def write_predictions(path: str | Path, estimator: str, training_seed: int, keys: pd.DataFrame, corners: Sequence[str],
                      truth: np.ndarray, mean: np.ndarray, std: np.ndarray | None) -> Path:
    """One pair's per-sample predictions as Parquet, atomically; ``keys`` holds run_id, vehicle, scenario, seed, time_s."""
    n = len(keys)
    columns: dict[str, Any] = {"estimator": pa.array([estimator] * n, pa.string()),
                               "training_seed": pa.array(np.full(n, training_seed, np.int64))}
    columns.update({k: pa.array(keys[k].to_numpy()) for k in PREDICTION_KEYS[2:]})
    for i, c in enumerate(corners):
        columns[f"{c}_fz_N"] = pa.array(np.asarray(truth[:, i], np.float64))
        columns[f"{c}_fz_pred_N"] = pa.array(np.asarray(mean[:, i], np.float64))
        if std is not None:
            columns[f"{c}_fz_std_N"] = pa.array(np.asarray(std[:, i], np.float64))
    schema = predictions_schema(corners, std is not None)
    table = pa.table({f.name: columns[f.name].cast(f.type) for f in schema}, schema=schema)
    return fileio.atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))


def write_csv(df: pd.DataFrame, path: str | Path) -> Path:
    return fileio.atomic_write(path, lambda tmp: check(df).to_csv(tmp, index=False, float_format="%.17g"))


def write(df: pd.DataFrame, folder: str | Path) -> tuple[Path, Path]:
    """``results.parquet`` and ``results.csv`` in ``folder``."""
    folder = Path(folder)
    return write_parquet(df, folder / PARQUET_NAME), write_csv(df, folder / CSV_NAME)


def read(path: str | Path) -> pd.DataFrame:
    """A results file (Parquet or CSV) back as a checked frame."""
    path = Path(path)
    if path.suffix == ".csv":
        return check(pd.read_csv(path, dtype={"estimator": str, "vehicle": str, "wheel": str}, keep_default_na=False))
    return check(pq.read_table(path, schema=SCHEMA).to_pandas())


def write_json(obj: Any, path: str | Path) -> Path:
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n"
    return fileio.atomic_write_text(path, text)


def write_text(text: str, path: str | Path) -> Path:
    return fileio.atomic_write_text(path, text)


@dataclass(frozen=True)
class Layout:
    """Where one benchmark scenario's outputs live under its output folder."""

    root: Path

    @property
    def splits(self) -> Path:
        return self.root / "splits.json"

    @property
    def summary(self) -> Path:
        return self.root / "summary.json"

    @property
    def report(self) -> Path:
        return self.root / "report.md"

    @property
    def plots(self) -> Path:
        return self.root / "plots"

    @property
    def window(self) -> Path:
        """Time, truth and run of the test set's most severe window (for the plots)."""
        return self.root / "window.npz"

    def model(self, label: str, seed: int) -> Path:
        return self.root / "models" / f"{label}-seed{seed}.pt"

    def predictions(self, label: str, seed: int) -> Path:
        """A pair's per-sample test predictions (:func:`write_predictions`)."""
        return self.root / "predictions" / f"{label}-seed{seed}.parquet"

    def pair(self, label: str, seed: int, suffix: str) -> Path:
        """A finished (estimator, seed) pair's files: ``.json`` (written last), ``.parquet``, ``.npz``."""
        return self.root / "pairs" / f"{label}-seed{seed}{suffix}"
