"""The benchmark's dataset: generated when missing, cached under ``<cache>/<hash>/``.

The folder name is the first 16 hex digits of the SHA-256 of the :class:`~benchmark.presets.DataSpec`
(canonical JSON) and the dataset format version, so a spec is generated once and a changed spec
gets a new folder. :func:`datagen.generate.generate` does the work: it skips every run whose
file matches its manifest entry (checksum and configuration, versions included) and generates the
rest, so an interrupted generation resumes and a cached one costs a checksum per file. The
generation holds the folder's lock (:func:`suspension_sim.fileio.exclusive_lock`): a second benchmark
process waits for the first, saying who it waits for.

Reads are verified: a run's file is found from its keys (group, scenario, vehicle, seed), never
from the manifest's ``path``, and must have the manifest's SHA-256 and hold that run id.

A vehicle of the spec may be a TOML file: the folder hash then covers the file's name and SHA-256
(not its path). :func:`user_dataset` takes a dataset made elsewhere with our schema instead
(``bench run --data``): every file's schema is checked, the runs come from its ``_manifest.json``
or, without one, from the files' own metadata. :func:`register_vehicles` makes each vehicle of a
dataset loadable by name with the parameters its runs were simulated with (stored in every run
file), for the estimators that need them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from benchmark.presets import BenchScenario, DataSpec
from datagen import dataset as ds
from datagen import schema
from datagen.generate import MANIFEST, GenerationProgress, generate, read_manifest
from suspension_sim import fileio
from suspension_sim.vehicle import VehicleFileError, is_vehicle_path, load_vehicle, register_vehicle, vehicle_from_params

DEFAULT_CACHE = Path("data")
# What an estimator sees of a run: the keys, the noisy sensors and the targets.
FRAME_COLUMNS = (*schema.KEYS, *schema.SENSORS, *schema.TARGETS)


@dataclass(frozen=True)
class Dataset:
    """A generated dataset: its folder, spec, hashes and one row per run."""

    root: Path
    spec: DataSpec
    config_hash: str  # names the folder
    content_hash: str  # SHA-256 over the runs' (run id, file SHA-256), sorted by run id
    runs: pd.DataFrame  # manifest entries: run_id, path, group, scenario, vehicle, seed, rows, simulated_s, sha256, ...
    generated: int  # runs simulated by this call (0: fully cached)

    def frames(self, run_ids: Sequence[str]) -> pd.DataFrame:
        """The runs' rows (columns :data:`FRAME_COLUMNS`), run after run, each in time order (verified reads)."""
        return pd.concat([self.read(r).to_pandas() for r in run_ids], ignore_index=True)

    def path(self, run_id: str) -> Path:
        """A run's file, from its keys (the manifest's ``path`` is not trusted)."""
        row = self.runs.set_index("run_id").loc[run_id]
        return ds.run_path(self.root, row["group"], row["scenario"], row["vehicle"], int(row["seed"]))

    def read(self, run_id: str) -> ds.RunData:
        """One run's :data:`FRAME_COLUMNS`, checked against the manifest's SHA-256 and the run id stored in the file."""
        sha = self.runs.set_index("run_id").loc[run_id, "sha256"]
        return ds.read_run(self.path(run_id), columns=list(FRAME_COLUMNS), sha256=sha, run_id=run_id)


def config_hash(spec: DataSpec) -> str:
    fields = dataclasses.asdict(spec)
    if fields["components"] is None:  # all of the level's: the key of the datasets from before components
        del fields["components"]
    if spec.vehicles and any(is_vehicle_path(v) for v in spec.vehicles):
        fields["vehicles"] = [_vehicle_key(v) for v in spec.vehicles]
    blob = json.dumps({"spec": fields, "format_version": ds.FORMAT_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _vehicle_key(ref: str) -> str | dict[str, str]:
    """A vehicle of a spec as hashed: a name, or a file's vehicle name and SHA-256 (where it lies does not matter)."""
    path = Path(ref).expanduser()
    if not is_vehicle_path(ref) or not path.is_file():
        return ref  # a name, or a missing file (the generation reports it)
    return {"name": path.stem, "sha256": ds.sha256_file(path)}


def ensure_dataset(spec: DataSpec, cache: Path = DEFAULT_CACHE, workers: int | None = None,
                   log: Callable[[str], None] = print, progress: GenerationProgress | None = None,
                   executor: str = "process", ray_address: str | None = None) -> Dataset:
    """The dataset of ``spec`` under ``cache``, generating whatever of it is missing (``workers`` runs at a time on
    ``executor``: see :func:`datagen.generate.generate`)."""
    key = config_hash(spec)
    root = Path(cache) / key
    fileio.writable_dir(cache, "data-dir")
    log(f"dataset {key} ({describe(spec)}) under {root}")
    result = generate(spec.group, scenario=spec.scenario, vehicles="all" if spec.vehicles is None else list(spec.vehicles),
                      seeds=spec.seeds, out=root, workers=workers, executor=executor, ray_address=ray_address,
                      duration_s=spec.duration_s, progress=progress, on_wait=log, variation=spec.variation,
                      components=spec.components)
    log(result.summary() if result.generated else f"dataset {key}: cached ({result.runs} runs)")
    runs = pd.DataFrame(list(result.entries)).sort_values("run_id", ignore_index=True)
    digest = hashlib.sha256("".join(f"{r.run_id} {r.sha256}\n" for r in runs.itertuples()).encode()).hexdigest()
    return Dataset(root, spec, key, digest, runs, result.generated)


def describe(spec: DataSpec) -> str:
    vehicles = "all vehicles" if spec.vehicles is None else ", ".join(spec.vehicles)
    scenario = "all scenarios" if spec.scenario is None else spec.scenario
    length = "" if spec.duration_s is None else f", {spec.duration_s:g} s"
    group = "every group" if spec.group == "*" else f"group {spec.group}"
    parts = "" if spec.components is None else f" ({', '.join(spec.components)} only)"
    return f"{group}: {scenario}; {vehicles}; {spec.seeds} seeds{length}; variation {spec.variation}{parts}"



# ---------------------------------------------------------------------------------------------
# A dataset made elsewhere (bench run --data), and the vehicles of a dataset
# ---------------------------------------------------------------------------------------------

def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _stored_meta(path: Path) -> dict:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        meta = json.loads(pq.read_schema(path).metadata[ds.METADATA_KEY])
    except (OSError, ValueError, KeyError, TypeError, pa.ArrowException) as exc:
        raise schema.DatasetError(f"data: {path}: unreadable run metadata ({_one_line(exc)})") from None
    if not isinstance(meta, dict):
        raise schema.DatasetError(f"data: {path}: run metadata is not a JSON object")
    return meta


def _entry_from_file(root: Path, path: Path) -> dict:
    """A manifest entry for a run file, from the keys stored in it (checked against where it lies)."""
    meta = _stored_meta(path)
    missing = [k for k in ("group", "scenario", "vehicle", "seed") if k not in meta]
    if missing:
        raise schema.DatasetError(f"data: {path}: run metadata has no {missing[0]!r}")
    keys = (str(meta["group"]), str(meta["scenario"]), str(meta["vehicle"]), int(meta["seed"]))
    if ds.run_path(root, *keys) != path:
        raise schema.DatasetError(f"data: {path}: holds run {ds.run_id(*keys)!r}, which belongs at {ds.run_path(root, *keys)}")
    return {"run_id": ds.run_id(*keys), "group": keys[0], "scenario": keys[1], "vehicle": keys[2], "seed": keys[3],
            "rows": meta.get("rows"), "spun": bool(meta.get("spun", False)), "sha256": ds.sha256_file(path)}


def user_runs(root: Path, log: Callable[[str], None] = print) -> pd.DataFrame:
    """The runs of a dataset with our schema made elsewhere: checked, one row each (one-line DatasetError otherwise)."""
    from datagen.generate import GenerateError

    root = Path(root)
    if not root.is_dir():
        raise schema.DatasetError(f"data: {root}: no such dataset directory")
    ds.open_dataset(root)  # every run file has our schema (one line naming the first that has not)
    files = ds.run_files(root)
    if (root / MANIFEST).exists():
        try:
            entries = read_manifest(root)["runs"]
        except GenerateError as exc:
            raise schema.DatasetError(f"data: {exc}") from None
        if not entries:
            raise schema.DatasetError(f"data: {root / MANIFEST}: lists no runs")
        listed = set()
        for e in entries:
            path = ds.run_path(root, e["group"], e["scenario"], e["vehicle"], int(e["seed"]))
            if not path.is_file():
                raise schema.DatasetError(f"data: {path}: run {e['run_id']!r} of {root / MANIFEST} is missing")
            listed.add(path)
        extra = [f for f in files if f not in listed]
        if extra:
            log(f"data: {len(extra)} run files not in {root / MANIFEST} are left out (first: {extra[0]})")
    else:
        log(f"data: {root} has no {MANIFEST}: the runs are read from the files' metadata")
        entries = [_entry_from_file(root, f) for f in files]
    return pd.DataFrame(entries).sort_values("run_id", ignore_index=True)


def runs_of(runs: pd.DataFrame, scenario: BenchScenario) -> pd.DataFrame:
    """The runs of one benchmark scenario (its group, and its scenario if it names one); all for the group '*'."""
    if scenario.group == "*":
        return runs
    keep = runs["group"] == scenario.group
    if scenario.scenario is not None:
        keep &= runs["scenario"] == scenario.scenario
    return runs[keep].reset_index(drop=True)


def user_dataset(root: Path, scenario: BenchScenario, log: Callable[[str], None] = print) -> Dataset:
    """:func:`user_runs` of ``root`` for one benchmark scenario, as a :class:`Dataset` (nothing is generated)."""
    runs = runs_of(user_runs(root, log), scenario)
    if runs.empty:
        raise schema.DatasetError(f"data: {root} has no runs of the benchmark scenario {scenario.name!r}")
    runs = runs.sort_values("run_id", ignore_index=True)
    digest = hashlib.sha256("".join(f"{r.run_id} {r.sha256}\n" for r in runs.itertuples()).encode()).hexdigest()
    levels = sorted(runs["variation"].fillna("none").astype(str).unique()) if "variation" in runs else ["none"]
    spec = DataSpec(scenario.group, scenario.scenario, tuple(sorted(runs["vehicle"].astype(str).unique())),
                    int(runs["seed"].nunique()), None, ",".join(levels))
    log(f"data: {len(runs)} runs of {root} ({describe(spec)})")
    return Dataset(Path(root), spec, f"data-{digest[:16]}", digest, runs, 0)


def register_vehicles(dataset: Dataset, log: Callable[[str], None] = print) -> None:
    """Make every vehicle of ``dataset`` loadable by name in this process with the parameters stored in its runs
    (a family vehicle with the same parameters is left as it is)."""
    for name, rows in dataset.runs.groupby("vehicle"):
        path = dataset.path(str(sorted(rows["run_id"])[0]))
        try:
            vehicle = vehicle_from_params(_stored_meta(path).get("vehicle_params"), source=f"{path}: vehicle_params")
        except (schema.DatasetError, VehicleFileError) as exc:
            log(f"vehicle {name!r}: no usable parameters in the dataset ({_one_line(exc)}); "
                "estimators that need them use the family vehicle of that name, if there is one")
            continue
        if vehicle.name != name:
            log(f"vehicle {name!r}: {path} stores the parameters of {vehicle.name!r}; not used")
            continue
        try:
            same = load_vehicle(str(name)) == vehicle
        except VehicleFileError:
            same = False
        if not same:
            register_vehicle(vehicle)
            log(f"vehicle {name!r}: parameters from the dataset's run files")
