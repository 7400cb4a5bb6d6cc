"""Tests for the scenario registry, course geometry, the runner and the realism of full runs.

Registry-driven: every manoeuvre runs shortened for a vehicle it is meant for; the realism
checks pick vehicles from the family by their properties (narrowest, longest, ...). The measured
numbers are printed (``pytest -k realism -s``).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.signal import butter, filtfilt

from scenarios.courses import (
    SKIDPAD_RADIUS_M,
    Gate,
    RoadPath,
    Straight,
    asymmetric_ellipse,
    body_corners_xy,
    gate_violation_m,
    iso3888_2_gates,
    iso3888_2_path,
    path_clearance_m,
    skidpad_figure8,
)
from scenarios.driver import understeer_gradient_rad_per_m_per_s2
from scenarios.emergency import steering_angle_at_lateral_acceleration
from scenarios.registry import Scenario, check_road_class, get, groups, names, register, road_seed
from scenarios.runner import simulate
from suspension_sim.rawrun import RawRun
from suspension_sim.simulator import T_CY, T_FZ, TIRE_COLUMNS
from suspension_sim.vehicle import GRAVITY_M_PER_S2, load_vehicle, vehicle_names

G = GRAVITY_M_PER_S2
FAMILY = [load_vehicle(n) for n in vehicle_names()]
ROAD = [v for v in FAMILY if get("urban").meant_for(v)]
FS = [v for v in FAMILY if get("skidpad_figure8").meant_for(v)]


def yaw_of(raw: RawRun) -> np.ndarray:
    w, x, y, z = raw.chassis_quat.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def lateral_acceleration(raw: RawRun, cutoff_hz: float = 5.0) -> np.ndarray:
    """Horizontal acceleration across the heading (m/s^2), from the chassis velocity, low-passed."""
    dt = raw.time_s[1] - raw.time_s[0]
    b, a = butter(2, cutoff_hz * 2.0 * dt)
    acc = filtfilt(b, a, np.gradient(raw.chassis_vel, dt, axis=0), axis=0)
    yaw = yaw_of(raw)
    return -np.sin(yaw) * acc[:, 0] + np.cos(yaw) * acc[:, 1]


def pick(vehicles, *keys) -> list:
    """One vehicle per key (the one with the lowest key value), without repeats."""
    out = []
    for key in keys:
        out.append(min((v for v in vehicles if v not in out), key=key))
    return out


def report(name: str, raw: RawRun, **numbers: float) -> None:
    values = " ".join(f"{k}={v:.3f}" for k, v in numbers.items())
    print(f"\nREALISM {name} {raw.vehicle_name} seed={raw.seed}: {values}")


# --- registry ---------------------------------------------------------------------------------


def test_registry_groups_and_names():
    assert groups() == ("normal", "emergency", "fs")
    assert set(names("normal")) == {"urban", "rural", "highway", "hilly", "rough_road"}
    assert set(names("emergency")) == {"double_lane_change", "distracted_driving", "emergency_braking", "fishhook",
                                       "sine_with_dwell"}
    assert set(names("fs")) == {"skidpad_figure8", "fs_ellipse"}
    assert names() == sorted(names("normal") + names("emergency") + names("fs"))
    for n in names():
        sc = get(n)
        assert sc.name == n and sc.group in groups()
        assert sc.vehicle_names(), f"{n} is meant for no vehicle of the family"
        json.dumps(sc.to_dict())


def test_registry_errors_name_the_valid_values():
    with pytest.raises(ValueError, match=r"unknown scenario 'moose'; valid: .*double_lane_change"):
        get("moose")
    with pytest.raises(ValueError, match=r"unknown group 'offroad'; valid: normal, emergency, fs"):
        names("offroad")
    with pytest.raises(ValueError, match="already registered"):
        register(get("urban"))
    base = dict(name="x", description="", vehicles="road", duration_s=1.0, speed_band_m_per_s=(1.0, 2.0),
                road_class=None, mu=1.0, build=get("urban").build)
    with pytest.raises(ValueError, match=r"group: must be one of normal, emergency, fs"):
        Scenario(group="sport", **base)
    with pytest.raises(ValueError, match=r"vehicles: must be one of road, fs"):
        Scenario(group="normal", **{**base, "vehicles": "trucks"})
    with pytest.raises(ValueError, match="seed"):
        get("urban").realise(ROAD[0], -1)
    with pytest.raises(ValueError, match="meant for"):
        get("skidpad_figure8").realise(ROAD[0], 0)
    with pytest.raises(ValueError, match="sensor_names: unknown nope"):
        simulate(ROAD[0], "urban", 0, duration_s=0.02, sensor_names=["nope"])


def test_emergency_road_classes_are_drawn_per_seed_from_their_distribution():
    """Every emergency manoeuvre draws a class per road seed: frequencies match, same seed same class for every vehicle."""
    seeds = np.arange(4000)
    for name in names("emergency"):
        dist = get(name).road_class
        assert isinstance(dist, tuple) and len(dist) >= 2, name
        drawn = [get(name).road_class_of(int(s)) for s in seeds]
        for cls, p in dist:
            assert abs(drawn.count(cls) / len(seeds) - p) < 4.0 * math.sqrt(p * (1 - p) / len(seeds)) + 1e-3, (name, cls)
    shoulder = dict(get("distracted_driving").road_class)
    assert shoulder.get("C", 0) + shoulder.get("D", 0) >= 0.5  # the lane departure is onto a rough shoulder
    sc = get("distracted_driving")
    roads = {(v.name, s): sc.realise(v, s).road for v in ROAD[:2] for s in range(6)}
    assert len({roads[ROAD[0].name, s].iso_class for s in range(6)}) > 1
    for s in range(6):
        assert roads[ROAD[0].name, s] == roads[ROAD[1].name, s]
    for bad in ((("A", 0.5), ("B", 0.4)), (("A", 0.5), ("A", 0.5)), "Z", (("Q", 1.0),)):
        with pytest.raises(ValueError, match=r"^road_class: "):
            check_road_class(bad)


def test_vehicle_sets_split_the_family():
    assert {v.name for v in ROAD} | {v.name for v in FS} == set(vehicle_names())
    assert not {v.name for v in ROAD} & {v.name for v in FS}
    assert "fs_car" in {v.name for v in FS}


# --- course geometry --------------------------------------------------------------------------


def test_path_query_sign_window_and_extension():
    path = RoadPath.from_segments([Straight(50.0)])
    e, h, s = path.lateral_error_and_heading(10.0, 0.7)
    assert (e, h, s) == pytest.approx((0.7, 0.0, 10.0))
    assert path.lateral_error_and_heading(60.0, -0.2) == pytest.approx((-0.2, 0.0, 60.0))
    x, y, h, k = path.sample(70.0)
    assert (float(x), float(y), float(k)) == pytest.approx((70.0, 0.0, 0.0))
    fig8, _ = skidpad_figure8()
    # The crossing point is passed five times: the hint picks the branch.
    s_third = 15.0 + 2 * 2 * math.pi * SKIDPAD_RADIUS_M
    assert fig8.lateral_error_and_heading(0.0, 0.1, s_hint_m=s_third - 1.0)[2] == pytest.approx(s_third, abs=0.05)


def test_skidpad_geometry():
    path, laps = skidpad_figure8()
    assert SKIDPAD_RADIUS_M == pytest.approx(15.25 / 2 + 1.5)
    assert 2 * SKIDPAD_RADIUS_M == pytest.approx(18.25)  # centre lines touch at the crossing
    lap = 2 * math.pi * SKIDPAD_RADIUS_M
    assert [laps[k][1] - laps[k][0] for k in ("right_1", "right_2", "left_1", "left_2")] == pytest.approx([lap] * 4)
    for side, centre in (("right", -SKIDPAD_RADIUS_M), ("left", SKIDPAD_RADIUS_M)):
        on = (path.s_m > laps[f"{side}_1"][0]) & (path.s_m < laps[f"{side}_2"][1])
        assert np.hypot(path.x_m[on], path.y_m[on] - centre) == pytest.approx(SKIDPAD_RADIUS_M, abs=1e-6)
    right = (path.s_m > laps["right_1"][0] + 1) & (path.s_m < laps["right_2"][1] - 1)
    assert np.all(path.curvature_per_m[right] < 0)  # clockwise first
    assert path.heading_rad[-1] == pytest.approx(0.0, abs=1e-9)


def test_asymmetric_ellipse_closes():
    path, spans = asymmetric_ellipse(laps=1)
    assert (path.x_m[-1], path.y_m[-1]) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert path.heading_rad[-1] == pytest.approx(2 * math.pi)
    k = path.curvature_per_m
    fast = (path.s_m > spans["fast_corner"][0] + 1) & (path.s_m < spans["fast_corner"][1] - 1)
    slow = (path.s_m > spans["slow_corner"][0] + 1) & (path.s_m < spans["slow_corner"][1] - 1)
    assert k[slow].min() > 2 * k[fast].max()
    slalom = (path.s_m > spans["slalom"][0]) & (path.s_m < spans["slalom"][1])
    assert (k[slalom] > 0).any() and (k[slalom] < 0).any()


def test_iso3888_2_lanes_and_planned_path():
    w = 1.8
    g1, g3, g5 = iso3888_2_gates(w)
    assert (g1.x_end_m - g1.x_start_m, g3.x_start_m - g1.x_end_m, g3.x_end_m - g3.x_start_m,
            g5.x_start_m - g3.x_end_m, g5.x_end_m - g5.x_start_m) == pytest.approx((12.0, 13.5, 11.0, 12.5, 12.0))
    assert g1.y_left_m - g1.y_right_m == pytest.approx(1.1 * w + 0.25)
    assert g3.y_left_m - g3.y_right_m == pytest.approx(w + 1.0)
    assert g5.y_left_m - g5.y_right_m == pytest.approx(3.0)
    assert g3.y_right_m - g1.y_left_m == pytest.approx(1.0)
    assert g5.y_right_m == pytest.approx(g1.y_right_m)
    right = iso3888_2_gates(w, left=False)
    assert right[1].y_left_m == pytest.approx(-g3.y_right_m)
    assert gate_violation_m((Gate(0.0, 1.0, -1.0, 1.0),), np.array([0.5, 2.0]), np.array([1.25, 5.0])) == pytest.approx(0.25)


@pytest.mark.parametrize("vehicle", ROAD, ids=lambda v: v.name)
def test_lane_change_path_clears_the_cones_for_every_road_car(vehicle):
    ch = vehicle.chassis
    a, b = ch.cg_behind_front_axle_m, ch.wheelbase_m - ch.cg_behind_front_axle_m
    gates = iso3888_2_gates(ch.body_width_m)
    path = iso3888_2_path(gates, a, b, ch.body_width_m, margin_m=0.1)
    assert path_clearance_m(path, gates, a, b, ch.body_width_m) >= 0.09
    assert np.abs(path.curvature_per_m).max() < 0.05


@pytest.mark.parametrize("vehicle", ROAD, ids=lambda v: v.name)
def test_steering_angle_at_0p3g_is_plausible(vehicle):
    angle = steering_angle_at_lateral_acceleration(vehicle)
    kinematic = vehicle.steering.ratio * vehicle.chassis.wheelbase_m * 0.3 * G / (80 / 3.6) ** 2
    assert math.radians(5.0) < angle < math.radians(60.0)
    if understeer_gradient_rad_per_m_per_s2(vehicle) > 0:
        assert angle > kinematic


# --- shortened runs ---------------------------------------------------------------------------


def check_run(raw: RawRun, rows: int) -> None:
    assert sum(raw.warnings.values()) == 0, raw.warnings
    assert not raw.rolled_over
    n = raw.time_s.size
    assert n == rows
    assert raw.sensordata.shape[0] == n and raw.tires.shape == (n, 4, len(TIRE_COLUMNS))
    assert raw.controls.shape == (n, 3) and raw.qpos.shape[0] == n and raw.qpos.dtype == np.float32
    for a in (raw.sensordata, raw.tires, raw.controls, raw.chassis_pos, raw.chassis_quat, raw.chassis_vel, raw.qpos):
        assert np.isfinite(a).all()
    assert sum(sl.stop - sl.start for sl in raw.sensor_slices.values()) == raw.sensordata.shape[1]
    assert np.all(raw.tires[:, :, T_FZ] >= 0.0)
    assert np.all(raw.static_fz_N > 0.0)
    assert raw.chassis_quat[:, 0] == pytest.approx(raw.qpos[:, 3], abs=1e-6)
    json.dumps(raw.params)


SHORT = [(n, (FS if get(n).vehicles == "fs" else ROAD)[i % len(FS if get(n).vehicles == "fs" else ROAD)])
         for i, n in enumerate(names())]


@pytest.mark.parametrize("scenario,vehicle", SHORT, ids=[f"{n}-{v.name}" for n, v in SHORT])
def test_every_manoeuvre_runs_shortened(scenario, vehicle):
    raw = simulate(vehicle, scenario, seed=3, duration_s=2.5)
    check_run(raw, 2500)
    assert raw.scenario_name == scenario and raw.group == get(scenario).group and raw.vehicle_name == vehicle.name
    speed = np.linalg.norm(raw.chassis_vel[:, :2], axis=1)
    assert speed.min() > 0.5 * min(get(scenario).speed_band_m_per_s[0], speed[0])


@pytest.mark.parametrize("vehicle", ROAD, ids=lambda v: v.name)
@pytest.mark.parametrize("scenario", ["double_lane_change", "distracted_driving"])
def test_vehicle_dependent_manoeuvres_run_for_every_road_car(scenario, vehicle):
    check_run(simulate(vehicle, scenario, seed=1, duration_s=2.0), 2000)


def test_same_seed_same_run_other_seed_differs():
    v = ROAD[0]
    a, b = simulate(v, "urban", 7, duration_s=1.5), simulate(v, "urban", 7, duration_s=1.5)
    c = simulate(v, "urban", 8, duration_s=1.5)
    for name in ("time_s", "sensordata", "tires", "controls", "chassis_pos", "chassis_quat", "chassis_vel", "qpos",
                 "static_fz_N"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.params == b.params and a.road_spec == b.road_spec
    assert a.params != c.params and a.road_spec.seed != c.road_spec.seed
    assert not np.array_equal(a.tires, c.tires)


def test_sensor_selection():
    v = ROAD[0]
    raw = simulate(v, "highway", 0, duration_s=0.1, sensor_names=["imu_acc", "fl_wheel_speed"])
    assert raw.sensordata.shape == (100, 4)
    assert raw.sensor_slices == {"imu_acc": slice(0, 3), "fl_wheel_speed": slice(3, 4)}
    assert raw.sensor("fl_wheel_speed")[0, 0] > 0.0


# --- realism on full runs ---------------------------------------------------------------------

DLC_CARS = pick(ROAD, lambda v: v.chassis.body_width_m, lambda v: -v.chassis.wheelbase_m,
                lambda v: understeer_gradient_rad_per_m_per_s2(v))
BRAKING_CARS = pick(ROAD, lambda v: v.total_mass_kg, lambda v: -v.total_mass_kg)
DISTRACTED_CARS = pick(ROAD, lambda v: v.chassis.cg_height_m, lambda v: -v.chassis.cg_height_m)


@pytest.mark.parametrize("vehicle", DLC_CARS, ids=lambda v: v.name)
def test_realism_double_lane_change(vehicle):
    raw = simulate(vehicle, "double_lane_change", seed=0)
    assert not raw.rolled_over and sum(raw.warnings.values()) == 0
    peak = np.abs(lateral_acceleration(raw)).max() / G
    ch = vehicle.chassis
    gates = tuple(Gate(**g) for g in raw.params["gates"])
    corners = body_corners_xy(raw.chassis_pos[:, 0], raw.chassis_pos[:, 1], yaw_of(raw), ch.cg_behind_front_axle_m,
                              ch.wheelbase_m - ch.cg_behind_front_axle_m, ch.body_width_m)
    violation = max(gate_violation_m(gates, x, y) for x, y in corners)
    report("double_lane_change", raw, entry_kmh=raw.params["entry_speed_m_per_s"] * 3.6, peak_ay_g=peak,
           cone_clearance_m=-violation)
    assert 0.5 <= peak <= 0.9
    assert violation <= 0.0


@pytest.mark.parametrize("vehicle", BRAKING_CARS, ids=lambda v: v.name)
def test_realism_emergency_braking(vehicle):
    sc = get("emergency_braking")  # the >= 7 m/s^2 below is for a smooth road: the first seed with a class A one
    seed = next(s for s in range(100) if sc.road_class_of(road_seed(np.random.default_rng(s))) == "A")
    raw = simulate(vehicle, sc.name, seed=seed)
    assert not raw.rolled_over and sum(raw.warnings.values()) == 0
    speed = np.linalg.norm(raw.chassis_vel[:, :2], axis=1)
    i0 = round(raw.params["brake_at_s"] / (raw.time_s[1] - raw.time_s[0]))
    stop = i0 + int(np.argmax(speed[i0:] < 0.1))
    assert stop > i0, "the car did not stop"
    mean_decel = (speed[i0] - speed[stop]) / (raw.time_s[stop] - raw.time_s[i0])
    report("emergency_braking", raw, v0_kmh=speed[i0] * 3.6, mean_decel_m_per_s2=mean_decel,
           stop_distance_m=float(np.linalg.norm(raw.chassis_pos[stop, :2] - raw.chassis_pos[i0, :2])))
    assert mean_decel >= 7.0
    assert abs(raw.chassis_pos[stop, 1]) < 0.5  # stays in lane


@pytest.mark.parametrize("vehicle", DISTRACTED_CARS, ids=lambda v: v.name)
def test_realism_distracted_driving(vehicle):
    raw = simulate(vehicle, "distracted_driving", seed=0)
    assert not raw.rolled_over and sum(raw.warnings.values()) == 0
    p = raw.params
    paved = (raw.tires[:, :, T_CY] > p["lane_edge_y_m"] + p["edge_ramp_m"]).all(axis=1)
    after = raw.time_s > p["distract_at_s"]
    went_off = (raw.tires[:, :, T_CY] < p["lane_edge_y_m"]).any(axis=1).any()
    fraction = raw.tires[:, :, T_FZ] / raw.static_fz_N
    lowest = fraction[paved & after].min()
    report("distracted_driving", raw, min_wheel_load_on_road=lowest, peak_ay_g=np.abs(lateral_acceleration(raw)).max() / G,
           final_lateral_offset_m=raw.chassis_pos[-1, 1])
    assert went_off
    assert lowest < 0.15
    assert abs(raw.chassis_pos[-1, 1]) < 0.5  # recovered into its lane


@pytest.mark.parametrize("vehicle", FS[:1], ids=lambda v: v.name)
def test_realism_skidpad(vehicle):
    raw = simulate(vehicle, "skidpad_figure8", seed=0)
    assert not raw.rolled_over and sum(raw.warnings.values()) == 0
    ay = np.abs(lateral_acceleration(raw)) / G
    x, y = raw.chassis_pos[:, 0], raw.chassis_pos[:, 1]
    radius = raw.params["radius_m"]
    for side, centre in (("right", -radius), ("left", radius)):
        # The second (timed) lap on each circle, away from the crossing point.
        on = (np.abs(np.hypot(x, y - centre) - radius) < 1.5) & (np.sign(centre) * y > 3.0)
        idx = np.flatnonzero(on)
        steady = ay[idx[idx.size // 2:]]
        report("skidpad_figure8", raw, **{f"{side}_mean_ay_g": steady.mean(), f"{side}_p5_ay_g": np.percentile(steady, 5),
                                          f"{side}_p95_ay_g": np.percentile(steady, 95)})
        assert 1.2 <= steady.mean() <= 1.7
        assert 1.1 <= np.percentile(steady, 5) and np.percentile(steady, 95) <= 1.8


def test_a_process_compiles_and_settles_each_vehicle_once_and_builds_each_road_once():
    """The per-process caches (:func:`scenarios.runner.cache_info`): a second run of a vehicle reuses its compiled
    model and static loads, a second vehicle on the same seed reuses the road; keyed by content."""
    import dataclasses

    from scenarios import runner

    runner.compiled_vehicle.cache_clear()
    runner._road.cache_clear()
    compact = load_vehicle("compact")
    simulate(compact, "highway", 0, duration_s=0.05)
    assert runner.cache_info()["vehicles"] == {"hits": 0, "misses": 1, "size": 1}
    simulate(compact, "highway", 1, duration_s=0.05)
    simulate(load_vehicle("compact"), "highway", 0, duration_s=0.05)  # equal content, another object
    info = runner.cache_info()
    assert info["vehicles"] == {"hits": 2, "misses": 1, "size": 1}
    assert info["roads"]["misses"] == 2 and info["roads"]["hits"] == 1
    heavier = dataclasses.replace(compact, chassis=dataclasses.replace(compact.chassis, sprung_mass_kg=compact.chassis.sprung_mass_kg + 50.0))
    simulate(heavier, "highway", 0, duration_s=0.05)  # another content: compiled and settled anew
    assert runner.cache_info()["vehicles"]["misses"] == 2


def test_an_open_loop_run_compiles_its_vehicle_once_for_its_calibration_drive_its_settle_and_its_drive():
    """The fishhook's slowly increasing steer (:func:`scenarios.emergency.steering_angle_at_lateral_acceleration`),
    the settle and the drive all copy one compiled model (:func:`suspension_sim.simulator.schema_model`)."""
    from scenarios import runner
    from scenarios.emergency import steering_angle_at_lateral_acceleration
    from suspension_sim.simulator import schema_model

    for cache in (schema_model, runner.compiled_vehicle, steering_angle_at_lateral_acceleration):
        cache.cache_clear()
    car = load_vehicle("compact")
    raw = simulate(car, "fishhook", 0, duration_s=0.05)
    assert runner.cache_info()["models"]["misses"] == 1 and runner.cache_info()["models"]["hits"] >= 1
    assert raw.params["steering_wheel_angle_at_0p3g_rad"] > 0.0
