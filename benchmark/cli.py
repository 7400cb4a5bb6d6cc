"""``bench``: run the wheel-load benchmark, its ablation and its speed measurements."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
)

from benchmark import presets
from benchmark.data import DEFAULT_CACHE
from benchmark.splits import SPLITS, SplitError
from datagen.choices import NameList, OneOf, add_version_option, fail, option
from suspension_sim.variation import LEVELS

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Benchmark of wheel-load estimators on simulated data.")
console = Console()
ABLATION_SCENARIOS = ("normal", "emergency")
EXECUTORS = ("process", "ray")  # datagen.generate.EXECUTORS (not imported here: --help stays light)
INPUT_SET_NAMES = ("full", "paper", "no-load-cell")  # estimators.features.INPUT_SETS (checked equal by the tests)


def _registry_names() -> list[str]:
    import estimators

    return estimators.available()


SCENARIO = OneOf("scenario", [*presets.SCENARIOS, presets.ALL_SCENARIOS])
PRESET = OneOf("preset", lambda: list(presets.PRESETS), shown=list(presets.PRESETS))  # read when checked: presets can be added
SPLIT = OneOf("split", list(SPLITS))
EXECUTOR = OneOf("executor", EXECUTORS)
VARIATION = OneOf("variation", LEVELS)
INPUTS = OneOf("input set", INPUT_SET_NAMES)
ESTIMATORS = NameList("estimator", _registry_names, shown=list(presets.TITLES), checked_later=lambda name: ":" in name)  # module:Class


add_version_option(app, "bench")


def _check(kind: str, name: str, valid: list[str]) -> str:
    try:
        return presets.one_of(kind, name, valid)
    except ValueError as exc:
        fail(str(exc))
        raise


def _estimator_names(selection: str) -> list[str]:
    """Registry names of a selection: ``all``, or names and ``module:Class`` plug-ins (registered here)."""
    import estimators
    from estimators.base import PluginError, plug_in

    try:
        valid = estimators.available()  # with the entry-point plug-ins
    except PluginError as exc:
        fail(str(exc))
        raise
    if selection == "all":
        return valid
    names = list(dict.fromkeys(s.strip() for s in selection.split(",") if s.strip()))
    if not names:
        fail(f"no estimator given; valid: all, {', '.join(valid)}, or module:Class")
    out = []
    for name in names:
        if ":" in name:
            try:
                out.append(plug_in(name))
            except PluginError as exc:
                fail(str(exc))
        else:
            out.append(_check("estimator", name, ["all", *valid]))
    return list(dict.fromkeys(out))


def _with_vehicles(preset: presets.Preset, selection: str, chosen: tuple[presets.BenchScenario, ...]) -> presets.Preset:
    """The preset with ``--vehicles`` (names and .toml files): Formula Student cars for the fs scenarios, the rest for the others."""

    from scenarios.registry import FS_VEHICLE_CLASS
    from suspension_sim.vehicle import VehicleFileError, load_vehicle

    refs = list(dict.fromkeys(s.strip() for s in selection.split(",") if s.strip()))
    if not refs:
        fail("--vehicles: no vehicle given (a comma list of vehicle names and .toml files)")
    fs, road = [], []
    for ref in refs:
        try:
            vehicle = load_vehicle(ref)
        except VehicleFileError as exc:
            fail(f"--vehicles: {exc}")
            raise
        (fs if vehicle.vehicle_class == FS_VEHICLE_CLASS else road).append(ref)
    for s in chosen:
        if not (fs if s.fs else road):
            kind = "Formula Student car" if s.fs else f"road vehicle (not vehicle_class {FS_VEHICLE_CLASS!r})"
            fail(f"--vehicles: no {kind} among {', '.join(refs)} for the scenario '{s.name}'")
    return dataclasses.replace(preset, vehicles=tuple(road) or preset.vehicles, fs_vehicles=tuple(fs) or preset.fs_vehicles)


def _user_runs(data: Path):
    from benchmark.data import user_runs
    from datagen.schema import DatasetError

    try:
        return user_runs(data, log=lambda m: None)
    except DatasetError as exc:
        fail(str(exc))
        raise


def _seeds(count: int | None, preset: presets.Preset) -> tuple[int, ...]:
    n = preset.seeds if count is None else count
    if n < 1:
        fail(f"--seeds must be at least 1, got {n}")
    return tuple(range(n))


def _log(message: str) -> None:
    console.print(message, markup=False, highlight=False)


class RichDisplay:
    """Log lines, a progress bar over the runs of the generation and one over the epochs of each training."""

    def log(self, message: str) -> None:
        _log(message)

    @contextmanager
    def generation(self, description: str) -> Iterator[Callable[[int, int, dict[str, Any], bool], None]]:
        with _bar() as bar:
            task = bar.add_task(description, total=None, info="")

            def update(done: int, total: int, entry: dict[str, Any], skipped: bool) -> None:
                bar.update(task, total=total, completed=done, info=f"{'cached' if skipped else 'ran'} {entry['run_id']}")

            yield update

    @contextmanager
    def training(self, description: str) -> Iterator[Callable[[Any], None]]:
        with _bar() as bar:
            task = bar.add_task(description, total=None, info="")

            def update(p: Any) -> None:  # estimators.base.TrainingProgress
                info = "" if p.val_rmse_N is None else f"val RMSE {p.val_rmse_N:.1f} N "
                bar.update(task, total=p.max_epochs, completed=p.epoch, info=f"{info}{p.elapsed_s:.0f}/{p.budget_s:.0f} s")

            yield update


def _bar() -> Progress:
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console, transient=True,
                    disable=not console.is_terminal)


@contextmanager
def _human_output_to_stderr(active: bool) -> Iterator[None]:
    """With ``--json``: every log line, bar and table goes to stderr, stdout carries the JSON alone."""
    global console
    before = console
    if active:
        console = Console(stderr=True)
    try:
        yield
    finally:
        console = before


def _execute(config: "RunConfig", as_json: bool = False) -> None:  # noqa: F821 - imported lazily with benchmark.run
    with _human_output_to_stderr(as_json):
        _execute_run(config, as_json)


def _execute_run(config: "RunConfig", as_json: bool) -> None:  # noqa: F821
    from benchmark import report
    from benchmark.run import RecordingFailed, context, run
    from datagen.generate import GenerateError
    from datagen.schema import DatasetError
    from estimators.base import ModelFileError
    from suspension_sim.fileio import FileSafetyError
    from suspension_sim.vehicle import VehicleFileError

    if config.record:  # before any generation or training: an unusable rerun-sdk fails in a second
        from datagen.record import RecordingUnsupported, check_recording_support

        try:
            check_recording_support()
        except RecordingUnsupported as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(1) from None
    failure = None
    try:
        results = run(config, RichDisplay())
    except (SplitError, DatasetError, GenerateError, FileSafetyError, ModelFileError, VehicleFileError) as exc:
        fail(str(exc))
    except RecordingFailed as exc:  # every output but the recording is written
        results, failure = exc.results, exc
    summary = json.loads((config.out / "summary.json").read_text())
    for table in report.tables(results, context(config), report.interval_index(summary.get("scenarios", [summary]))):
        console.print(report.to_rich(table))
    console.print(f"wrote {config.out / 'report.md'}", markup=False, highlight=False)
    if as_json:  # the summary as written (metrics, breakdowns, timing, dataset, plots)
        typer.echo(json.dumps(summary, indent=2))
    if failure is not None:
        typer.echo(f"error: {failure}", err=True)
        raise typer.Exit(1)


@app.command()
def run(
    scenario: str | None = option(None, "--scenario", names=SCENARIO, help="Benchmark scenario, or all of them "
                                  "(default: normal; with --data: every run of the dataset)."),
    estimator_selection: str = option("all", "--estimators", names=ESTIMATORS,
                                      help="'all' or a comma list of registry names and module:Class plug-ins "
                                           "(subclasses of estimators.base.Estimator)."),
    seeds: int | None = typer.Option(None, "--seeds", help="Training seeds 0..N-1 (default: the preset's)."),
    preset_name: str = option("default", "--preset", names=PRESET, help="Dataset size, seeds and budgets."),
    split: str = option("runs", "--split", names=SPLIT, help="How runs are split into train, val and test."),
    out: Path | None = typer.Option(None, "--out", help="Output folder (default results/<scenario>-<preset>/)."),
    force: bool = typer.Option(False, "--force", help="Retrain every (estimator, seed) pair, even finished ones."),
    record: bool = typer.Option(False, "--record", help="Also write a Rerun recording of the most severe test run."),
    data_dir: Path = typer.Option(DEFAULT_CACHE, "--data-dir", help="Dataset cache folder."),
    vehicles: str | None = typer.Option(None, "--vehicles", help="The vehicles instead of the preset's: a comma list of names and "
                                        ".toml files (Formula Student cars drive the fs scenarios, the others normal and emergency)."),
    data: Path | None = typer.Option(None, "--data", help="Score on this dataset (our schema: run files, _manifest.json) "
                                     "instead of generating one."),
    as_json: bool = typer.Option(False, "--json", help="Print summary.json (metrics per estimator, manoeuvre and |a_y| bin) on stdout; "
                                 "logs and tables go to stderr."),
    executor: str = option("process", "--executor", names=EXECUTOR,
                           help="Local processes or Ray, for the generation and the (estimator, seed) pairs."),
    ray_address: str | None = typer.Option(None, "--ray-address", help="Ray cluster address (default: start a local Ray)."),
    workers: int | None = typer.Option(None, "--workers", help="Generation runs, searches and (estimator, seed) trainings at a time "
                                       "(default: the preset's, else one per core)."),
    variation: str | None = option(None, "--variation", names=VARIATION,
                                   help="As-built vehicle instance per generated run: none (the ideal plant: rigid, no ABS/ESC, drive on the wheel motors), production "
                                   "(the default) or worn."),
    inputs: str = option("full", "--inputs", names=INPUTS, help="What every estimator may read: full (the paper's channels, IMU, "
                         "wheel speeds, rack, vehicle speed), paper (the paper's 37 channels) or no-load-cell (full without the strut forces)."),
    search_trials: int | None = typer.Option(None, "--search-trials", help="Hyperparameter-search trials on validation per learned "
                                             "estimator (default: the preset's; 0: the configs' defaults)."),
    ensemble: bool = typer.Option(False, "--ensemble", help="Also score each estimator's training seeds as one ensemble "
                                  "(rows <estimator>-ensemble, raw and calibrated on validation)."),
    cross_vehicle: bool = typer.Option(True, "--cross-vehicle/--no-cross-vehicle",
                                       help="On the unseen-vehicle split: train every pair once more per other non-test vehicle "
                                       "and calibrate across the held-out vehicles (rows <estimator>+xv-conformal)."),
) -> None:
    """Select each learned estimator's configuration on validation, train it once per seed, score it on the test split."""
    from benchmark.data import runs_of
    from benchmark.run import RunConfig
    from datagen.generate import GenerateError, check_executor

    try:
        check_executor(executor, workers, ray_address)
    except GenerateError as exc:
        fail(str(exc))

    if scenario is not None:
        _check("scenario", scenario, [*presets.SCENARIOS, presets.ALL_SCENARIOS])
    _check("preset", preset_name, list(presets.PRESETS))
    _check("split", split, list(SPLITS))
    names = _estimator_names(estimator_selection)
    preset = presets.preset(preset_name)
    if search_trials is not None and search_trials < 0:
        fail(f"--search-trials must be at least 0, got {search_trials}")
    if data is not None:
        if vehicles is not None:
            fail("--vehicles: not with --data (the dataset's own vehicles are scored)")
        if record:
            fail("--record: not with --data (a recording simulates the run again)")
        if variation is not None:
            fail("--variation: not with --data (the dataset's runs were generated at their own level)")
        runs = _user_runs(data)
        if scenario is None:
            chosen: tuple[presets.BenchScenario, ...] = (presets.BenchScenario("data", f"Dataset {data.resolve().name}", "*", None, False),)
        else:
            chosen = tuple(s for s in presets.scenarios(scenario) if not runs_of(runs, s).empty)
            if not chosen:
                groups = ", ".join(sorted(runs["group"].astype(str).unique()))
                fail(f"--scenario: {data} has no runs of {scenario!r} (its groups: {groups})")
        default_out = Path("results") / f"data-{data.resolve().name}-{scenario or 'all'}-{preset_name}"
    else:
        scenario = scenario or "normal"
        chosen = presets.scenarios(scenario)
        default_out = Path("results") / f"{scenario}-{preset_name}"
        if vehicles is not None:
            preset = _with_vehicles(preset, vehicles, chosen)
        preset = dataclasses.replace(preset, variation=variation or preset.variation)
    config = RunConfig("run", chosen, preset, presets.candidates(names), _seeds(seeds, preset), split,
                       out or default_out, data_dir, force, record, data=data, executor=executor, workers=workers,
                       ray_address=ray_address, inputs=inputs, search_trials=search_trials, ensemble=ensemble,
                       cross_vehicle=cross_vehicle)
    _execute(config, as_json)


@app.command()
def ablation(
    scenario: str = option("normal", "--scenario", names=OneOf("scenario", ABLATION_SCENARIOS), help="Benchmark scenario."),
    seeds: int | None = typer.Option(None, "--seeds", help="Training seeds 0..N-1 (default: the preset's)."),
    preset_name: str = option("default", "--preset", names=PRESET, help="Dataset size, seeds and budgets."),
    split: str = option("runs", "--split", names=SPLIT, help="How runs are split into train, val and test."),
    out: Path | None = typer.Option(None, "--out", help="Output folder (default results/ablation-<scenario>-<preset>/)."),
    force: bool = typer.Option(False, "--force", help="Retrain every (variant, seed) pair, even finished ones."),
    data_dir: Path = typer.Option(DEFAULT_CACHE, "--data-dir", help="Dataset cache folder."),
) -> None:
    """The paper's ablation: DBPnet without physics loss, without the Bayesian layer, without DPC, and full."""
    import estimators
    from benchmark.run import RunConfig

    _check("scenario", scenario, list(ABLATION_SCENARIOS))
    _check("preset", preset_name, list(presets.PRESETS))
    _check("split", split, list(SPLITS))
    _check("estimator", "dbpnet", estimators.available())
    preset = presets.preset(preset_name)
    config = RunConfig("ablation", presets.scenarios(scenario), preset, presets.ABLATION, _seeds(seeds, preset), split,
                       out or Path("results") / f"ablation-{scenario}-{preset_name}", data_dir, force, False)
    _execute(config)


@app.command()
def mismatch(
    scenario: str = option("emergency", "--scenario", names=OneOf("scenario", list(presets.SCENARIOS)), help="Benchmark scenario."),
    preset_name: str = option("default", "--preset", names=PRESET, help="Dataset size and split."),
    vehicles: str | None = typer.Option(None, "--vehicles", help="The vehicles instead of the preset's (names and .toml files)."),
    seeds: int | None = typer.Option(None, "--seeds", help="Runs per (vehicle, manoeuvre) of every plant's dataset (default: the preset's)."),
    out: Path | None = typer.Option(None, "--out", help="Output folder (default results/mismatch-<scenario>-<preset>/)."),
    data_dir: Path = typer.Option(DEFAULT_CACHE, "--data-dir", help="Dataset cache folder."),
    workers: int | None = typer.Option(None, "--workers", help="Generation runs at a time (default: the preset's)."),
    as_json: bool = typer.Option(False, "--json", help="Print mismatch.json on stdout; logs go to stderr."),
) -> None:
    """Static, SLLM and EKF error on the ideal plant, production, worn and each mismatch alone (benchmark.mismatch)."""
    from benchmark.mismatch import MismatchConfig, run_mismatch
    from datagen.generate import GenerateError, check_executor
    from datagen.schema import DatasetError
    from suspension_sim.fileio import FileSafetyError

    try:
        check_executor("process", workers, None)
    except GenerateError as exc:
        fail(str(exc))
    if seeds is not None and seeds < 3:
        fail(f"--seeds must be at least 3 (train, val and test runs per vehicle and manoeuvre), got {seeds}")
    preset = presets.preset(preset_name)
    chosen = presets.scenarios(scenario)
    if vehicles is not None:
        preset = _with_vehicles(preset, vehicles, chosen)
    if seeds is not None:
        preset = dataclasses.replace(preset, data_seeds=seeds)
    config = MismatchConfig(chosen[0], preset, out or Path("results") / f"mismatch-{scenario}-{preset_name}", data_dir, workers)
    with _human_output_to_stderr(as_json):
        try:
            result = run_mismatch(config, RichDisplay())
        except (SplitError, DatasetError, GenerateError, FileSafetyError) as exc:
            fail(str(exc))
            raise
        console.print((config.out / "mismatch.md").read_text(), markup=False, highlight=False)
    if as_json:
        typer.echo(json.dumps(result, indent=2))


@app.command()
def perf(
    estimator_selection: str = option("all", "--estimators", names=ESTIMATORS,
                                            help="'all' or a comma list of registry names."),
    preset_name: str = option("smoke", "--preset", names=PRESET, help="Training data and budget."),
    vehicle: str = typer.Option("fs_car", "--vehicle", help="Vehicle of the simulator and generation timings."),
    data_dir: Path = typer.Option(DEFAULT_CACHE, "--data-dir", help="Dataset cache folder."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables."),
) -> None:
    """Training time and memory, inference time per sample and latency per estimator; simulator and generation speed."""
    from benchmark import perf as perf_mod

    _check("preset", preset_name, list(presets.PRESETS))
    from suspension_sim.vehicle import vehicle_names

    _check("vehicle", vehicle, vehicle_names())
    names = _estimator_names(estimator_selection)
    log = (lambda m: None) if as_json else _log
    result = perf_mod.measure_all(names, presets.preset(preset_name), vehicle, data_dir, log)
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    for table in perf_mod.tables(result):
        console.print(table)


if __name__ == "__main__":
    app()
