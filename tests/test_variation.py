"""As-built vehicle instances: reproducible draws, payload statics against lever arms, the nominal path unchanged,
gross-weight limits, the load-cell model, truth kept from estimators, bad levels."""

from __future__ import annotations

import ast
import copy
import dataclasses
import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from benchmark.cli import app as bench_app
from benchmark.data import FRAME_COLUMNS
from datagen.cli import app as sim_app
from datagen.dataset import METADATA_KEY, build_table, run_metadata, vehicle_params, write_run
from datagen.generate import GenerateError, plan, run_task
from datagen.sensors import SensorConfig, sample
from scenarios.runner import run_flags, simulate, static_wheel_loads_N
from suspension_sim.elasto import is_rigid
from suspension_sim.mjcf import build_vehicle_xml
from suspension_sim.simulator import T_COIL, T_CY, T_DRIVE, T_FY, T_FZ, Controls, Simulator
from suspension_sim.validate import static_checks
from suspension_sim.variation import (
    COMPONENTS,
    LEVELS,
    VariationError,
    draw_instance,
    ideal_plant,
    instance_for_run,
    instance_rng,
    load_cell_reading_N,
    loaded_vehicle,
)
from suspension_sim.vehicle import GRAVITY_M_PER_S2, VehicleFileError, load_vehicle, vehicle_from_params

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "fishhook"
G = GRAVITY_M_PER_S2


def test_instance_is_reproducible_from_its_seed_and_differs_across_seeds(family) -> None:
    compact = family["compact"]
    a, b = (instance_for_run(compact, "production", SCENARIO, 3) for _ in range(2))
    assert a == b and a.vehicle != compact and a.truth
    json.dumps(a.truth)  # flat and JSON-able
    assert all(isinstance(v, (int, float, str)) for v in a.truth.values())
    other = instance_for_run(compact, "production", SCENARIO, 4)
    assert other.truth.keys() == a.truth.keys() and other.truth != a.truth
    assert instance_for_run(compact, "production", "double_lane_change", 3).truth != a.truth  # another run id
    worn = instance_for_run(compact, "worn", SCENARIO, 3)
    assert worn.truth["front_damper_force_scale"] < 0.9 <= a.truth["front_damper_force_scale"]
    # One component switched off leaves the others' draws as they were (the attribution study).
    alone = instance_for_run(compact, "production", SCENARIO, 3, components=["tolerances"])
    derived = {f"{axle}_spring_free_length_m" for axle in ("front", "rear")}  # from the base car's trim: rigid without elastokinematics
    assert {k: v for k, v in alone.truth.items() if k not in derived} == {k: v for k, v in a.truth.items() if k in alone.truth and k not in derived}
    assert "payload_kg" not in alone.truth and alone.truth.keys() >= derived
    assert alone.vehicle.chassis == compact.chassis and alone.vehicle.front.spring_rate_N_per_m == a.vehicle.front.spring_rate_N_per_m


def test_none_is_the_ideal_plant_and_production_switches_the_as_built_parts_on(family) -> None:
    """``none``: rigid linkage on the rigid trim, no ABS/ESC, drive on the wheel motors; production and worn: the TOML's
    compliance (bushing rates scaled by the drawn factor), ABS/ESC and half-shafts; one component alone switches only its part."""
    for v in family.values():
        inst = draw_instance(v, "none", instance_rng(v.name, SCENARIO, 0))
        assert inst.vehicle == ideal_plant(v) and inst.truth == {}
        ideal = inst.vehicle
        assert is_rigid(ideal) and not ideal.chassis_control.abs and not ideal.chassis_control.esc and not ideal.drivetrain.half_shafts
        assert v.drivetrain.half_shafts
        for axle in ("front", "rear"):
            c = v.axles[axle].compliance
            expected = v.axles[axle].spring_free_length_m if c is None else c.rigid_spring_free_length_m
            assert ideal.axles[axle].spring_free_length_m == expected
        for level in ("production", "worn"):
            built = instance_for_run(v, level, SCENARIO, 0)
            assert built.vehicle.chassis_control == v.chassis_control and built.vehicle.drivetrain.half_shafts
            for axle in ("front", "rear"):
                c, b = v.axles[axle].compliance, built.vehicle.axles[axle].compliance
                assert (c is None) == (b is None)
                if c is not None:
                    scale = built.truth[f"{axle}_bushing_rate_scale"]
                    assert b.bushing_radial_N_per_m == pytest.approx(scale * c.bushing_radial_N_per_m)
                    assert b.bushing_torsional_Nm_per_rad == pytest.approx(scale * c.bushing_torsional_Nm_per_rad)
                    assert b.top_mount_axial_N_per_m == c.top_mount_axial_N_per_m and b.drop_link_N_per_m == c.drop_link_N_per_m
                    assert (0.75 <= scale <= 0.85) if level == "worn" else (0.9 <= scale <= 1.1)
    car = family["city_car"]
    only = {name: instance_for_run(car, "production", SCENARIO, 0, components=[name]).vehicle for name in COMPONENTS[4:]}
    assert not is_rigid(only["elastokinematics"]) and only["elastokinematics"].chassis_control == ideal_plant(car).chassis_control
    assert only["driveline"] == dataclasses.replace(ideal_plant(car), drivetrain=car.drivetrain)
    assert only["chassis_control"] == dataclasses.replace(ideal_plant(car), chassis_control=car.chassis_control)
    with pytest.raises(VariationError, match="variation: got 'used'"):
        draw_instance(family["compact"], "used", np.random.default_rng(0))
    with pytest.raises(VariationError, match="components: unknown 'paint'"):
        draw_instance(family["compact"], "production", np.random.default_rng(0), components=["paint"])
    assert LEVELS == ("none", "production", "worn")
    assert COMPONENTS == ("load_state", "tolerances", "damper", "load_cell", "elastokinematics", "driveline", "chassis_control")


def test_fs_car_varies_driver_and_fuel_only(family) -> None:
    fs = family["fs_car"]
    for seed in range(5):
        t = instance_for_run(fs, "production", "skidpad_figure8", seed).truth
        assert t["occupant_count"] == 1 and t["luggage_kg"] == 0.0 and t["passengers_kg"] == 0.0
        assert 50.0 <= t["driver_kg"] <= 110.0 and 0.0 < t["fuel_kg"] <= fs.loading.fuel_capacity_kg


def test_draws_stay_within_gross_mass_and_over_gross_is_an_error(family) -> None:
    for v in family.values():
        for seed in range(20):
            t = instance_for_run(v, "production", SCENARIO, seed).truth
            assert t["total_mass_kg"] <= v.loading.gross_vehicle_mass_kg + 1e-6
    compact = family["compact"]
    with pytest.raises(VariationError, match="exceeds loading.gross_vehicle_mass_kg"):
        loaded_vehicle(compact, [110.0] * 5, luggage_kg=150.0, fuel_kg=compact.loading.fuel_capacity_kg)
    with pytest.raises(VariationError, match="occupants: 6 for 5 seats"):
        loaded_vehicle(compact, [60.0] * 6)
    params = compact.to_dict()
    params["loading"]["gross_vehicle_mass_kg"] = compact.total_mass_kg - 1.0
    with pytest.raises(VehicleFileError, match="bad.toml: loading.gross_vehicle_mass_kg: .* below the car's mass in running order"):
        vehicle_from_params(params, source="bad.toml")


def _settled_axles(vehicle) -> tuple[np.ndarray, float]:
    """Front/rear axle loads and the loads' moment about the centre line, from the settle the runner does."""
    model = mujoco.MjModel.from_xml_string(build_vehicle_xml(vehicle))
    fz = static_wheel_loads_N(vehicle, model)
    sim = Simulator(vehicle, None, copy.deepcopy(model))
    sim.settle(8.0)
    y = sim.tire_state[:, T_CY] - sim.data.qpos[1]  # contact points' lateral position
    return np.array([fz[0] + fz[1], fz[2] + fz[3]]), float(sim.tire_state[:, T_FZ] @ y)


def test_payload_moves_static_loads_by_its_lever_arms(family) -> None:
    """Two rear passengers, luggage and a full tank: each axle's load changes by m g (lever arm) / L (to 0.5 % of the
    laden axle load), the left-right moment by m g y."""
    v = family["compact"]
    ld, L = v.loading, v.chassis.wheelbase_m
    occupants, luggage, fuel = [75.0, 0.0, 90.0, 70.0], 60.0, ld.fuel_capacity_kg
    loaded, truth = loaded_vehicle(v, [occupants[0], 0.001, *occupants[2:]], luggage, fuel)
    points = [(90.0, ld.seat_positions_m[2]), (70.0, ld.seat_positions_m[3]), (luggage, ld.boot_position_m),
              (fuel - ld.nominal_fuel_kg, ld.fuel_tank_position_m), (0.001, ld.seat_positions_m[1])]
    d_rear = sum(m * G * -p[0] for m, p in points) / L
    d_total = sum(m for m, _ in points) * G
    expected = np.array([d_total - d_rear, d_rear])
    assert abs(truth["payload_kg"] * G - d_total) < 1e-6
    base, m0 = _settled_axles(v)
    laden, m1 = _settled_axles(loaded)
    np.testing.assert_allclose(laden, base + expected, rtol=0.005)  # the rest: the laden car pitches, its CG moves
    assert abs((laden - base).sum() - d_total) <= 1e-3 * d_total  # the payload's weight, all of it
    moment = sum(m * G * p[1] for m, p in points)
    assert abs((m1 - m0) - moment) <= 0.005 * laden.sum() * v.front.track_m / 2.0


def _table_without_metadata(path: Path):
    return pq.read_table(path).replace_schema_metadata(None)


def test_none_gives_the_nominal_runs_byte_identical_and_production_differs(tmp_path: Path, family) -> None:
    """``none`` through the generation equals the ideal plant's run with the variation machinery bypassed."""
    v = family["compact"]
    files = {}
    for level in ("none", "production"):
        (task,) = [t for t in plan("emergency", SCENARIO, "compact", 2, tmp_path / level, 1.0, variation=level) if t.seed == 1]
        entry = run_task(task)
        assert entry["variation"] == level and (entry["instance_truth"] == {}) == (level == "none")
        files[level] = task.path
        meta = json.loads(pq.read_schema(task.path).metadata[METADATA_KEY])
        assert meta["variation"] == level and meta["instance_truth"] == entry["instance_truth"]
        assert meta["vehicle_params"] == json.loads(json.dumps(vehicle_params(v)))  # the nominal car, whatever the level
    raw = simulate(ideal_plant(v), SCENARIO, 1, duration_s=1.0)
    sampled = sample(raw, v, SensorConfig(), plant=ideal_plant(v))
    keys = {"run_id": task.run_id, "vehicle": "compact", "scenario": SCENARIO, "group": "emergency", "seed": 1}
    bypass = build_table({**keys, **sampled.columns}, {**run_metadata(raw, v, sampled, SensorConfig()), **run_flags(raw)})
    write_run(tmp_path / "bypass.parquet", bypass)
    nominal = _table_without_metadata(files["none"])
    assert nominal.equals(_table_without_metadata(tmp_path / "bypass.parquet"))
    produced = _table_without_metadata(files["production"])
    assert not np.array_equal(produced["fl_fz_N"].to_numpy(), nominal["fl_fz_N"].to_numpy())


# Digests of the noise-free columns (truth and ``_clean`` twins) of sampled 1 s runs, computed on commit 82b19a6 (before
# issue 12's compliance, ABS/ESC and half-shafts) with ``simulate(load_vehicle(name), ...)`` -> ``sample``: (columns, sha256).
# At that commit the noisy columns matched too; they are left out because the per-run noise seeding changes separately.
PRE_ISSUE_12 = {
    ("city_car", "fishhook", 3): (101, "dbe4bcee601e69a300ec2dda596b1625de0531c56fd7cbcc0da789b97aafa5d2"),
    ("fs_car", "skidpad_figure8", 1): (101, "60d350383c63ece23f193aa72bbde4a72f936163c4e2442257138ac329132c69"),
}


def noise_free_digest(columns: dict[str, np.ndarray]) -> tuple[int, str]:
    """sha256 over the names and bytes of the columns without a ``_clean`` twin (truth) and of the twins, sorted by name."""
    noisy = {k.replace("_clean", "") for k in columns if "_clean" in k}
    digest = hashlib.sha256()
    keep = sorted(k for k in columns if k not in noisy)
    for k in keep:
        digest.update(k.encode())
        digest.update(np.ascontiguousarray(np.asarray(columns[k])).tobytes())
    return len(keep), digest.hexdigest()


@pytest.mark.parametrize("run", list(PRE_ISSUE_12))
def test_none_reproduces_the_datasets_from_before_issue_12(family, run) -> None:
    """``none`` through ``instance_for_run`` -> simulate -> sample (as ``datagen.generate`` does) gives the pre-issue-12 bytes."""
    name, scenario, seed = run
    v = family[name]
    inst = instance_for_run(v, "none", scenario, seed)
    raw = simulate(inst.vehicle, scenario, seed, duration_s=1.0)
    assert noise_free_digest(sample(raw, v, SensorConfig(), inst.truth, plant=inst.vehicle).columns) == PRE_ISSUE_12[run]


def test_load_cell_model_is_what_the_strut_force_channel_reads(family) -> None:
    v = family["compact"]
    inst = instance_for_run(v, "worn", SCENARIO, 2, components=["load_cell"])
    assert inst.vehicle == ideal_plant(v)
    raw = simulate(v, SCENARIO, 2, duration_s=1.0)
    plain, cell = sample(raw, v), sample(raw, v, instance_truth=inst.truth)
    t = plain.columns["time_s"]
    for i, c in enumerate(("fl", "fr", "rl", "rr")):
        clean = plain.columns[f"{c}_strut_force_clean_N"]
        np.testing.assert_array_equal(cell.columns[f"{c}_strut_force_clean_N"], clean)  # the clean twin stays physical
        step = round(1000.0 / plain.rate_hz)
        lateral = raw.tires[::step, i, T_FY]
        expected_error = load_cell_reading_N(clean, lateral, t, inst.truth, c) - clean
        error = cell.columns[f"{c}_strut_force_N"] - plain.columns[f"{c}_strut_force_N"]
        assert np.abs(expected_error).max() > 20.0  # a worn cell is off by tens of newtons
        # The channel's cross-talk sees the anti-alias-filtered tyre force, this the raw samples (up to 20 % of its peak);
        # 1 N for the 16-bit quantisation of the reading.
        atol = abs(inst.truth[f"{c}_load_cell_crosstalk"]) * 0.2 * np.abs(lateral).max() + 1.0
        np.testing.assert_allclose(error, expected_error, atol=atol)
    g, f0 = inst.truth["fl_load_cell_gain"], inst.truth["fl_load_cell_offset_N"]
    f = np.array([1000.0, 2000.0])
    np.testing.assert_allclose(load_cell_reading_N(f, np.zeros(2), np.zeros(2), inst.truth, "fl"), g * f + f0)
    assert load_cell_reading_N(f, f, np.zeros(2), {}, "fl") is f


def test_damper_gas_force_is_applied_and_keeps_ride_height(family) -> None:
    """The damper component shortens the spring by F_gas / k: with the gas force acting the car stands where it did."""
    v = family["midsize_sedan"]
    inst = instance_for_run(v, "production", SCENARIO, 0, components=["damper"])
    gas = inst.vehicle.front.damper.gas_force_N
    assert gas / v.front.spring_rate_N_per_m > 0.002  # would sag more than 2 mm if the gas force were lost
    coil = []
    for vehicle in (ideal_plant(v), inst.vehicle):
        sim = Simulator.from_schema(vehicle)
        sim.settle(3.0)
        coil.append((sim.tire_state[:, T_COIL].copy(), sim.data.qpos[2]))
    np.testing.assert_allclose(coil[1][0], coil[0][0], rtol=2e-3)  # spring + gas carry the same load
    assert abs(coil[1][1] - coil[0][1]) < 5e-4  # ride height within 0.5 mm


def test_validate_checks_an_instance(family) -> None:
    inst = instance_for_run(family["midsize_sedan"], "production", SCENARIO, 3)
    assert inst.vehicle.chassis.cg_left_of_centre_m != 0.0
    checks = {c.name: c for c in static_checks(inst.vehicle, in_memory=True)}
    assert "static_lateral_moment_error" in checks and all(c.passed for c in checks.values()), checks


def test_estimators_never_see_instance_truth(family) -> None:
    """Estimators read the nominal vehicle: no estimator module imports the variation module or reads the truth key,
    and no instance value is a column an estimator gets."""
    for path in sorted((ROOT / "estimators").rglob("*.py")):
        text = path.read_text()
        assert "instance_truth" not in text, path
        imported = {n.module for n in ast.walk(ast.parse(text)) if isinstance(n, ast.ImportFrom) and n.module}
        assert "suspension_sim.variation" not in imported, path
    truth = instance_for_run(family["compact"], "production", SCENARIO, 0).truth
    assert not set(truth) & set(FRAME_COLUMNS)


@pytest.mark.parametrize("args", [
    (sim_app, ["generate", "--group", "emergency", "--variation", "used"]),
    (sim_app, ["record", "--scenario", SCENARIO, "--vehicle", "compact", "--out", "x.rrd", "--variation", "used"]),
    (sim_app, ["validate", "compact", "--variation", "used"]),
    (sim_app, ["kc", "compact", "--out", "x", "--variation", "used"]),
    (bench_app, ["run", "--variation", "used"]),
])
def test_bad_variation_exits_2_with_one_line(args) -> None:
    app, argv = args
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "valid: none, production, worn" in lines[0], result.stderr


def test_family_files_fill_the_loading_table() -> None:
    for name in ("city_car", "fs_car", "light_van"):
        v = load_vehicle(name)
        ld = v.loading
        assert ld is not None and ld.nominal_fuel_kg <= ld.fuel_capacity_kg < 100.0 and v.total_mass_kg < ld.gross_vehicle_mass_kg


def test_a_vehicle_file_without_loading_needs_variation_none(tmp_path: Path) -> None:
    text = (ROOT / "suspension_sim" / "models" / "vehicles" / "compact.toml").read_text()
    start = text.index("[loading]")
    path = tmp_path / "compact.toml"
    path.write_text(text[:start] + text[text.index("\n[front]\n", start) + 1:])
    assert load_vehicle(str(path)).loading is None
    with pytest.raises(GenerateError, match=r"compact.toml: loading: missing table .* use --variation none"):
        plan("emergency", SCENARIO, str(path), 1, tmp_path / "out", 1.0, variation="production")
    assert len(plan("emergency", SCENARIO, str(path), 1, tmp_path / "out", 1.0, variation="none")) == 1


def test_the_level_keys_the_benchmark_dataset_cache() -> None:
    from benchmark.data import config_hash, describe
    from benchmark.presets import PRESETS, BenchScenario

    spec = PRESETS["smoke"].data_spec(BenchScenario("normal", "Normal", "normal", None, False))
    assert spec.variation == "production"
    none = dataclasses.replace(spec, variation="none")
    assert config_hash(none) != config_hash(spec) and "variation none" in describe(none)


def test_driveline_switch_moves_the_drive_reaction_from_the_upright_to_the_body(family) -> None:
    """Without half-shafts the drive torque is the wheel motor's (reaction on the upright); with them the motors stay at
    zero and the torque is applied to the wheel body (its reaction on the chassis)."""
    v = family["city_car"]
    torque = 0.5 * v.drivetrain.max_drive_torque_Nm
    for half_shafts in (False, True):
        car = dataclasses.replace(ideal_plant(v), drivetrain=dataclasses.replace(v.drivetrain, half_shafts=half_shafts))
        sim = Simulator.from_schema(car)
        sim.set_controls(Controls(0.0, torque, 0.0))
        sim.step(5)
        motors = [sim.model.actuator(f"{c}_drive").id for c in ("fl", "fr")]
        on_body = np.linalg.norm(sim.data.xfrc_applied[sim.chassis_id, 3:])  # at rest no aero moment: the drive reaction alone
        assert np.allclose(sim.tire_state[:2, T_DRIVE], torque / 2.0)
        if half_shafts:
            assert np.all(sim.data.ctrl[motors] == 0.0) and on_body == pytest.approx(torque, rel=1e-2)
        else:
            assert np.allclose(sim.data.ctrl[motors], torque / 2.0) and on_body < 1e-6 * torque
