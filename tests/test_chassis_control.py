"""ABS, ESC, the half-shaft drive reaction, the FMVSS 126 criteria and the run flags."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from datagen.cli import app
from scenarios.fmvss126 import fmvss126, sine_with_dwell_criteria
from scenarios.runner import ROLLOVER_TILT_RAD, run_flags, simulate
from suspension_sim.mjcf import CORNERS
from suspension_sim.road import RoadSpec
from suspension_sim.simulator import T_ABS, T_BRAKE, T_DRIVE, T_ESC, T_FZ, T_KAPPA, Controls, Simulator, _body_inertia_tensor
from suspension_sim.vehicle import VEHICLES_DIR, Vehicle, VehicleFileError, vehicle_from_dict


def _with(vehicle: Vehicle, **switches: bool) -> Vehicle:
    return dataclasses.replace(vehicle, chassis_control=dataclasses.replace(vehicle.chassis_control, **switches))


def _full_stop(vehicle: Vehicle, speed_m_per_s: float = 25.0, duration_s: float = 1.5) -> np.ndarray:
    """Per-step tire truth of a full-pedal straight stop on a flat dry road (steps, 4, columns)."""
    sim = Simulator(vehicle, RoadSpec(iso_class=None))
    sim.reset(speed_m_per_s=speed_m_per_s)
    sim.step(100)
    sim.set_controls(Controls(brake_torque_Nm=vehicle.brakes.max_torque_Nm))
    rows = []
    for _ in range(round(duration_s / sim.dt)):
        sim.step(1)
        rows.append(sim.tire_state.copy())
    return np.array(rows)


def test_abs_keeps_every_wheel_rolling_in_a_full_stop(family):
    with_abs = _full_stop(family["compact"])
    locked = _full_stop(_with(family["compact"], abs=False))
    assert locked[:, :, T_KAPPA].min(axis=0).max() < -0.9  # without ABS every wheel locks
    slip = with_abs[200:, :, T_KAPPA]  # after the first dump
    assert slip.min() > -0.35 and np.percentile(slip, 5, axis=0).min() > -0.25
    assert with_abs[:, :, T_ABS].mean() > 0.5 and locked[:, :, T_ABS].max() == 0.0
    demand = family["compact"].brakes.max_torque_Nm * family["compact"].brakes.front_bias / 2.0
    brake = with_abs[200:, 0, T_BRAKE]  # the modulator cycles below the driver's demand
    assert brake.max() <= demand + 1e-6 and brake.max() - brake.min() > 0.2 * demand


def test_esc_keeps_a_spinning_car_stable_in_sine_with_dwell(family):
    v = family["sports_coupe"]
    off, on = simulate(_with(v, esc=False), "sine_with_dwell", 0), simulate(v, "sine_with_dwell", 0)
    flags_off, flags_on = run_flags(off), run_flags(on)
    assert flags_off["spun"] and flags_off["esc_active_s"] == 0.0
    assert not flags_on["spun"] and flags_on["max_body_slip_rad"] < 0.3 * flags_off["max_body_slip_rad"]
    assert flags_on["esc_active_s"] > 0.2
    assert not fmvss126(off, v.total_mass_kg).passed and fmvss126(on, v.total_mass_kg).passed
    assert on.tires[on.time_s >= on.params["steer_at_s"] + 0.01, :, T_DRIVE].max() == 0.0  # coasting while the robot steers


def test_fs_car_has_no_abs_or_esc(family):
    v = family["fs_car"]
    assert not v.chassis_control.abs and not v.chassis_control.esc
    stop = _full_stop(v, 20.0, 1.0)
    assert stop[:, :, T_ABS].max() == 0.0 and stop[:, :, T_ESC].max() == 0.0
    assert stop[:, :, T_KAPPA].min(axis=0).max() < -0.9  # the driver must modulate: the wheels lock


def test_half_shaft_reaction_lands_on_the_chassis(family):
    v = family["sports_coupe"]  # rear-wheel drive
    sim = Simulator(v, RoadSpec(iso_class=None))
    sim.reset()
    sim.data.qpos[2] += 0.5  # clear of the road: no tire forces, the wheels spin freely
    mujoco.mj_forward(sim.model, sim.data)
    sim.hold_chassis(True)
    torque = 400.0
    sim.set_controls(Controls(drive_torque_Nm=torque))
    sim.step(1)
    d, m = sim.data, sim.model
    expected = np.zeros(3)
    for c in ("rl", "rr"):
        wheel = m.body(f"{c}_wheel").id
        axis = d.xmat[wheel].reshape(3, 3) @ m.jnt_axis[m.joint(f"{c}_wheel").id]
        np.testing.assert_allclose(d.xfrc_applied[wheel, 3:], 0.5 * torque * axis, atol=1e-9)
        expected -= 0.5 * torque * axis
        np.testing.assert_allclose(d.xfrc_applied[m.body(f"{c}_upright").id], 0.0)  # no drive reaction on the upright
    np.testing.assert_allclose(d.xfrc_applied[sim.chassis_id, 3:], expected, atol=1e-9)  # at rest: no aero moment
    assert np.all(d.actuator_force[[m.actuator(f"{c}_drive").id for c in ("rl", "rr")]] == 0.0)
    dof, wheel = m.joint("rl_wheel").dofadr[0], m.body("rl_wheel").id
    axis = m.jnt_axis[m.joint("rl_wheel").id]
    inertia = m.dof_armature[dof] + axis @ _body_inertia_tensor(m, wheel) @ axis
    omega0 = d.qvel[dof]
    sim.step(99)
    spin = (d.qvel[dof] - omega0) / (99 * sim.dt)  # the wheel spins up at T / I about its axis
    assert spin == pytest.approx(0.5 * torque / inertia, rel=0.03) and sim.tire_state[:, T_FZ].max() == 0.0


def test_fmvss126_criteria_match_hand_computed_ratios():
    t = np.arange(0.0, 8.0, 0.001)
    bos, reversal, cos = 1.0, 1.0 + 0.5 / 0.7, 1.0 + 1.0 / 0.7 + 0.5

    def trace(tail: float, direction: int) -> np.ndarray:
        first = 0.4 * np.exp(-(((t - 1.4) / 0.2) ** 2))
        second = -0.5 * np.exp(-(((t - 2.3) / 0.3) ** 2))
        late = -tail * np.exp(-(((t - cos - 1.0) / 0.6) ** 2))  # slow: the 6 Hz filter leaves it alone
        return direction * (first + second + late)

    lateral = 2.0 * np.clip(t - bos, 0.0, None) ** 2
    for direction in (1, -1):
        r = sine_with_dwell_criteria(t, trace(0.15, direction), direction * lateral, bos, reversal, cos, direction, 1500.0)
        assert r.peak_yaw_rate_rad_per_s == pytest.approx(0.5, abs=1e-3)
        assert r.yaw_rate_ratio_1s == pytest.approx(0.15 / 0.5, abs=2e-3)
        assert r.yaw_rate_ratio_1p75s == pytest.approx(0.15 * math.exp(-((0.75 / 0.6) ** 2)) / 0.5, abs=2e-3)
        assert r.lateral_displacement_m == pytest.approx(2.0 * 1.07**2, abs=1e-3) and r.displacement_limit_m == 1.83
        assert r.passed
    unstable = sine_with_dwell_criteria(t, trace(0.25, 1), lateral, bos, reversal, cos, 1, 1500.0)
    assert unstable.yaw_rate_ratio_1s == pytest.approx(0.5, abs=2e-3) and not unstable.passed
    sluggish = sine_with_dwell_criteria(t, trace(0.15, 1), 0.5 * lateral, bos, reversal, cos, 1, 1500.0)
    assert not sluggish.passed
    assert sine_with_dwell_criteria(t, trace(0.15, 1), 0.5 * lateral, bos, reversal, cos, 1, 4000.0).displacement_limit_m == 1.52
    with pytest.raises(ValueError, match="time_s"):
        sine_with_dwell_criteria(t[:4000], trace(0.15, 1)[:4000], lateral[:4000], bos, reversal, cos, 1, 1500.0)


def test_run_flags_rolled_over_from_the_chassis_tilt(family):
    raw = simulate(family["compact"], "emergency_braking", 0, duration_s=0.3)
    flags = run_flags(raw)
    assert not flags["rolled_over"] and flags["max_tilt_rad"] < math.radians(5.0) and flags["abs_active_s"] == 0.0
    tilt = math.radians(70.0)  # rolled 70 deg about x
    quat = np.tile([math.cos(tilt / 2.0), math.sin(tilt / 2.0), 0.0, 0.0], (len(raw.time_s), 1))
    rolled = run_flags(dataclasses.replace(raw, chassis_quat=quat))
    assert rolled["rolled_over"] and rolled["max_tilt_rad"] == pytest.approx(tilt) and tilt > ROLLOVER_TILT_RAD
    assert len(CORNERS) == raw.tires.shape[1]


@pytest.mark.parametrize(("key", "value", "message"), [("abs", "yes", "chassis_control.abs: expected true or false"),
                                                       ("abs_release_slip", -0.05, "chassis_control.abs_release_slip"),
                                                       ("period_s", 0.0, "chassis_control.period_s"),
                                                       ("brake_assist", True, "chassis_control.brake_assist: unknown field")])
def test_bad_chassis_control_section_names_the_field(key, value, message):
    raw = tomllib.loads((VEHICLES_DIR / "compact.toml").read_text())
    raw["chassis_control"][key] = value
    with pytest.raises(VehicleFileError, match=message.replace(".", r"\.")):
        vehicle_from_dict(raw, source="compact.toml", base_dir=VEHICLES_DIR)


def test_fmvss126_command_reports_the_criteria_and_refuses_the_fs_car():
    runner = CliRunner()
    ok = runner.invoke(app, ["fmvss126", "compact", "--json"])
    assert ok.exit_code == 0, ok.output
    (row,) = json.loads(ok.stdout)
    assert row["vehicle"] == "compact" and row["esc"] and row["passed"] and row["yaw_rate_ratio_1s"] <= 0.35
    bad = runner.invoke(app, ["fmvss126", "fs_car"])
    assert bad.exit_code == 2 and bad.output.strip().count("\n") == 0 and "fs_car" in bad.output
