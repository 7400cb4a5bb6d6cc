"""The dataset contract: the one column schema, the Parquet run file and its metadata.

One run is one Parquet file, ``<root>/group=<g>/scenario=<s>/vehicle=<v>/run-<seed>.parquet``
(hive partitions), one row per output sample. The hive partition keys (:data:`PARTITIONS`:
group, scenario, vehicle) live in the path only, as every hive reader expects (format 3): the
file holds the other columns (:data:`FILE_COLUMNS`, :data:`COLUMNS` order) and :func:`read_run`
and :func:`open_dataset` put the keys back, as strings, in schema order. Files whose names start
with ``_`` or ``.`` (``_manifest.json``, ``_DATACARD.md``, ``.lock``) are not data, so a root opens
with ``pandas.read_parquet(root)``, ``pyarrow.dataset.dataset(root, partitioning="hive")``, and
polars' or DuckDB's ``read_parquet`` over ``root/**/*.parquet`` with hive partitioning (README,
"Reading a dataset"). The schema metadata key ``wheel_load_lab`` holds a JSON object with
everything a consumer needs about the run: its keys (group, scenario and vehicle too, so a file
copied out of its folder still says what it holds), vehicle parameters, scenario and its
realised parameters, seed, sensor and noise configuration, rates, versions and column units.

The columns and their units are :mod:`datagen.schema`.

Files are written atomically with Parquet page checksums (CRC32), and :func:`read_run` verifies
them; given the manifest's SHA-256 and run id it also checks the whole file and the run stored in it,
so a damaged or swapped file is an error naming it, never different numbers. A file that lies under
another run's partition folders, or one of an older format, is an error naming it too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from datagen.schema import COLUMN_NAMES, COLUMNS, RAW_RATE_HZ, SCHEMA, SENSOR_INPUTS, TARGETS, TIME_KEY, DatasetError, column, units
from datagen.sensors import SampledRun, SensorConfig
from suspension_sim import fileio
from suspension_sim.mjcf import CORNERS
from suspension_sim.provenance import versions
from suspension_sim.rawrun import RawRun
from suspension_sim.vehicle import Vehicle

if TYPE_CHECKING:
    import pandas
    import pyarrow.dataset as pads

# 4: sensor noise and biases seeded per run id (vehicle, scenario, seed), not per seed
# 3: the hive partition keys (group, scenario, vehicle) only in the path; _manifest.json, _DATACARD.md
# 2: Parquet page checksums, spun and max_body_slip_rad in the metadata
FORMAT_VERSION = 4
METADATA_KEY = b"wheel_load_lab"
PARTITIONS = ("group", "scenario", "vehicle")  # hive partition keys: in the path, not in the file
FILE_COLUMNS = tuple(n for n in COLUMN_NAMES if n not in PARTITIONS)  # what a run file holds, in schema order
# Parquet writer settings: fixed, so the same table always gives the same bytes.
COMPRESSION = "zstd"
COMPRESSION_LEVEL = 3
ROW_GROUP_SIZE = 1 << 16
RUN_PACKAGES = ("wheel-load-lab", "mujoco", "numpy", "scipy", "pyarrow")  # their versions decide a run file's bytes

# ---------------------------------------------------------------------------------------------
# Run files
# ---------------------------------------------------------------------------------------------

def run_id(group: str, scenario: str, vehicle: str, seed: int) -> str:
    return f"{group}/{scenario}/{vehicle}/{seed}"


def run_path(root: str | Path, group: str, scenario: str, vehicle: str, seed: int) -> Path:
    """Hive-partitioned location of one run's file under the dataset root."""
    return Path(root) / f"group={group}" / f"scenario={scenario}" / f"vehicle={vehicle}" / f"run-{seed}.parquet"


def to_jsonable(value: Any) -> Any:
    """Plain JSON types (numpy scalars and arrays, tuples, non-finite floats as strings)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else str(f)
    if value is None or isinstance(value, str):
        return value
    raise DatasetError(f"metadata: cannot store a {type(value).__name__} as JSON")


def run_versions() -> dict[str, str]:
    """Versions that decide a run file's content (stored in its metadata and the manifest)."""
    return {**versions(RUN_PACKAGES), "format_version": str(FORMAT_VERSION)}


def vehicle_params(vehicle: Vehicle) -> dict[str, Any]:
    """All vehicle parameters, without the source path (it differs between machines)."""
    params = vehicle.to_dict()
    params.pop("source", None)
    return params


def run_metadata(raw: RawRun, vehicle: Vehicle, sampled: SampledRun, sensor_config: SensorConfig) -> dict[str, Any]:
    """Everything a consumer needs about one run (no timestamps or paths: files stay reproducible)."""
    road = raw.road_spec
    return {
        "run_id": run_id(raw.group, raw.scenario_name, raw.vehicle_name, raw.seed),
        "vehicle": raw.vehicle_name, "scenario": raw.scenario_name, "group": raw.group, "seed": int(raw.seed),
        "scenario_params": dict(raw.params),
        "road_spec": dataclasses.asdict(road) if dataclasses.is_dataclass(road) else road,
        "static_fz_N": dict(zip(CORNERS, np.asarray(raw.static_fz_N, dtype=float).tolist())),
        "rolled_over": bool(raw.rolled_over), "mujoco_warnings": raw.warnings,
        "rows": sampled.rows, "duration_s": len(raw.time_s) / RAW_RATE_HZ,
        "output_rate_hz": sampled.rate_hz, "filter": sampled.filter,
        "sensors": sensor_config.to_dict(),
        "vehicle_params": vehicle_params(vehicle),
        "versions": run_versions(),
        "units": units(),
        "targets": list(TARGETS), "sensor_inputs": SENSOR_INPUTS,
    }


def metadata_bytes(meta: dict[str, Any]) -> bytes:
    """Canonical JSON (sorted keys, no whitespace) of the run metadata."""
    return json.dumps(to_jsonable(meta), sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def build_table(data: dict[str, np.ndarray | str | int], meta: dict[str, Any]) -> pa.Table:
    """The run table in schema order; scalars (keys) are broadcast, every float must be finite."""
    missing = [n for n in COLUMN_NAMES if n not in data]
    if missing:
        raise DatasetError(f"column {missing[0]!r}: missing from the run data ({len(missing)} missing)")
    extra = sorted(set(data) - set(COLUMN_NAMES))
    if extra:
        raise DatasetError(f"column {extra[0]!r}: not in the schema")
    rows = len(np.asarray(data[TIME_KEY]))
    arrays = []
    for col in COLUMNS:
        value = data[col.name]
        if col.dtype in ("string", "int64") and np.ndim(value) == 0:
            value = [value] * rows
        arr = np.asarray(value)
        if arr.shape != (rows,):
            raise DatasetError(f"column {col.name!r}: shape {arr.shape}, expected ({rows},)")
        if col.dtype.startswith("float"):
            arr = arr.astype(col.dtype)
            bad = ~np.isfinite(arr)
            if bad.any():
                raise DatasetError(f"column {col.name!r}: {int(bad.sum())} non-finite values (first at row {int(np.argmax(bad))})")
        arrays.append(pa.array(arr, type=col.arrow_type))
    schema = SCHEMA.with_metadata({METADATA_KEY: metadata_bytes(meta)})
    return pa.Table.from_arrays(arrays, schema=schema)


def write_run(path: str | Path, table: pa.Table) -> Path:
    """Write ``table`` (all :data:`COLUMNS`) to ``path`` atomically (temporary file in the same directory, then rename),
    with page checksums; the partition keys go into the metadata and the path, not into the file."""
    path = Path(path)
    check_schema(table.schema, path)
    meta = _decode_meta(table.schema.metadata[METADATA_KEY], path)
    keys = {}
    for key in PARTITIONS:
        distinct = table[key].unique().to_pylist()
        if len(distinct) != 1:
            raise DatasetError(f"{path}: column {key!r}: a run file holds one {key} (a hive partition key), got {len(distinct)} values")
        keys[key] = distinct[0]
    _check_partitions(path, {k: meta.get(k, v) for k, v in keys.items()}, keys)
    on_disk = table.drop_columns(list(PARTITIONS)).replace_schema_metadata({METADATA_KEY: metadata_bytes({**meta, **keys})})
    with fileio.atomic_path(path) as tmp:
        pq.write_table(on_disk, tmp, compression=COMPRESSION, compression_level=COMPRESSION_LEVEL,
                       row_group_size=ROW_GROUP_SIZE, use_dictionary=["run_id"], write_statistics=True,
                       store_schema=True, write_page_checksum=True)
    return path


def check_schema(schema: pa.Schema, source: str | Path, names: tuple[str, ...] = COLUMN_NAMES) -> None:
    """Raise :class:`DatasetError` naming ``source`` unless ``schema`` has exactly the columns ``names``
    (default: all of them, a run table; :data:`FILE_COLUMNS` for a run file) with our types and metadata."""
    got_names = schema.names
    for name in names:
        if name not in got_names:
            raise DatasetError(f"{source}: schema mismatch: column {name!r} missing")
        got, expected = schema.field(name).type, column(name).arrow_type
        if got != expected:
            raise DatasetError(f"{source}: schema mismatch: column {name!r} is {got}, expected {expected}")
    extra = [n for n in got_names if n not in names]
    if extra:
        where = " (a hive partition key: it belongs in the path, not in the file)" if extra[0] in PARTITIONS else ""
        raise DatasetError(f"{source}: schema mismatch: unexpected column {extra[0]!r}{where}")
    if got_names != list(names):
        raise DatasetError(f"{source}: schema mismatch: columns out of order")
    if METADATA_KEY not in (schema.metadata or {}):
        raise DatasetError(f"{source}: schema mismatch: no {METADATA_KEY.decode()} metadata")


def hive_keys(path: str | Path) -> dict[str, str]:
    """The partition keys in a run file's path (``.../group=<g>/scenario=<s>/vehicle=<v>/run-<seed>.parquet``)."""
    keys = {}
    for part in Path(path).parent.parts[-len(PARTITIONS):]:
        key, sep, value = part.partition("=")
        if sep and key in PARTITIONS:
            keys[key] = value
    return keys


def _check_partitions(path: Path, stored: dict[str, Any], keys: dict[str, Any]) -> None:
    """The run's keys (``keys``), the metadata's (``stored``) and the path's hive folders must agree."""
    in_path = hive_keys(path)
    for key in PARTITIONS:
        if stored.get(key) != keys[key]:
            raise DatasetError(f"{path}: column {key!r} is {keys[key]!r}, but the run metadata says {stored.get(key)!r}")
        if key in in_path and in_path[key] != keys[key]:
            raise DatasetError(f"{path}: holds a run of {key} {keys[key]!r}, but lies under {key}={in_path[key]}")


def _decode_meta(raw: bytes, path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(raw)
    except ValueError as exc:
        raise DatasetError(f"{path}: run metadata is not valid JSON ({_one_line(exc)})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: run metadata is not a JSON object")
    return meta


def _file_meta(schema: pa.Schema, path: Path) -> dict[str, Any]:
    """A run file's checked schema and decoded metadata; a file of another dataset format is one line saying so."""
    raw = (schema.metadata or {}).get(METADATA_KEY)
    fmt = None
    if raw is not None:
        with contextlib.suppress(ValueError, TypeError, KeyError):
            fmt = json.loads(raw)["versions"]["format_version"]
    if fmt is not None and str(fmt) != str(FORMAT_VERSION):
        raise DatasetError(f"{path}: a run file of dataset format {fmt}; this version reads format {FORMAT_VERSION} "
                           f"(the partition keys {', '.join(PARTITIONS)} in the path only): generate the data set again into a new folder")
    check_schema(schema, path, FILE_COLUMNS)
    meta = _decode_meta(raw, path)
    for key in PARTITIONS:
        if not isinstance(meta.get(key), str):
            raise DatasetError(f"{path}: run metadata has no {key!r}")
    _check_partitions(path, meta, {k: meta[k] for k in PARTITIONS})
    return meta


def _with_partitions(table: pa.Table, keys: dict[str, str], names: list[str] | tuple[str, ...] = COLUMN_NAMES) -> pa.Table:
    """``table`` (file columns) with the partition keys put back as constant string columns, columns ``names`` in that order."""
    n = table.num_rows
    arrays = [pa.repeat(pa.scalar(keys[name], pa.string()), n) if name in PARTITIONS else table[name] for name in names]
    schema = pa.schema([SCHEMA.field(name) for name in names], metadata=table.schema.metadata)
    return pa.Table.from_arrays(arrays, schema=schema)


@dataclass(frozen=True)
class RunData:
    """One run file as read back: the Arrow table (schema order, partition keys included) and its decoded metadata."""

    path: Path
    table: pa.Table
    meta: dict[str, Any]

    def to_pandas(self) -> pandas.DataFrame:
        return self.table.to_pandas()


def read_run(path: str | Path, columns: list[str] | None = None, sha256: str | None = None,
             run_id: str | None = None) -> RunData:
    """Read and check one run file; a missing, corrupt or foreign file raises one line naming it.

    Page checksums are always verified; ``sha256`` (the manifest's) checks the whole file first and
    ``run_id`` the run recorded in its metadata. The partition keys come back as string columns
    (from the metadata, which must agree with the path's ``group=``/``scenario=``/``vehicle=`` folders).
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such run file")
    if sha256 is not None and sha256_file(path) != sha256:
        raise DatasetError(f"{path}: checksum mismatch (the file changed since it was generated); rerun the generation to regenerate it")
    names = list(COLUMN_NAMES) if columns is None else list(columns)
    for name in names:
        column(name)
    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        meta = _file_meta(pf.schema_arrow, path)
        table = pf.read(columns=[n for n in names if n not in PARTITIONS])
    except DatasetError:
        raise
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable Parquet run file ({_one_line(exc)})") from None
    if run_id is not None and meta.get("run_id") != run_id:
        raise DatasetError(f"{path}: holds run {meta.get('run_id')!r}, expected {run_id!r}")
    return RunData(path, _with_partitions(table, meta, names), meta)


def read_meta(path: str | Path) -> dict[str, Any]:
    """A run file's metadata, its schema, format and keys checked, without reading its data."""
    path = Path(path)
    try:
        return _file_meta(pq.read_schema(path), path)
    except DatasetError:
        raise
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable Parquet run file ({_one_line(exc)})") from None


def run_files(root: str | Path) -> list[Path]:
    """Every run file under a dataset root, sorted (temporary files are skipped)."""
    return sorted(Path(root).glob("group=*/scenario=*/vehicle=*/run-*.parquet"))


def open_dataset(root: str | Path) -> pads.Dataset:
    """All run files under ``root`` as one ``pyarrow.dataset`` in schema order, the hive partition keys
    (group, scenario, vehicle) as string columns; every file's schema and keys are checked first."""
    import pyarrow.dataset as pads  # imports pandas: kept out of the simulation workers

    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset directory")
    files = run_files(root)
    if not files:
        raise DatasetError(f"{root}: no run files (expected group=*/scenario=*/vehicle=*/run-*.parquet)")
    for f in files:
        read_meta(f)
    partitioning = pads.partitioning(pa.schema([SCHEMA.field(p).remove_metadata() for p in PARTITIONS]), flavor="hive")
    return pads.dataset([str(f) for f in files], schema=SCHEMA, format="parquet", partitioning=partitioning,
                        partition_base_dir=str(root))


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
