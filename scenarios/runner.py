"""Run one scenario: a pure function of (vehicle, scenario, seed) -> :class:`RawRun` at 1 kHz.

The model is compiled from the vehicle schema and the static wheel loads come from a settle of the
same model on a flat road to rest (``Simulator.settle`` to ``SETTLE_VELOCITY_TOL`` and
``SETTLE_ACCELERATION_TOL``, at most ``SETTLE_S``, with ``SETTLE_DAMPING_N_S_PER_M`` on the chassis to get
there sooner); both once per process and vehicle content (a
worker keeps them across its runs: :func:`cache_info`), then the car starts rolling at the entry speed on the run's road. The
driver runs every 10 physics steps (100 Hz) and holds its controls in between;
``Simulator.step_recording`` fills preallocated buffers (sensors, tire truth, qpos, the chassis velocity).

Row k of every array describes the instant ``t_k = k dt``: MuJoCo evaluates the sensors and the
tire kernel at the start of step k, and the generalised position recorded for row k is the state
at that same instant (taken after step k - 1). The run stops early if the chassis tilts beyond
60 deg (``rolled_over``): the model has no body-road contact, so a rolled car means nothing after.

A run that diverged is never returned: if the settle or the drive raises any MuJoCo warning (MuJoCo's
auto-reset is off, so a NaN acceleration is not hidden), the state or the tire truth is not finite,
or the static loads do not carry the vehicle's weight within ``STATIC_LOAD_TOLERANCE``, the run
raises :class:`~suspension_sim.simulator.DivergedRunError` with one line naming the run id.

The flags of a run (:func:`run_flags`, written into its metadata and the manifest): ``spun`` if its
body slip angle exceeded ``SPIN_SLIP_RAD`` (30 deg) while the car moved faster than
``SPIN_MIN_SPEED_M_PER_S`` (it slid sideways or backwards, out of control); ``rolled_over`` if the
chassis z axis tilted beyond ``ROLLOVER_TILT_RAD`` (60 deg) from the vertical, by roll or pitch (a
body z pointing down is beyond it); and the time ABS and ESC were active.
"""

from __future__ import annotations

import copy
import functools
import math
from typing import Any

import mujoco
import numpy as np

from scenarios.driver import DRIVER_DT_S, VehicleState
from scenarios.registry import Scenario, get
from suspension_sim.rawrun import RawRun, sensor_slices
from suspension_sim.road import Road, RoadSpec
from suspension_sim.simulator import T_ABS, T_ESC, T_FZ, TIRE_COLUMNS, DivergedRunError, Simulator, raised_warnings, schema_model
from suspension_sim.vehicle import Vehicle

ROLLOVER_TILT_RAD = math.radians(60.0)
SETTLE_S = 3.0  # the longest settle; a car at rest earlier stops there (a compliant car: about 2.5 s)
SETTLE_VELOCITY_TOL = 5e-4  # m/s, rad/s: every |qvel| below it ...
SETTLE_ACCELERATION_TOL = 5e-3  # m/s^2, rad/s^2: ... and every |qacc| (static loads within 2e-4 of a 2 s settle)
SETTLE_DAMPING_N_S_PER_M = 1.0e4  # added to the chassis while it settles (Simulator.settle): at rest in about half the time
SETTLE_TRIES = 6  # settles of SETTLE_S, at most, until the loads carry the weight within SETTLED (a laden instance settles slower)
SETTLED = 1e-4  # |sum of the static tire loads - m g| / (m g) at which the settle stops
STATIC_LOAD_TOLERANCE = 0.01  # |sum of the static tire loads - m g| / (m g)
SPIN_SLIP_RAD = math.radians(30.0)  # body slip beyond which a run counts as spun
SPIN_MIN_SPEED_M_PER_S = 5.0  # body slip is only meaningful while the car moves


@functools.lru_cache(maxsize=16)
def compiled_vehicle(vehicle: Vehicle) -> tuple[mujoco.MjModel, np.ndarray]:
    """The vehicle's model (:func:`~suspension_sim.simulator.schema_model`) and its static wheel loads, built once
    per process (runs copy the model)."""
    model = schema_model(vehicle)
    return model, static_wheel_loads_N(vehicle, copy.deepcopy(model))


@functools.lru_cache(maxsize=4)
def _road(spec: RoadSpec) -> Road:
    """The road surface of a spec, built once per process: a seed gives every vehicle the same road."""
    return Road(spec)


def cache_info() -> dict[str, dict[str, int]]:
    """Hits, misses and size of this process's caches: compiled models, vehicles (a model with its static loads) and roads."""
    return {name: {"hits": i.hits, "misses": i.misses, "size": i.currsize}
            for name, i in (("models", schema_model.cache_info()), ("vehicles", compiled_vehicle.cache_info()),
                            ("roads", _road.cache_info()))}


def static_wheel_loads_N(vehicle: Vehicle, model: mujoco.MjModel) -> np.ndarray:
    """Tire loads (fl, fr, rl, rr) of the car standing braked on a flat road, settled to rest (module docstring)."""
    sim = Simulator(vehicle, RoadSpec(iso_class=None), model)
    weight = sim.total_mass_kg * abs(float(sim.model.opt.gravity[2]))
    for _ in range(SETTLE_TRIES):  # a heavily laden instance drops far from the design height and settles slower
        sim.settle(SETTLE_S, SETTLE_VELOCITY_TOL, SETTLE_ACCELERATION_TOL, SETTLE_DAMPING_N_S_PER_M)
        fz = sim.tire_state[:, T_FZ].copy()
        if raised_warnings(sim.data) or not np.isfinite(fz).all() or abs(fz.sum() - weight) <= SETTLED * weight:
            break
    warnings = raised_warnings(sim.data)
    if warnings:
        raise DivergedRunError(f"settle: MuJoCo warnings {_describe(warnings)}")
    if not (np.isfinite(fz).all() and abs(fz.sum() - weight) <= STATIC_LOAD_TOLERANCE * weight):
        raise DivergedRunError(f"settle: static wheel loads sum to {fz.sum():.1f} N, the weight is {weight:.1f} N "
                               f"(tolerance {100 * STATIC_LOAD_TOLERANCE:g} %)")
    return fz


def _describe(warnings: dict[str, int]) -> str:
    return ", ".join(f"{name} x{n}" for name, n in warnings.items())


def _perceive(sim: Simulator, t_s: float) -> VehicleState:
    d = sim.data
    rot = d.xmat[sim.chassis_id].reshape(3, 3)
    yaw_rate = float(rot[2] @ d.qvel[3:6])  # free-joint angular velocity is in the body frame
    return VehicleState(t_s, float(d.qpos[0]), float(d.qpos[1]), sim.yaw_rad, sim.speed_m_per_s, yaw_rate,
                        sim.tire_state.copy())


def _select_sensors(data: np.ndarray, slices: dict[str, slice], names: list[str] | None) -> tuple[np.ndarray, dict[str, slice]]:
    if names is None:
        return data, slices
    unknown = [n for n in names if n not in slices]
    if unknown:
        raise ValueError(f"sensor_names: unknown {', '.join(unknown)}; valid: {', '.join(slices)}")
    cols, out, start = [], {}, 0
    for n in names:
        sl = slices[n]
        cols.extend(range(sl.start, sl.stop))
        out[n] = slice(start, start + sl.stop - sl.start)
        start += sl.stop - sl.start
    return data[:, cols], out


def simulate(vehicle: Vehicle, scenario: str | Scenario, seed: int, duration_s: float | None = None,
             sensor_names: list[str] | None = None) -> RawRun:
    """Drive ``vehicle`` through ``scenario`` with ``seed``; ``duration_s`` overrides the length."""
    sc = get(scenario) if isinstance(scenario, str) else scenario
    run = sc.realise(vehicle, seed, duration_s)
    rid = f"{sc.group}/{sc.name}/{vehicle.name}/{int(seed)}"
    try:
        cached, static_fz = compiled_vehicle(vehicle)
    except DivergedRunError as exc:
        raise DivergedRunError(f"run {rid} diverged in the {exc}") from None
    model = copy.deepcopy(cached)
    sim = Simulator(vehicle, _road(run.road), model)
    sim.reset(run.x_m, run.y_m, run.yaw_rad, run.speed_m_per_s)
    rows = round(run.duration_s / sim.dt)
    per_tick = round(DRIVER_DT_S / sim.dt)
    sensors = np.empty((rows, sim.model.nsensordata))
    qpos = np.empty((rows, sim.model.nq))
    qvel = np.empty((rows, 3))  # the chassis's linear velocity (world), the free joint's first three
    tires = np.empty((rows, 4, len(TIRE_COLUMNS)))
    controls = np.empty((rows, 3))
    cos_tilt = math.cos(ROLLOVER_TILT_RAD)
    rolled = False
    k = 0
    while k < rows:
        n = min(per_tick, rows - k)
        sim.set_controls(run.driver.controls(_perceive(sim, k * sim.dt)))
        controls[k:k + n] = sim.controls[:3]
        sim.step_recording(n, sensors[k:k + n], tires[k:k + n], qpos[k:k + n], qvel[k:k + n])
        k += n
        if sim.data.xmat[sim.chassis_id, 8] < cos_tilt:
            rolled = True
            break
    sensordata, slices = _select_sensors(sensors[:k], sensor_slices(model), sensor_names)
    qpos = qpos[:k]
    warnings = {mujoco.mjtWarning(i).name: int(sim.data.warning[i].number) for i in range(len(sim.data.warning))}
    if any(warnings.values()):
        raise DivergedRunError(f"run {rid} diverged in the drive: MuJoCo warnings {_describe(raised_warnings(sim.data))}")
    if not (np.isfinite(tires[:k]).all() and np.isfinite(qpos).all() and np.isfinite(sensors[:k]).all()):
        raise DivergedRunError(f"run {rid} diverged in the drive: non-finite state or tire forces")
    return RawRun(time_s=np.arange(k) * sim.dt, sensordata=sensordata, sensor_slices=slices, tires=tires[:k],
                  controls=controls[:k], chassis_pos=qpos[:, 0:3].copy(), chassis_quat=qpos[:, 3:7].copy(),
                  chassis_vel=qvel[:k, 0:3].copy(), qpos=qpos.astype(np.float32), vehicle_name=vehicle.name, scenario_name=sc.name, group=sc.group,
                  seed=int(seed), params=run.params, road_spec=run.road, static_fz_N=static_fz.copy(), rolled_over=rolled,
                  warnings=warnings)


def _yaw_rad(quat: np.ndarray) -> np.ndarray:
    w, x, y, z = (quat[:, i].astype(float) for i in range(4))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def body_slip_rad(raw: RawRun) -> np.ndarray:
    """Body slip angle beta = atan2(v_y, v_x) of the chassis velocity in its own heading frame, per row (rad)."""
    yaw = _yaw_rad(raw.chassis_quat)
    vx, vy = raw.chassis_vel[:, 0], raw.chassis_vel[:, 1]  # world frame (free joint)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.arctan2(-s * vx + c * vy, c * vx + s * vy)


def run_flags(raw: RawRun) -> dict[str, Any]:
    """A run's flags and what decides them (module docstring): ``spun`` and ``max_body_slip_rad``, the
    largest |body slip| while the car moved faster than ``SPIN_MIN_SPEED_M_PER_S``; ``rolled_over`` and
    ``max_tilt_rad``, the largest angle of the chassis z axis from the vertical; ``abs_active_s`` and
    ``esc_active_s``, the time any wheel's brake torque was limited by ABS or applied by ESC.

    Body slip, not heading against the path: open-loop manoeuvres (fishhook, sine with dwell) turn
    a car that grips by 90 deg and more away from their straight reference path, without sliding."""
    moving = np.hypot(raw.chassis_vel[:, 0], raw.chassis_vel[:, 1]) > SPIN_MIN_SPEED_M_PER_S
    beta = np.abs(body_slip_rad(raw))[moving]
    max_beta = float(beta.max()) if beta.size else 0.0
    q = raw.chassis_quat.astype(float)
    cos_tilt = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)  # world z component of the body z axis
    max_tilt = float(np.arccos(np.clip(cos_tilt, -1.0, 1.0)).max()) if len(q) else 0.0
    dt = float(raw.time_s[1] - raw.time_s[0]) if len(raw.time_s) > 1 else 0.0
    return {"spun": bool(max_beta > SPIN_SLIP_RAD), "max_body_slip_rad": max_beta,
            "rolled_over": bool(raw.rolled_over or max_tilt > ROLLOVER_TILT_RAD), "max_tilt_rad": max_tilt,
            "abs_active_s": float((raw.tires[:, :, T_ABS] > 0.0).any(axis=1).sum() * dt),
            "esc_active_s": float((raw.tires[:, :, T_ESC] > 0.0).any(axis=1).sum() * dt)}
