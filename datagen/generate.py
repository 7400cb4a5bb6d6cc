"""Data-set generation: plan the runs, execute them on a process pool or Ray, keep the manifest.

A run is a pure function of (vehicle, scenario, seed, variation, components) -> one Parquet file (:func:`run_task`):
the worker simulates, samples the sensors, writes its own file atomically and returns its
manifest entry. Executors only schedule runs (the runs of one road together, :func:`road_bundles`); the
driver process alone writes ``<root>/_manifest.json``: every file with its run id, keys, rows, simulated
seconds, SHA-256 and the SHA-256 of the configuration that made it (vehicle parameters, scenario definition, duration,
sensor configuration, versions), plus the generation configurations; then the data card
``<root>/_DATACARD.md`` (:mod:`datagen.card`). Both names start with ``_``, so hive readers skip
them. A rerun skips every run whose file exists with the checksum and configuration the manifest
records, and does the rest; manifest and card are rewritten only when they change. A generation
holds the root's lock (:func:`suspension_sim.fileio.exclusive_lock`) from reading the manifest to
writing it last, so a second generation into the same root waits for the first and then adds its
runs to the same manifest. Temporary run files left by a killed generation are removed under the
lock. A root of an older dataset format (``manifest.json``, the partition keys inside the files)
is refused with one line: generate into a new folder.

A run that fails (a diverged simulation: :class:`~suspension_sim.simulator.DivergedRunError`) is not
written and gets no manifest entry; the other runs go on, and the generation then raises
:class:`RunsFailedError`, one line naming every failed run. Manifest entries are checked when read:
an entry without its keys is an error naming the manifest, and a file is only ever looked up by the
path rebuilt from its keys (the stored ``path`` is informative).

A vehicle is a family name or a vehicle TOML file; its runs are keyed by the vehicle's name, the task
carries the loaded vehicle (a worker, or a Ray node, need not see the file), and every manifest entry
and run file records the SHA-256 of the vehicle file (``vehicle_sha256``). A generation refuses, in
one line, to add runs of a vehicle name whose runs already under ``out`` came from a different file
(and that it does not redo): two files of one name never mix in a data set.

Workers run one thread each (``OMP_NUM_THREADS`` and friends set to 1, inherited by the
spawned processes and passed to Ray workers), so ``--workers N`` uses N cores. On a Ray cluster
(``ray_address``) every node needs the package and must see ``out`` (a shared file system).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import json
import math
import multiprocessing
import os
import resource
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from datagen.card import write_data_card
from datagen.dataset import (
    FORMAT_VERSION,
    METADATA_KEY,
    build_table,
    metadata_bytes,
    run_id,
    run_metadata,
    run_path,
    run_versions,
    sha256_file,
    vehicle_params,
    write_run,
)
from datagen.schema import RAW_RATE_HZ
from datagen.sensors import SensorConfig, sample
from suspension_sim import fileio
from suspension_sim.variation import COMPONENTS, LEVELS, instance_for_run
from suspension_sim.vehicle import Vehicle, VehicleFileError, is_vehicle_path, load_vehicle, vehicle_names

DEFAULT_VARIATION = "production"  # suspension_sim.variation.LEVELS; "none" drives the nominal vehicle
MANIFEST = "_manifest.json"
OLD_MANIFEST = "manifest.json"  # dataset formats 1 and 2
MANIFEST_FORMAT = 1
EXECUTORS = ("process", "ray")
ALL = "all"
THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                     "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")}
T = TypeVar("T")
GenerationProgress = Callable[[int, int, dict[str, Any], bool], None]  # (done, total, manifest entry, skipped); a failed run's entry has "error"
ENTRY_KEYS = ("run_id", "group", "scenario", "vehicle", "seed", "sha256", "config_sha256")  # every manifest entry has these


class GenerateError(ValueError):
    """Bad generation input or a failed run; the message is one line naming the field or run."""


class RunsFailedError(GenerateError):
    """Some runs failed (not written); the others were generated. ``failures``: one line per failed run."""

    def __init__(self, failures: list[str], total: int) -> None:
        self.failures = list(failures)
        super().__init__(f"{len(failures)} of {total} runs failed and were not written: {'; '.join(failures)}")


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (names, and the vehicle as the driver loaded it: small to send)."""

    group: str
    scenario: str
    vehicle: str
    seed: int
    root: str
    duration_s: float | None
    sensors: SensorConfig
    config_sha256: str
    vehicle_sha256: str = ""  # of the vehicle's file (vehicle_sha256())
    loaded: Vehicle | None = None  # None: the worker loads the family vehicle of that name
    variation: str = DEFAULT_VARIATION  # suspension_sim.variation.LEVELS: the as-built instance the run drives
    components: tuple[str, ...] | None = None  # suspension_sim.variation.COMPONENTS switched on; None: all of the level's

    @property
    def run_id(self) -> str:
        return run_id(self.group, self.scenario, self.vehicle, self.seed)

    @property
    def path(self) -> Path:
        return run_path(self.root, self.group, self.scenario, self.vehicle, self.seed)


@dataclass(frozen=True)
class GenerateResult:
    """What a generation did: every planned run's manifest entry and the throughput of the new ones."""

    root: Path
    entries: tuple[dict[str, Any], ...]
    generated: int
    skipped: int
    simulated_s: float  # simulated seconds of the runs generated now
    wall_s: float
    run_cpu_s: float = 0.0  # CPU seconds the workers spent in these runs (:func:`timed_run_task`)
    simulated_s_by_vehicle: tuple[tuple[str, float], ...] = ()  # of the runs generated now

    @property
    def runs(self) -> int:
        return len(self.entries)

    @property
    def sim_s_per_wall_s(self) -> float:
        return self.simulated_s / self.wall_s if self.wall_s > 0 else math.nan

    @property
    def sim_s_per_run_cpu_s(self) -> float:
        return self.simulated_s / self.run_cpu_s if self.run_cpu_s > 0 else math.nan

    def summary(self) -> str:
        return (f"{self.runs} runs ({self.generated} generated, {self.skipped} up to date), {self.simulated_s:.1f} simulated s, "
                f"{self.wall_s:.1f} wall s, {self.sim_s_per_wall_s:.1f} simulated s per wall s, "
                f"{self.sim_s_per_run_cpu_s:.1f} per worker CPU s")


def run_task(task: RunTask) -> dict[str, Any]:
    """Simulate one run, write its Parquet file and return its manifest entry (runs in a worker)."""
    from scenarios.runner import run_flags, simulate

    vehicle = task.loaded or load_vehicle(task.vehicle)  # nominal: what the metadata's vehicle_params and the sensors' calibration know
    instance = instance_for_run(vehicle, task.variation, task.scenario, task.seed, task.components)
    raw = simulate(instance.vehicle, task.scenario, task.seed, duration_s=task.duration_s)  # DivergedRunError: nothing written
    sampled = sample(raw, vehicle, task.sensors, instance.truth, plant=instance.vehicle)
    flags = run_flags(raw)
    meta = {**run_metadata(raw, vehicle, sampled, task.sensors), **flags, "vehicle_sha256": task.vehicle_sha256,
            "variation": task.variation, **_components_key(task.components), "instance_truth": instance.truth}
    keys = {"run_id": task.run_id, "vehicle": task.vehicle, "scenario": task.scenario, "group": task.group, "seed": task.seed}
    path = write_run(task.path, build_table({**keys, **sampled.columns}, meta))
    return {"run_id": task.run_id, "path": path.relative_to(task.root).as_posix(), "group": task.group,
            "scenario": task.scenario, "vehicle": task.vehicle, "seed": task.seed, "rows": sampled.rows,
            "simulated_s": len(raw.time_s) / RAW_RATE_HZ, "rolled_over": flags["rolled_over"], "spun": flags["spun"],
            "abs_active_s": flags["abs_active_s"], "esc_active_s": flags["esc_active_s"],
            "sha256": sha256_file(path), "config_sha256": task.config_sha256, "vehicle_sha256": task.vehicle_sha256,
            "variation": task.variation, **_components_key(task.components), "instance_truth": instance.truth}


def _components_key(components: tuple[str, ...] | None) -> dict[str, list[str]]:
    """``{"components": [...]}`` for a component subset, nothing for all of the level's (so such datasets keep their hashes)."""
    return {} if components is None else {"components": list(components)}


def check_components(components: tuple[str, ...] | list[str] | None, variation: str) -> tuple[str, ...] | None:
    """The component subset in :data:`~suspension_sim.variation.COMPONENTS` order (None: all of the level's); GenerateError
    (one line) for an unknown name, an empty subset or a subset at ``none`` (the ideal plant has no components to switch)."""
    if components is None:
        return None
    unknown = [c for c in components if c not in COMPONENTS]
    if unknown or not components:
        raise GenerateError(f"components: {f'unknown {unknown[0]!r}' if unknown else 'none given'}; valid: {', '.join(COMPONENTS)}")
    names = tuple(c for c in COMPONENTS if c in components)
    if variation == "none":
        raise GenerateError("components: only with a variation level other than none (none is the ideal plant)")
    return names


def warm_worker(vehicle: Vehicle | None = None) -> None:
    """A worker's start-up, before its first run: the modules a run imports (pandas too, which pyarrow imports on the
    first table it builds) and the step kernel with the road query it calls (loaded from numba's disk cache), on a
    few steps of ``vehicle`` (default ``WARM_VEHICLE``: the kernel is the same for every car) on a short rough road;
    nothing is written. The process pool's initializer and Ray's ``worker_process_setup_hook``. Best effort: if it
    fails, the worker starts cold, and its first run meets the same failure and reports it as that run's one-line
    error (a failed initializer would break the pool)."""
    try:
        import pandas  # noqa: F401  (pyarrow imports it lazily, in the first table a run builds: half a second)

        from scenarios.runner import simulate  # noqa: F401  (the scenario registry, the driver and the runner)
        from suspension_sim.road import RoadSpec
        from suspension_sim.simulator import Simulator

        car = vehicle if vehicle is not None else load_vehicle(WARM_VEHICLE)
        sim = Simulator.from_schema(car, RoadSpec(iso_class="C", length_m=12.8, width_m=6.4, seed=0))
        sim.reset(speed_m_per_s=10.0)
        sim.step(WARM_STEPS)
    except Exception:  # noqa: BLE001, S110  (the first run reports it)
        return


WARM_VEHICLE = "compact"
WARM_STEPS = 3  # steps of warm_worker: the first loads the kernels

RUN_CPU_KEY = "_run_cpu_s"  # on what timed_run_task returns; taken off before the entry goes into the manifest


def timed_run_task(task: RunTask) -> dict[str, Any]:
    """:func:`run_task` and the CPU seconds this worker spent on it (``RUN_CPU_KEY``): what the executors run.

    What a worker builds once per vehicle or road (the compiled model and its settle, the road surface)
    counts in the run that builds it. What it builds once per process counts in none: the interpreter's
    start and :func:`warm_worker` (imports, numba kernels) before its first run (on Ray when this process
    started it: :func:`ray_session`)."""
    c0 = time.process_time()
    entry = run_task(task)
    return {**entry, RUN_CPU_KEY: time.process_time() - c0}


def timed_run_bundle(bundle: tuple[RunTask, ...]) -> list[dict[str, Any] | Exception]:
    """:func:`timed_run_task` of each run of a bundle in turn, in one worker: a failed run's outcome is its exception
    (the others go on), as an executor reports a failed task."""
    outcomes: list[dict[str, Any] | Exception] = []
    for task in bundle:
        try:
            outcomes.append(timed_run_task(task))
        except Exception as exc:  # noqa: BLE001  (the run's outcome, reported by the caller)
            outcomes.append(exc)
    return outcomes


def road_bundles(tasks: list[RunTask], workers: int) -> list[tuple[RunTask, ...]]:
    """The runs in executor tasks: the runs of one road (scenario and seed: every vehicle drives the same one, except
    where the course is fitted to the car) in one bundle, so that one worker builds the road and its cache serves
    the others (a pool hands consecutive runs to different workers); the last ``workers`` bundles, the shortest
    runs, one run each, so that the workers finish together. In the tasks' order (:func:`plan`)."""
    groups: dict[tuple[str, int], list[RunTask]] = {}
    for task in tasks:
        groups.setdefault((task.scenario, task.seed), []).append(task)
    bundles = [tuple(g) for g in groups.values()]
    if workers <= 1:
        return bundles
    cut = max(0, len(bundles) - workers)
    return bundles[:cut] + [(task,) for bundle in bundles[cut:] for task in bundle]


def _unbundle(pairs: Iterator[tuple[tuple[RunTask, ...], Any]]) -> Iterator[tuple[RunTask, dict[str, Any] | BaseException]]:
    """Each run of each finished bundle with its outcome; a bundle whose task failed as a whole fails every run of it."""
    for bundle, outcomes in pairs:
        if isinstance(outcomes, BaseException):
            yield from ((task, outcomes) for task in bundle)
        else:
            yield from zip(bundle, outcomes)


# ---------------------------------------------------------------------------------------------
# Planning
# ---------------------------------------------------------------------------------------------

def _sha256_json(value: Any) -> str:
    return hashlib.sha256(metadata_bytes(value)).hexdigest()


def vehicle_sha256(vehicle: Vehicle) -> str:
    """SHA-256 of the file a vehicle was loaded from (of its canonical parameters if it has no file)."""
    if vehicle.source and Path(vehicle.source).is_file():
        return sha256_file(vehicle.source)
    return _sha256_json(vehicle_params(vehicle))


def _load_vehicles(refs: list[str]) -> dict[str, tuple[Vehicle, str]]:
    """name -> (vehicle, file SHA-256) of names and paths; two different files of one name are an error."""
    out: dict[str, tuple[Vehicle, str]] = {}
    for ref in refs:
        try:
            vehicle = load_vehicle(ref)
        except VehicleFileError as exc:
            raise GenerateError(f"vehicles: {exc}") from None
        sha = vehicle_sha256(vehicle)
        if vehicle.name in out and out[vehicle.name][1] != sha:
            raise GenerateError(f"vehicles: two different files of the vehicle {vehicle.name!r}: {out[vehicle.name][0].source} "
                                f"and {vehicle.source} (runs are keyed by the vehicle name)")
        out[vehicle.name] = (vehicle, sha)
    return out


def _selection_key(vehicles: str | list[str]) -> str | list[str]:
    """The ``--vehicles`` selection as recorded in the manifest: file paths (machine-specific) as vehicle names."""
    if vehicles == ALL:
        return vehicles
    refs = [v.strip() for v in (vehicles.split(",") if isinstance(vehicles, str) else vehicles) if v.strip()]
    if not any(is_vehicle_path(v) for v in refs):
        return vehicles
    return [Path(v).stem if is_vehicle_path(v) else v for v in refs]


def plan(group: str, scenario: str | None = None, vehicles: str | list[str] = ALL, seeds: int = 1,
         out: str | Path = "data", duration_s: float | None = None, sensors: SensorConfig = SensorConfig(),
         variation: str = DEFAULT_VARIATION, components: tuple[str, ...] | None = None) -> list[RunTask]:
    """The runs of a selection, checked: unknown group, scenario, vehicle, variation level or component, or bad numbers, raise one line."""
    from scenarios import registry

    if variation not in LEVELS:
        raise GenerateError(f"variation: unknown {variation!r}; valid: {', '.join(LEVELS)}")
    components = check_components(components, variation)

    groups = registry.groups()
    if group != ALL and group not in groups:
        raise GenerateError(f"group: unknown {group!r}; valid: {', '.join((*groups, ALL))}")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise GenerateError(f"seeds: must be an int >= 1, got {seeds!r}")
    if duration_s is not None and not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
        raise GenerateError(f"duration: must be a number > 0, got {duration_s!r}")
    in_group = registry.names(None if group == ALL else group)
    if scenario is not None:
        if scenario not in in_group:
            valid = registry.names() if group == ALL else in_group
            raise GenerateError(f"scenario: unknown {scenario!r} in group {group!r}; valid: {', '.join(valid)}")
        in_group = [scenario]
    family = vehicle_names()
    if vehicles == ALL:
        refs = family
    else:
        refs = [v.strip() for v in (vehicles.split(",") if isinstance(vehicles, str) else vehicles) if v.strip()]
        unknown = [v for v in refs if v not in family and not is_vehicle_path(v)]
        if not refs or unknown:
            raise GenerateError(f"vehicles: unknown {unknown[0] if unknown else vehicles!r}; valid: {ALL}, or a comma list of "
                                f"{', '.join(family)} or paths to .toml files")
    loaded = _load_vehicles(refs)
    bare = next((v for v, _ in loaded.values() if v.loading is None), None)
    if variation != "none" and bare is not None:
        raise GenerateError(f"{bare.source or bare.name}: loading: missing table (seats, boot, fuel tank, gross mass; needed by "
                            f"--variation {variation}); add it or use --variation none")
    common = {"duration_s": duration_s, "sensors": sensors.to_dict(), "versions": run_versions(), "variation": variation,
              **_components_key(components)}
    tasks, matched = [], set()
    for name in in_group:
        sc = registry.get(name)
        for vname, (vehicle, vehicle_sha) in loaded.items():
            if not sc.meant_for(vehicle):
                continue
            matched.add(vname)
            config_sha = _sha256_json({**common, "vehicle": vehicle_params(vehicle), "scenario": sc.to_dict()})
            for seed in range(seeds):
                tasks.append(RunTask(sc.group, sc.name, vname, seed, str(Path(out)), duration_s, sensors, config_sha,
                                     vehicle_sha, vehicle, variation, components))
    if vehicles != ALL and len(matched) < len(loaded):
        lost = next(v for v in loaded if v not in matched)
        raise GenerateError(f"vehicles: {lost!r} is not meant for any selected scenario ({', '.join(in_group)})")
    if not tasks:
        raise GenerateError(f"group: no scenario of {group!r} matches the selection")
    # Longest runs first, so the pool does not wait on one long run at the end; the runs of one road (scenario and
    # seed: every vehicle drives the same one) one after the other, so a worker's road cache holds it for the next.
    durations = {n: duration_s or registry.get(n).duration_s for n in in_group}
    return sorted(tasks, key=lambda t: (-durations[t.scenario], t.scenario, t.seed, t.run_id))


# ---------------------------------------------------------------------------------------------
# Manifest
# ---------------------------------------------------------------------------------------------

def read_manifest(root: str | Path) -> dict[str, Any]:
    """The manifest of a data-set root (an empty one if there is none yet)."""
    path = Path(root) / MANIFEST
    if not path.exists():
        return {"format_version": MANIFEST_FORMAT, "generations": [], "runs": []}
    try:
        manifest = json.loads(path.read_text())
        if not (isinstance(manifest, dict) and isinstance(manifest.get("runs"), list) and isinstance(manifest.get("generations"), list)):
            raise ValueError("expected an object with 'runs' and 'generations' lists")
        for i, entry in enumerate(manifest["runs"]):
            if not isinstance(entry, dict):
                raise TypeError(f"run entry {i} is not an object")
            missing = [k for k in ENTRY_KEYS if k not in entry]
            if missing:
                raise KeyError(f"run entry {i} has no {missing[0]!r}")
            expected = run_id(entry["group"], entry["scenario"], entry["vehicle"], entry["seed"])
            if entry["run_id"] != expected:
                raise ValueError(f"run entry {i}: run_id {entry['run_id']!r} does not match its keys ({expected!r})")
    except (ValueError, TypeError, KeyError, OSError) as exc:
        reason = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise GenerateError(f"{path}: not a valid manifest ({reason}); delete it to regenerate the data set") from None
    return manifest


def _manifest_text(manifest: dict[str, Any]) -> str:
    return json.dumps(manifest, indent=1, sort_keys=True) + "\n"


def write_manifest(root: str | Path, manifest: dict[str, Any]) -> bool:
    """Write the manifest atomically if its content changed; True if it was written."""
    path = Path(root) / MANIFEST
    manifest = {**manifest, "runs": sorted(manifest["runs"], key=lambda e: e["run_id"]),
                "generations": sorted(manifest["generations"], key=lambda g: json.dumps(g, sort_keys=True))}
    text = _manifest_text(manifest)
    if path.exists() and path.read_text() == text:
        return False
    fileio.atomic_write_text(path, text)
    return True


def _up_to_date(task: RunTask, entry: dict[str, Any] | None) -> bool:
    """The run's file (at the path rebuilt from its keys, never the entry's ``path``) matches its entry and holds this run
    (of this vehicle file: an entry from before ``vehicle_sha256`` was recorded counts as the family file)."""
    return (entry is not None and entry.get("config_sha256") == task.config_sha256
            and entry.get("vehicle_sha256", task.vehicle_sha256) == task.vehicle_sha256 and task.path.is_file()
            and sha256_file(task.path) == entry.get("sha256") and _stored_run_id(task.path) == task.run_id)


def check_vehicle_files(tasks: list[RunTask], entries: dict[str, dict[str, Any]], root: Path) -> None:
    """GenerateError (one line) if runs of a planned vehicle name that stay in ``root`` came from another file."""
    planned = {t.run_id for t in tasks}
    by_name = {t.vehicle: t for t in tasks}
    for entry in sorted(entries.values(), key=lambda e: e["run_id"]):
        task = by_name.get(entry["vehicle"])
        old = entry.get("vehicle_sha256")
        if task is None or entry["run_id"] in planned or not old or old == task.vehicle_sha256:
            continue
        source = task.loaded.source if task.loaded is not None else task.vehicle
        raise GenerateError(f"vehicles: {task.vehicle!r}: {source} (sha256 {task.vehicle_sha256[:12]}) is not the file the runs "
                            f"of {task.vehicle!r} in {root} came from (sha256 {old[:12]}, e.g. {entry['run_id']}); "
                            "give this vehicle another name or use another --out")


def _stored_run_id(path: Path) -> str | None:
    """The run id in a run file's metadata (None if it cannot be read)."""
    import pyarrow.parquet as pq

    try:
        return json.loads(pq.read_schema(path).metadata[METADATA_KEY]).get("run_id")
    except Exception:  # any unreadable file is simply not up to date
        return None


# ---------------------------------------------------------------------------------------------
# Executors
# ---------------------------------------------------------------------------------------------

@contextlib.contextmanager
def _single_threaded_env() -> Iterator[None]:
    """Set THREAD_ENV in this process (children inherit it) and restore it afterwards."""
    old = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


_PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal this process gets when its parent dies


def _start_worker(parent_pid: int, initializer: Callable[[], None] | None) -> None:
    """A pool worker's first act: on Linux, ask for SIGTERM when the parent process dies (a killed ``bench run`` or
    ``generate`` takes its workers with it instead of leaving them on their task), then ``initializer``."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before the request took effect
            os._exit(1)
    if initializer is not None:
        initializer()


def process_map(fn: Callable[[T], Any], tasks: list[T], workers: int, order: Callable[[T], Any],
                initializer: Callable[[], None] | None = None) -> Iterator[tuple[T, Any]]:
    """``(task, fn(task) or the exception it raised)`` as a local process pool finishes them ('spawn': no
    inherited state, safe with threads and MuJoCo; single-threaded workers that end with this process), tasks
    that finish together in ``order``; the ones not started are cancelled if the caller stops early."""
    context = multiprocessing.get_context("spawn")
    start = functools.partial(_start_worker, os.getpid(), initializer)
    with _single_threaded_env(), ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context,
                                                     initializer=start) as pool:
        futures = {pool.submit(fn, t): t for t in tasks}
        try:
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in sorted(done, key=lambda f: order(futures[f])):
                    exc = f.exception()
                    yield futures[f], exc if exc is not None else f.result()
        finally:
            for f in futures:
                f.cancel()


def _run_process(tasks: list[RunTask], workers: int) -> Iterator[tuple[RunTask, dict[str, Any] | BaseException]]:
    """The runs on a local process pool (:func:`process_map`, each worker started by :func:`warm_worker`), in
    :func:`road_bundles`; a failed run yields its exception."""
    bundles = road_bundles(tasks, workers)
    yield from _unbundle(process_map(timed_run_bundle, bundles, workers, order=lambda bundle: bundle[0].run_id,
                                     initializer=warm_worker))


@contextmanager
def ray_session(address: str | None, num_cpus: int | None) -> Iterator[Any]:
    """The ``ray`` module, joined to the cluster at ``address`` or to a local Ray (``num_cpus`` CPUs) it starts
    unless one is running (its workers single-threaded and started by :func:`warm_worker`); a Ray this call started
    is shut down at the end. Errors are one-line :class:`GenerateError`."""
    try:
        import ray
    except ImportError:
        raise GenerateError("executor: 'ray' needs the ray extra: pip install 'wheel-load-lab[ray]'") from None
    own = not ray.is_initialized()
    if own:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "runtime_env": {"env_vars": THREAD_ENV, "worker_process_setup_hook": warm_worker}}
        if address is None and num_cpus is not None:
            kwargs["num_cpus"] = num_cpus
        try:
            ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"ray-address: cannot connect to {address!r}" if address else "executor: cannot start a local Ray"
            raise GenerateError(f"{where}: {_one_line(exc)}") from None
    try:
        yield ray
    finally:
        if own:
            ray.shutdown()


def ray_map(ray: Any, fn: Callable[[T], Any], tasks: list[T], limit: int | None = None) -> Iterator[tuple[T, Any]]:
    """``(task, fn(task) or the exception it raised)`` as Ray tasks of one CPU finish (at most ``limit`` in flight
    when given); the ones still pending are cancelled if the caller stops early."""
    remote = ray.remote(num_cpus=1)(fn).options(runtime_env={"env_vars": THREAD_ENV})
    queue = list(tasks)
    refs: dict[Any, T] = {}
    try:
        while queue or refs:
            while queue and (limit is None or len(refs) < limit):
                task = queue.pop(0)
                refs[remote.remote(task)] = task
            finished, _ = ray.wait(list(refs), num_returns=1)
            task = refs.pop(finished[0])
            try:
                outcome = ray.get(finished[0])
            except ray.exceptions.RayTaskError as exc:
                outcome = exc.cause if getattr(exc, "cause", None) is not None else exc
            yield task, outcome
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)


def _run_ray(tasks: list[RunTask], workers: int, address: str | None) -> Iterator[tuple[RunTask, dict[str, Any] | BaseException]]:
    """The same run bundles (:func:`road_bundles`) as Ray tasks (one CPU each); starts a local Ray unless one is running."""
    with ray_session(address, workers) as ray:
        yield from _unbundle(ray_map(ray, timed_run_bundle, road_bundles(tasks, workers)))


def default_workers() -> int:
    """Cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------

def check_executor(executor: str, workers: int | None, ray_address: str | None) -> None:
    """One-line :class:`GenerateError` for an unknown executor, a bad worker count or a Ray address without Ray."""
    if executor not in EXECUTORS:
        raise GenerateError(f"executor: unknown {executor!r}; valid: {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise GenerateError(f"workers: must be an int >= 1, got {workers!r}")
    if ray_address is not None and executor != "ray":
        raise GenerateError("ray-address: only with --executor ray")


def generate(group: str, scenario: str | None = None, vehicles: str | list[str] = ALL, seeds: int = 1,
             out: str | Path = "data", workers: int | None = None, executor: str = "process", ray_address: str | None = None,
             duration_s: float | None = None, sensors: SensorConfig = SensorConfig(),
             progress: GenerationProgress | None = None, on_wait: Callable[[str], None] | None = None,
             variation: str = DEFAULT_VARIATION, components: tuple[str, ...] | None = None) -> GenerateResult:
    """Generate (or finish) the data set of a selection under ``out``; see the module docstring. ``components``: the
    :data:`suspension_sim.variation.COMPONENTS` the instances vary (None: all of ``variation``'s), e.g. one mismatch alone.

    ``on_wait`` is told (one line) when another process holds ``out`` and this one waits for it."""
    start = time.perf_counter()
    check_executor(executor, workers, ray_address)
    tasks = plan(group, scenario, vehicles, seeds, out, duration_s, sensors, variation, components)
    try:
        root = fileio.writable_dir(out, "out")
        with fileio.exclusive_lock(root, "out", wait=True, on_wait=on_wait):
            return _generate_locked(tasks, root, start, executor, workers, ray_address, progress,
                                    {"group": group, "scenario": scenario, "vehicles": _selection_key(vehicles), "seeds": seeds,
                                     "duration_s": duration_s, "sensors": sensors.to_dict(), "versions": run_versions(),
                                     "variation": variation, **_components_key(check_components(components, variation))})
    except fileio.FileSafetyError as exc:
        raise GenerateError(str(exc)) from None


def _generate_locked(tasks: list[RunTask], root: Path, start: float, executor: str, workers: int | None,
                     ray_address: str | None, progress: GenerationProgress | None, generation_config: dict[str, Any]) -> GenerateResult:
    """:func:`generate` once it holds the root's lock: the manifest is read here and written last."""
    if (root / OLD_MANIFEST).exists():
        raise GenerateError(f"out: {root} holds a dataset of an older format ({OLD_MANIFEST}, the partition keys inside the files); "
                            f"this version writes format {FORMAT_VERSION}: generate into a new folder, or delete this one")
    for stale in root.glob("group=*/scenario=*/vehicle=*/.run-*.tmp.parquet"):  # a killed writer's; we hold the lock
        stale.unlink(missing_ok=True)
    manifest = read_manifest(root)
    entries = {e["run_id"]: e for e in manifest["runs"]}
    check_vehicle_files(tasks, entries, root)
    generation = json.loads(metadata_bytes(generation_config))
    if generation not in manifest["generations"]:
        manifest["generations"].append(generation)
    total, done = len(tasks), 0
    todo = []
    for t in tasks:
        if _up_to_date(t, entries.get(t.run_id)):
            entries[t.run_id] = {**entries[t.run_id], "path": t.path.relative_to(root).as_posix()}
            done += 1
            if progress is not None:
                progress(done, total, entries[t.run_id], True)
        else:
            todo.append(t)
    skipped, simulated, run_cpu = done, 0.0, 0.0
    by_vehicle: dict[str, float] = {}
    failures: list[str] = []
    n = workers or default_workers()
    runner = iter(()) if not todo else _run_ray(todo, n, ray_address) if executor == "ray" else _run_process(todo, n)
    last_write = time.perf_counter()
    try:
        for task, entry in runner:
            done += 1
            if isinstance(entry, BaseException):
                text = _one_line(entry)
                failures.append(text if task.run_id in text else f"run {task.run_id}: {text}")
                entries.pop(task.run_id, None)  # an outdated entry must not stand for a run that now fails
                task.path.unlink(missing_ok=True)
                if progress is not None:
                    progress(done, total, {"run_id": task.run_id, "error": failures[-1]}, False)
                continue
            run_cpu += entry.pop(RUN_CPU_KEY, 0.0)
            by_vehicle[task.vehicle] = by_vehicle.get(task.vehicle, 0.0) + entry["simulated_s"]
            entries[entry["run_id"]] = entry
            simulated += entry["simulated_s"]
            if progress is not None:
                progress(done, total, entry, False)
            if time.perf_counter() - last_write > 2.0:  # keep finished runs if the generation is cut short
                write_manifest(root, {**manifest, "runs": list(entries.values())})
                last_write = time.perf_counter()
    finally:
        if todo:
            runner.close()  # cancels what has not run yet
        write_manifest(root, {**manifest, "runs": list(entries.values())})
    write_data_card(root, {**manifest, "runs": list(entries.values())})
    if failures:
        raise RunsFailedError(failures, total)
    planned = tuple(entries[t.run_id] for t in sorted(tasks, key=lambda t: t.run_id))
    return GenerateResult(root, planned, total - skipped, skipped, simulated, time.perf_counter() - start, run_cpu,
                          tuple(sorted(by_vehicle.items())))


@dataclass(frozen=True)
class Throughput:
    """A timed generation; ``worker_cpu_s`` (process pool only) tells a busy machine from a slow one."""

    result: GenerateResult
    workers: int
    worker_cpu_s: float
    load_average: float  # 1-minute load average when the measurement started

    @property
    def sim_s_per_wall_s(self) -> float:
        return self.result.sim_s_per_wall_s

    @property
    def sim_s_per_worker_cpu_s(self) -> float:
        return self.result.simulated_s / self.worker_cpu_s if self.worker_cpu_s > 0 else math.nan

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-ready: a figure that was not measured (the worker CPU on Ray) is None."""
        r = self.result
        out = {"runs": r.runs, "simulated_s": r.simulated_s, "wall_s": r.wall_s, "sim_s_per_wall_s": self.sim_s_per_wall_s,
               "workers": self.workers, "worker_cpu_s": self.worker_cpu_s, "sim_s_per_worker_cpu_s": self.sim_s_per_worker_cpu_s,
               "run_cpu_s": r.run_cpu_s, "sim_s_per_run_cpu_s": r.sim_s_per_run_cpu_s, "load_average": self.load_average}
        return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in out.items()}


def measure_throughput(group: str = "emergency", vehicles: str = ALL, seeds: int = 1, workers: int = 2,
                       executor: str = "process", duration_s: float | None = None) -> Throughput:
    """Generate a selection into a temporary directory (deleted after) and time it: simulated s per wall s."""
    tmp = tempfile.mkdtemp(prefix="wheel-load-throughput-")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        result = generate(group, vehicles=vehicles, seeds=seeds, out=tmp, workers=workers, executor=executor, duration_s=duration_s)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    return Throughput(result, workers, cpu if executor == "process" else math.nan, load)


def step_rates(vehicles: list[str | Vehicle] | tuple[str | Vehicle, ...], steps: int = 3000, repeats: int = 3) -> dict[str, float]:
    """Full-step rate (steps per CPU s of this process, :func:`suspension_sim.perf.measure`) of each vehicle (names,
    files or loaded vehicles), keyed by vehicle name: per CPU second like the workers' run CPU, so a busy machine cancels out."""
    from suspension_sim.perf import measure

    loaded = [v if isinstance(v, Vehicle) else load_vehicle(v) for v in vehicles]
    return {v.name: measure(v, steps=steps, repeats=repeats).full_steps_per_cpu_s for v in loaded}


STEP_WINDOW_S = 5.0  # length of each common stepping window of :func:`step_scaling`
STEP_START_S = 6.0  # a window opens this long after the pool is asked (spawn, imports, compile: about 2-4 s)
STEP_ROUNDS = 3  # alone / together alternations: the host's speed drifts by 20 % within minutes, alternating cancels the drift


def _window_rate(task: tuple[str, float, float]) -> tuple[float, float]:
    name, start, seconds = task
    from suspension_sim.perf import steps_per_cpu_s_in_window

    return steps_per_cpu_s_in_window(load_vehicle(name), start, seconds)


def step_scaling(vehicle: str, workers: int, seconds: float = STEP_WINDOW_S, rounds: int = STEP_ROUNDS) -> dict[str, Any]:
    """The machine's ceiling for ``workers``-process generation: the full-step rate per CPU second of one worker
    process alone and of ``workers`` processes stepping in the same wall-clock window, alternated ``rounds`` times;
    ``ratio`` (the mean rate together over the mean alone) times ``workers`` is the speedup the step itself allows
    when every core is busy (shared caches, memory bandwidth, the host's other tenants). ``late_s``: how late the
    latest process opened its window (0 when the start margin sufficed)."""
    rates: dict[str, list[float]] = {"alone": [], "together": []}
    late = 0.0
    for _ in range(rounds):
        for key, n in (("alone", 1), ("together", workers)):
            start = time.time() + STEP_START_S
            results = [r for _, r in process_map(_window_rate, [(vehicle, start, seconds)] * n, n, order=lambda t: 0)]
            failed = next((r for r in results if isinstance(r, BaseException)), None)
            if failed is not None:
                raise failed
            rates[key] += [rate for rate, _ in results]
            late = max(late, *(lag for _, lag in results))
    ratio = (sum(rates["together"]) / len(rates["together"])) / (sum(rates["alone"]) / len(rates["alone"]))
    return {"vehicle": vehicle, "workers": workers, "window_s": seconds, "rounds": rounds,
            "alone_steps_per_cpu_s": rates["alone"], "together_steps_per_cpu_s": rates["together"], "late_s": late,
            "ratio": ratio, "speedup_ceiling": workers * ratio}


def generation_efficiency(result: GenerateResult, full_steps_per_s: dict[str, float]) -> float:
    """Simulated s per worker CPU s over the full-step rate (steps per CPU s / 1000, :func:`step_rates`) of the same vehicles: the CPU the
    runs' steps alone take (simulated s x 1000 / steps/s per vehicle) over the CPU the runs took. 1: generation
    costs nothing beyond the physics step; 0.5: as much again goes to building, driving, sensors and writing."""
    if result.run_cpu_s <= 0 or not result.simulated_s_by_vehicle:
        return math.nan
    stepping = sum(sim_s * RAW_RATE_HZ / full_steps_per_s[v] for v, sim_s in result.simulated_s_by_vehicle)
    return stepping / result.run_cpu_s


def efficiency_between(result: GenerateResult, before: dict[str, float], after: dict[str, float]) -> dict[str, Any]:
    """:func:`generation_efficiency` over the mean of the full-step rates (:func:`step_rates`) measured just before and
    just after the generation, the host drifting by up to 20 % within minutes: ``efficiency``; ``efficiency_range``,
    the efficiencies over the rates before and after alone, [low, high]; ``full_steps_per_cpu_s``, the means."""
    rates = {v: 0.5 * (before[v] + after[v]) for v in before}
    ends = sorted(generation_efficiency(result, r) for r in (before, after))
    return {"efficiency": generation_efficiency(result, rates), "efficiency_range": ends, "full_steps_per_cpu_s": rates}


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__

