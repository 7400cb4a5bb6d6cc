"""``suspension-sim``: the vehicle family, MJCF generation, validation, trim and speed, tires.

Every command that takes a vehicle takes a family name or a path to a vehicle TOML file; a vehicle
without a committed MJCF gets one generated into the cache (:func:`suspension_sim.mjcf.model_dir`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console
from rich.table import Table

from datagen.choices import NameList, OneOf, add_version_option, fail, option
from suspension_sim.variation import COMPONENTS, LEVELS
from suspension_sim.vehicle import Vehicle, VehicleFileError, load_vehicle, vehicle_names

if TYPE_CHECKING:
    from datagen.generate import GenerateResult

app = typer.Typer(add_completion=False, no_args_is_help=True, help="MuJoCo full-vehicle simulator with ground-truth wheel loads.")
tire_app = typer.Typer(add_completion=False, no_args_is_help=True, help="Tire files: show one, convert between TOML and .tir.")
app.add_typer(tire_app, name="tire")
console = Console()
VEHICLE_HELP = "Vehicle name or path to a .toml file"


def _groups() -> list[str]:
    from scenarios import registry

    return [*registry.groups(), "all"]


_AS_GENERATE = "{kind}: unknown '{value}'; valid: {valid}"  # the wording of datagen.generate's own checks
GROUP = OneOf("group", _groups, shown=("normal", "emergency", "fs", "all"), message=_AS_GENERATE)  # shown: registry.GROUPS (tested)
EXECUTOR = OneOf("executor", ("process", "ray"), message=_AS_GENERATE)  # datagen.generate.EXECUTORS (tested)
VARIATION = OneOf("variation", LEVELS, message=_AS_GENERATE)
COMPONENT_NAMES = NameList("component", COMPONENTS)
VARIATION_HELP = ("As-built vehicle instance per run: none (the ideal plant: rigid linkage, no ABS/ESC, drive reaction on the upright), "
                  "production (load state, tolerances, dampers, load cell, bushings, half-shafts, ABS/ESC) or worn.")
INSTANCE_HELP = "an as-built instance (drawn as the run of --scenario with --seed draws it; none: the ideal plant) instead of the nominal car of the TOML"


add_version_option(app, "suspension-sim")


def _vehicles(selection: str) -> list:
    names = vehicle_names() if selection == "all" else [s.strip() for s in selection.split(",") if s.strip()]
    try:
        return [load_vehicle(n) for n in names]
    except VehicleFileError as exc:
        fail(str(exc))
        raise


@app.command()
def vehicles(as_json: bool = typer.Option(False, "--json", help="One JSON object per vehicle.")) -> None:
    """List the vehicle family: name, class, suspension, mass."""
    rows = []
    for v in _vehicles("all"):
        rows.append({"name": v.name, "class": v.vehicle_class, "suspension_front": v.front.suspension,
                     "suspension_rear": v.rear.suspension, "total_mass_kg": round(v.total_mass_kg, 2),
                     "driven_axle": v.drivetrain.driven_axle})
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table("name", "class", "front", "rear", "mass (kg)", "driven")
    table.columns[0].no_wrap = True
    for r in rows:
        table.add_row(r["name"], r["class"], r["suspension_front"], r["suspension_rear"], f"{r['total_mass_kg']:.1f}", r["driven_axle"])
    console.print(table)


@app.command()
def build(vehicle: str = typer.Argument("all", help=f"{VEHICLE_HELP}, comma list, or 'all'.")) -> None:
    """Regenerate suspension_sim/models/mjcf/<vehicle>/{vehicle.xml, scene.xml} from the schema (a vehicle
    from another file: its cache folder)."""
    from pathlib import Path

    from suspension_sim.fileio import FileSafetyError
    from suspension_sim.mjcf import model_dir, write_mjcf
    from suspension_sim.paths import VEHICLES_DIR

    for v in _vehicles(vehicle):
        try:
            if Path(v.source).resolve() == (VEHICLES_DIR / f"{v.name}.toml").resolve():
                typer.echo(f"wrote {write_mjcf(v).parent}")
            else:
                typer.echo(f"model of {v.source} in {model_dir(v)}")
        except (OSError, FileSafetyError) as exc:
            fail(f"{v.name}: cannot write its MJCF: {exc}")


@app.command()
def trim(vehicle: str = typer.Argument(..., help=f"{VEHICLE_HELP}."),
         write: bool = typer.Option(False, "--write", help="Rewrite spring_free_length_m in the TOML.")) -> None:
    """Spring free lengths that put the static ride height at the design hardpoints."""
    from suspension_sim.elasto import is_rigid, rigid
    from suspension_sim.trim import (
        design_coilover_length_m,
        static_coilover_lengths_m,
        trim_free_lengths,
        write_free_lengths,
    )

    (v,) = _vehicles(vehicle)
    trimmed = trim_free_lengths(v)
    static = static_coilover_lengths_m(trimmed)
    for axle in ("front", "rear"):
        typer.echo(f"{axle}: spring_free_length_m {v.axles[axle].spring_free_length_m:.5f} -> {trimmed.axles[axle].spring_free_length_m:.5f} "
                   f"(static {static[axle]:.5f}, design {design_coilover_length_m(v, axle):.5f})")
    if not is_rigid(v):  # the ideal plant's free lengths are kept as they were before issue 12 (never written)
        before, trimmed_rigid = rigid(v), trim_free_lengths(rigid(v))
        for axle in ("front", "rear"):
            typer.echo(f"{axle}: rigid_spring_free_length_m {before.axles[axle].spring_free_length_m:.5f} (kept; trim: "
                       f"{trimmed_rigid.axles[axle].spring_free_length_m:.5f})")
    if write:
        write_free_lengths(v.source, trimmed)
        typer.echo(f"updated {v.source}")


@app.command()
def validate(vehicle: str = typer.Argument("all", help=f"{VEHICLE_HELP}, comma list, or 'all'."),
             as_json: bool = typer.Option(False, "--json", help="JSON: one object per vehicle with its checks."),
             pinocchio: bool = typer.Option(False, "--pinocchio", help="Add per-corner kinematics, Pinocchio and SLLM cross-checks."),
             variation: str | None = option(None, "--variation", names=VARIATION, help=f"Check {INSTANCE_HELP}."),
             seed: int = typer.Option(0, "--seed", help="Run seed of the instance (with --variation)."),
             scenario: str = typer.Option("fishhook", "--scenario", help="Scenario of the run whose instance is checked (with --variation).")) -> None:
    """Static loads, loop closure at rest and on a rough road, and wheel rates, per vehicle (or per as-built instance)."""
    from suspension_sim.validate import pinocchio_checks, validate_vehicle_model

    results = []
    chosen = _vehicles(vehicle)
    if seed < 0:
        fail(f"seed: must be >= 0, got {seed}")
    for nominal in chosen:  # a vehicle without a committed MJCF gets one in the cache (Simulator); an instance is built in memory
        v = nominal if variation is None else _instance(nominal, variation, scenario, seed)
        checks = validate_vehicle_model(v, in_memory=variation is not None) + (pinocchio_checks(v) if pinocchio else [])
        results.append({"vehicle": v.name, "checks": [c.to_dict() for c in checks], "passed": all(c.passed for c in checks)})
        if not as_json:
            table = Table("check", "value", "limit", "unit", "result", title=v.name)
            table.columns[0].no_wrap = True
            for c in checks:
                table.add_row(c.name, f"{c.value:.4g}", f"{c.limit:g}", c.unit, "[green]pass[/]" if c.passed else "[red]FAIL[/]")
            console.print(table)
    if as_json:
        typer.echo(json.dumps(results, indent=2, default=float))
    if not all(r["passed"] for r in results):
        raise typer.Exit(1)


def _instance(nominal: Vehicle, variation: str, scenario: str, seed: int) -> Vehicle:
    """The as-built vehicle of run (nominal, scenario, seed) at ``variation``; a bad draw is one line, exit 2."""
    from suspension_sim.variation import VariationError, instance_for_run

    try:
        return instance_for_run(nominal, variation, scenario, seed).vehicle
    except VariationError as exc:
        fail(str(exc))
        raise


@app.command()
def kc(vehicle: str = typer.Argument(..., help=f"{VEHICLE_HELP}."),
       out: str = typer.Option(..., "--out", help="Directory for the CSV tables and PNG plots."),
       as_json: bool = typer.Option(False, "--json", help="Print the gradient table as JSON on stdout (file lines on stderr)."),
       variation: str | None = option(None, "--variation", names=VARIATION, help=f"Test {INSTANCE_HELP}."),
       seed: int = typer.Option(0, "--seed", help="Run seed of the instance (with --variation)."),
       scenario: str = typer.Option("kc", "--scenario", help="Scenario name the instance stream is keyed on (with --variation).")) -> None:
    """K&C report (Adams Car style, deg and mm, left and right): parallel and opposite wheel travel, rack travel, gradients."""
    from suspension_sim.kc import gradient_table, write_report
    (v,) = _vehicles(vehicle)
    if seed < 0:
        fail(f"seed: must be >= 0, got {seed}")
    if variation is not None:
        v = _instance(v, variation, scenario, seed)
    table = gradient_table(v)
    for path in write_report(v, out, table):
        typer.echo(f"wrote {path}", err=as_json)
    if as_json:
        typer.echo(json.dumps(table, indent=2))
        return
    grid = Table(title=f"{v.name}: K&C at design position")
    for name in ("axle", "gradient", "unit"):
        grid.add_column(name, no_wrap=True, min_width=len(max((g[name if name != "gradient" else "name"] for g in table["gradients"]), key=len)))
    for name in ("left", "right"):
        grid.add_column(name, no_wrap=True, justify="right", min_width=9)
    wide = console.width >= 120  # else the definitions are in gradients.csv / gradients.json only
    if wide:
        grid.add_column("definition", overflow="fold")
    for g in table["gradients"]:
        grid.add_row(g["axle"], g["name"], g["unit"], *("n/a" if x is None else f"{x:.4g}" for x in (g["left"], g["right"])),
                     *([g["definition"]] if wide else []))
    console.print(grid)
    if not wide:
        typer.echo(f"definitions: {Path(out) / 'gradients.csv'}")


@app.command()
def perf(vehicle: str = typer.Option("fs_car", "--vehicle", help=f"{VEHICLE_HELP}: the vehicle to time."),
         variation: str | None = option(None, "--variation", names=VARIATION, help="Time an as-built instance (drawn as the run of --seed "
                                        "of the first scenario meant for the vehicle draws it; none: the ideal plant) instead of the nominal car."),
         seed: int = typer.Option(0, "--seed", help="Run seed of the instance (with --variation)."),
         as_json: bool = typer.Option(False, "--json")) -> None:
    """Steps per second of the full vehicle against bare mj_step, their ratio and real-time factor."""
    import mujoco

    from scenarios import registry
    from suspension_sim.mjcf import build_vehicle_xml
    from suspension_sim.perf import measure

    (nominal,) = _vehicles(vehicle)
    if seed < 0:
        fail(f"seed: must be >= 0, got {seed}")
    if variation is None:
        result = measure(nominal)
    else:
        scenario = next(n for n in registry.names() if registry.get(n).meant_for(nominal))
        v = _instance(nominal, variation, scenario, seed)
        result = measure(v, model=mujoco.MjModel.from_xml_string(build_vehicle_xml(v)))
    if as_json:
        typer.echo(json.dumps(result.to_dict(), indent=2))
        return
    table = Table("vehicle", "full (steps/s)", "bare mj_step (steps/s)", "ratio", "real-time factor")
    table.columns[0].no_wrap = True
    table.add_row(nominal.name, f"{result.full_steps_per_s:,.0f}", f"{result.bare_steps_per_s:,.0f}", f"{result.ratio:.2f}", f"{result.real_time_factor:.1f}x")
    console.print(table)


@app.command()
def fmvss126(vehicle: str = typer.Argument("all", help=f"{VEHICLE_HELP}, comma list, or 'all' (the road cars)."),
             seed: int = typer.Option(0, "--seed", help="Run seed (it draws the steer direction, start and speed)."),
             esc: bool = typer.Option(True, "--esc/--no-esc", help="Run with the car's ESC, or with it switched off."),
             as_json: bool = typer.Option(False, "--json", help="JSON: one object per vehicle with the criteria.")) -> None:
    """FMVSS 126 sine with dwell at 6.5 x the 0.3 g angle: yaw-rate ratios at COS + 1 s and + 1.75 s, lateral displacement."""
    import dataclasses

    from scenarios.fmvss126 import fmvss126 as criteria
    from scenarios.registry import get
    from scenarios.runner import run_flags, simulate

    scenario = get("sine_with_dwell")
    chosen = [v for v in _vehicles(vehicle) if vehicle != "all" or scenario.meant_for(v)]
    for v in chosen:
        if not scenario.meant_for(v):
            fail(f"vehicle: {v.name} is not a road car; sine_with_dwell (FMVSS 126) is for the road cars")
    results = []
    for v in chosen:
        driven = dataclasses.replace(v, chassis_control=dataclasses.replace(v.chassis_control, esc=esc and v.chassis_control.esc))
        raw = simulate(driven, scenario, seed)
        flags = run_flags(raw)
        results.append({"vehicle": v.name, "esc": driven.chassis_control.esc, **criteria(raw, v.total_mass_kg).to_dict(),
                        "spun": flags["spun"], "rolled_over": flags["rolled_over"], "esc_active_s": flags["esc_active_s"]})
    if as_json:
        typer.echo(json.dumps(results, indent=2))
    else:
        table = Table("vehicle", "ESC", "r(COS+1)/peak", "r(COS+1.75)/peak", "lateral (m)", "spun", "result",
                      title=f"FMVSS 126 sine with dwell, seed {seed}: limits 0.35, 0.20, lateral at BOS + 1.07 s")
        table.columns[0].no_wrap = True
        for r in results:
            table.add_row(r["vehicle"], "on" if r["esc"] else "off", f"{r['yaw_rate_ratio_1s']:.3f}", f"{r['yaw_rate_ratio_1p75s']:.3f}",
                          f"{r['lateral_displacement_m']:.2f} >= {r['displacement_limit_m']:g}", "yes" if r["spun"] else "no",
                          "[green]pass[/]" if r["passed"] else "[red]FAIL[/]")
        console.print(table)
    if not all(r["passed"] for r in results):
        raise typer.Exit(1)


@app.command()
def schema(as_json: bool = typer.Option(False, "--json", help="JSON: one object per column, with rates and noise.")) -> None:
    """The data-set columns: name, dtype, unit, kind, corner, sensor noise, description; output rates per group."""
    from datagen.card import noise_text, schema_rows
    from datagen.sensors import SensorConfig

    config = SensorConfig()
    rows = schema_rows(config)
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    rates, cut = rows[0]["rate_hz"], rows[0]["anti_alias_cutoff_hz"]
    typer.echo("output rates (1 kHz simulation; anti-alias Butterworth order "
               f"{config.filter_order}, zero-phase, cut-off {config.cutoff_fraction:g} x the output Nyquist frequency): "
               + ", ".join(f"{g} {rates[g]:g} Hz (cut-off {cut[g]:g} Hz)" for g in rates))
    typer.echo("sensor noise: y = Q(clip(x + bias + white + spikes)); std = white noise and quantisation at each group's rate, "
               "in the column's unit; `--json` has every figure and its source. group, scenario, vehicle: hive partition keys (in the path).")
    table = Table("name", "dtype", "unit", "kind", "corner", "noise", "description")
    table.columns[0].no_wrap = True
    for r in rows:
        table.add_row(r["name"], r["dtype"], r["unit"], r["kind"], r["corner"] or "", noise_text(r["noise"], r["kind"]), r["description"])
    console.print(table)


@app.command()
def scenarios(as_json: bool = typer.Option(False, "--json", help="JSON: one object per scenario.")) -> None:
    """The scenario registry: name, group, vehicles it is meant for, duration, description."""
    from scenarios import registry

    rows = [registry.get(n).to_dict() for n in registry.names()]
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table("name", "group", "vehicles", "duration (s)", "description")
    table.columns[0].no_wrap = table.columns[1].no_wrap = True
    for r in rows:
        vehicles = r["vehicles"] if isinstance(r["vehicles"], str) else ",".join(r["vehicles"])
        table.add_row(r["name"], r["group"], vehicles, f"{r['duration_s']:g}", r["description"])
    console.print(table)


@app.command()
def generate(group: str = option(..., "--group", names=GROUP, help="Scenario group, or all of them."),
             scenario: str = typer.Option(None, "--scenario", help="One scenario of the group (default: all of them)."),
             vehicles: str = typer.Option("all", "--vehicles", help="'all' (every vehicle each scenario is meant for) or a comma list "
                                                                   "of names and .toml paths (a file's runs are keyed by its vehicle name)."),
             seeds: int = typer.Option(1, "--seeds", help="Seeds 0..N-1 per (scenario, vehicle)."),
             out: str = typer.Option("data", "--out", help="Data-set root directory."),
             workers: int = typer.Option(None, "--workers", help="Parallel runs (default: all cores)."),
             executor: str = option("process", "--executor", names=EXECUTOR, help="Local processes or Ray."),
             ray_address: str = typer.Option(None, "--ray-address", help="Ray cluster address (default: start a local Ray)."),
             duration: float = typer.Option(None, "--duration", help="Override every run's duration (s)."),
             variation: str = option("production", "--variation", names=VARIATION, help=VARIATION_HELP),
             components: str = option(None, "--components", names=COMPONENT_NAMES,
                                      help="Vary only these components of the level (default: all of them), e.g. one mismatch alone."),
             as_json: bool = typer.Option(False, "--json", help="Print the result (counts, throughput, every run's manifest entry) "
                                          "as JSON on stdout; progress and failures go to stderr."),
             efficiency: bool = typer.Option(False, "--efficiency", help="Then time the full step of the generated vehicles here and "
                                             "report simulated s per worker CPU s over it (1: nothing but stepping).")) -> None:
    """Simulate runs into hive-partitioned Parquet files plus _manifest.json and a data card _DATACARD.md; a rerun finishes what is missing."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from datagen.generate import GenerateError
    from datagen.generate import generate as run_generation
    from datagen.schema import DatasetError

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    bar = Progress(*columns, console=Console(stderr=True) if as_json else console)
    task = bar.add_task("runs", total=None)

    def update(done: int, total: int, entry: dict, skipped: bool) -> None:
        bar.start()  # on the first finished run: bad input fails before any bar is drawn
        if "error" in entry:
            bar.console.print(f"failed: {entry['error']}", markup=False, highlight=False)
        bar.update(task, completed=done, total=total,
                   description=f"{'skip' if skipped else 'FAIL' if 'error' in entry else 'done'} {entry['run_id']}")

    def waiting(message: str) -> None:
        typer.echo(message, err=True)

    if components is not None and variation == "none":
        fail("--components: only with a --variation level other than none (none is the ideal plant)")
    subset = None if components in (None, COMPONENT_NAMES.everything) else tuple(components.split(","))
    try:
        chosen = _selected_vehicles(group, scenario, vehicles, seeds, out, duration, variation, subset) if efficiency else {}
        before = _step_rates(chosen)
        result = run_generation(group, scenario, vehicles, seeds, out, workers, executor, ray_address, duration, progress=update,
                                on_wait=waiting, variation=variation, components=subset)
    except (GenerateError, DatasetError) as exc:
        if bar.live.is_started:
            bar.stop()
        fail(str(exc))
        raise
    if bar.live.is_started:
        bar.stop()
    speed = _efficiency(result, chosen, before) if efficiency else {}
    if as_json:
        typer.echo(result.summary(), err=True)
        typer.echo(json.dumps({"root": str(result.root), "runs": result.runs, "generated": result.generated, "skipped": result.skipped,
                               "simulated_s": result.simulated_s, "wall_s": result.wall_s, "sim_s_per_wall_s": result.sim_s_per_wall_s,
                               "run_cpu_s": result.run_cpu_s, "sim_s_per_run_cpu_s": result.sim_s_per_run_cpu_s, **speed,
                               "entries": list(result.entries)}, indent=2, default=str))
        return
    typer.echo(result.summary())
    if speed and not speed["full_steps_per_cpu_s"]:
        typer.echo("generation efficiency: no run generated (every run was up to date)")
    elif speed:
        rates = ", ".join(f"{v} {r:,.0f}" for v, r in speed["full_steps_per_cpu_s"].items())
        low, high = speed["efficiency_range"]
        typer.echo(f"generation efficiency {speed['efficiency']:.2f} ({low:.2f}-{high:.2f} over the rate before or after alone; "
                   f"full step, steps per CPU s: {rates})")


def _selected_vehicles(group: str, scenario: str | None, vehicles: str, seeds: int, out: Path, duration: float | None,
                       variation: str, components: tuple[str, ...] | None) -> dict[str, Vehicle | str]:
    """``--efficiency``: the selection's vehicles by name, loaded (checked as the generation checks them)."""
    from datagen.generate import plan

    return {t.vehicle: t.loaded or t.vehicle for t in plan(group, scenario, vehicles, seeds, out, duration, variation=variation,
                                                           components=components)}


def _step_rates(vehicles: dict[str, Vehicle | str]) -> dict[str, float]:
    """:func:`datagen.generate.step_rates` keyed by the selection's names (a file's vehicle may name itself otherwise)."""
    from datagen.generate import step_rates

    return {name: next(iter(step_rates([vehicle]).values())) for name, vehicle in vehicles.items()}


def _efficiency(result: GenerateResult, chosen: dict[str, Vehicle | str], before: dict[str, float]) -> dict[str, Any]:
    """``--efficiency``: :func:`datagen.generate.efficiency_between` the full-step rates measured before the generation
    and now, of the vehicles it generated."""
    from datagen.generate import efficiency_between

    generated = [v for v, _ in result.simulated_s_by_vehicle]
    after = _step_rates({v: chosen[v] for v in generated})
    speed = efficiency_between(result, {v: before[v] for v in generated}, after)
    none = lambda x: None if math.isnan(x) else x  # noqa: E731  (JSON has no NaN)
    return {**speed, "efficiency": none(speed["efficiency"]), "efficiency_range": [none(x) for x in speed["efficiency_range"]]}


@app.command()
def record(scenario: str = typer.Option(..., "--scenario", help="Scenario name (see `suspension-sim scenarios`)."),
           vehicle: str = typer.Option(..., "--vehicle", help=f"{VEHICLE_HELP}."),
           seed: int = typer.Option(0, "--seed", help="Run seed."),
           duration: float = typer.Option(None, "--duration", help="Override the run's duration (s)."),
           variation: str = option("production", "--variation", names=VARIATION, help=VARIATION_HELP),
           out: str = typer.Option(..., "--out", help="Rerun recording to write (.rrd).")) -> None:
    """Simulate one run and write a Rerun recording: the car in 3D on its road, tire forces, loads, sensors."""
    from pathlib import Path

    from datagen.record import RecordingUnsupported, check_recording_support, record_run
    from scenarios.runner import simulate
    from suspension_sim.fileio import FileSafetyError, writable_dir
    from suspension_sim.simulator import DivergedRunError
    from suspension_sim.variation import instance_for_run

    try:
        check_recording_support()  # before the simulation: an unusable rerun-sdk fails in a second
    except RecordingUnsupported as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    (v,) = _vehicles(vehicle)
    try:
        writable_dir(Path(out).parent, "out")  # before the simulation
        instance = instance_for_run(v, variation, scenario, seed)
        run = simulate(instance.vehicle, scenario, seed, duration_s=duration)
    except (ValueError, FileSafetyError, DivergedRunError) as exc:
        fail(str(exc))
        raise
    typer.echo(f"wrote {record_run(out, run, vehicle=v, instance=instance)}")


def _tire(ref: str) -> tuple:
    from suspension_sim.tirfile import TireFileError, read_tire_report

    try:
        params, report = read_tire_report(ref)
    except TireFileError as exc:
        fail(str(exc))
        raise
    for line in report.lines():
        typer.echo(f"note: {line}", err=True)
    return params, report


@tire_app.command("show")
def tire_show(tire: str = typer.Argument(..., help="Tire name (suspension_sim/models/tires) or a .toml or .tir file."),
              as_json: bool = typer.Option(False, "--json", help="One JSON object: coefficients and reference forces.")) -> None:
    """The tire's coefficients and its forces at FNOMIN: Fx, Fy, Mz at a few slips, peaks and slip stiffnesses.

    Signs are ours (ISO 8855): +alpha gives +Fy and an aligning (negative) Mz; the coefficients are
    listed as in a .tir file, whose slip angle has the opposite sign (pky1 < 0)."""
    import dataclasses

    from suspension_sim.tire import reference_forces

    params, report = _tire(tire)
    coefficients = {k: v for k, v in dataclasses.asdict(params).items() if k != "name"}
    ref = reference_forces(params)
    if as_json:
        typer.echo(json.dumps({"name": params.name, "source": report.source, "coefficients": coefficients,
                               "reference": ref, "notes": report.lines()}, indent=2))
        return
    table = Table("coefficient", "value", "coefficient", "value", "coefficient", "value", title=f"{params.name} ({report.source})")
    items = [(k, f"{v:.6g}") for k, v in coefficients.items()]
    rows = -(-len(items) // 3)
    for i in range(rows):
        cells = [c for j in range(3) if i + j * rows < len(items) for c in items[i + j * rows]]
        table.add_row(*cells, *[""] * (6 - len(cells)))
    console.print(table)
    forces = Table("at Fz = " + f"{ref['fz_N']:g} N", "value", title="reference forces (pure slip, no camber, mu 1)")
    for k, v in ref["fx_N"].items():
        forces.add_row(f"Fx at kappa {k}", f"{v:.1f} N")
    for k, v in ref["fy_N"].items():
        forces.add_row(f"Fy at alpha {k} deg", f"{v:.1f} N")
    for k, v in ref["mz_Nm"].items():
        forces.add_row(f"Mz at alpha {k} deg", f"{v:.2f} N m")
    forces.add_row("Fx peak (driving / braking)", f"{ref['fx_peak_drive_N']:.1f} N at kappa {ref['kappa_at_fx_peak_drive']:.3f} / "
                   f"{ref['fx_peak_brake_N']:.1f} N at kappa {ref['kappa_at_fx_peak_brake']:.3f}")
    forces.add_row("Fy peak", f"{ref['fy_peak_N']:.1f} N at alpha {ref['alpha_at_fy_peak_deg']:.2f} deg")
    forces.add_row("Mz peak", f"{ref['mz_peak_Nm']:.2f} N m at alpha {ref['alpha_at_mz_peak_deg']:.2f} deg")
    forces.add_row("Kx = dFx/dkappa", f"{ref['kx_N_per_unit_slip']:.4g} N")
    forces.add_row("Ky = dFy/dalpha", f"{ref['ky_N_per_rad']:.4g} N/rad")
    forces.add_row("dMz/dalpha", f"{ref['mz_stiffness_Nm_per_rad']:.4g} N m/rad")
    console.print(forces)


@tire_app.command("convert")
def tire_convert(source: str = typer.Argument(..., metavar="IN", help="Tire name, or a .toml or .tir file."),
                 target: str = typer.Argument(..., metavar="OUT", help="File to write: .toml (ours) or .tir (MF 5.2, PAC2002).")) -> None:
    """Convert a tire between our TOML and a TNO/ADAMS .tir property file (MF 5.2; MF 6.1 read where the 5.2 subset applies).

    The MF coefficients are copied unchanged (both keep the .tir slip-angle sign); units, scaling factors,
    relaxation lengths and rolling resistance are converted (suspension_sim.tirfile). Keys without an
    equivalent are listed in one line."""
    from pathlib import Path

    from suspension_sim.fileio import FileSafetyError, atomic_write_text
    from suspension_sim.tirfile import name_from_stem, tir_text, toml_text, with_name

    out = Path(target)
    if out.suffix.lower() not in (".toml", ".tir"):
        fail(f"OUT: {out}: must end in .toml or .tir")
    params, _ = _tire(source)
    if out.suffix.lower() == ".tir":
        text = tir_text(params)
    else:
        text = toml_text(with_name(params, name_from_stem(out.stem)), origin=f"the tire '{params.name}'")
    try:
        atomic_write_text(out, text)
    except (OSError, FileSafetyError) as exc:
        fail(f"OUT: {out}: cannot write: {getattr(exc, 'strerror', None) or exc}")
    typer.echo(f"wrote {out}")


if __name__ == "__main__":
    app()
