"""Simulator speed: full vehicle (tires, road, coil-overs, sensor recording) against bare ``mj_step``.

Both run in one process on one core, on the same model and a class C road at 20 m/s, so the
ratio isolates the cost of the force elements and the recording. Rates are per wall second (what a
user waits for) and per CPU second of this process (``*_per_cpu_s``: on a shared machine the wall
rate includes waiting for a core, the CPU rate does not; the generation efficiency divides by it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from suspension_sim.road import RoadSpec
from suspension_sim.simulator import Simulator
from suspension_sim.vehicle import Vehicle


@dataclass(frozen=True)
class PerfResult:
    vehicle: str
    full_steps_per_s: float
    bare_steps_per_s: float
    ratio: float
    real_time_factor: float
    full_steps_per_cpu_s: float = float("nan")
    bare_steps_per_cpu_s: float = float("nan")

    def to_dict(self) -> dict[str, float | str]:
        return dict(self.__dict__)


def measure(vehicle: Vehicle, steps: int = 5000, repeats: int = 3, model: mujoco.MjModel | None = None) -> PerfResult:
    """Best of ``repeats`` timings of ``steps`` steps each, full and bare (``model``: the vehicle's compiled model,
    e.g. an as-built instance's built in memory; default the MJCF folder's)."""
    sim = Simulator(vehicle, RoadSpec(iso_class="C", length_m=256.0, width_m=12.8, seed=0), model)
    sim.reset(speed_m_per_s=20.0)
    sim.step(10)  # compile and warm up
    sensors = np.empty((steps, sim.model.nsensordata))
    tires = np.empty((steps,) + sim.tire_state.shape)
    full, bare, full_cpu, bare_cpu = [], [], [], []
    m, d = sim.model, sim.data
    for _ in range(repeats):
        sim.reset(speed_m_per_s=20.0)
        c0, t0 = time.process_time(), time.perf_counter()
        sim.step_recording(steps, sensors, tires)
        full.append(steps / (time.perf_counter() - t0))
        full_cpu.append(steps / max(time.process_time() - c0, 1e-9))
        sim.reset(speed_m_per_s=20.0)
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        bare.append(steps / (time.perf_counter() - t0))
        bare_cpu.append(steps / max(time.process_time() - c0, 1e-9))
    f, b = max(full), max(bare)
    return PerfResult(vehicle.name, f, b, f / b, f * sim.dt, max(full_cpu), max(bare_cpu))


def steps_per_cpu_s_in_window(vehicle: Vehicle, start_epoch_s: float, seconds: float, chunk: int = 1000) -> tuple[float, float]:
    """Full steps (recorded, as :func:`measure`) per CPU second of this process, stepped from the wall-clock instant
    ``start_epoch_s`` (``time.time()``) for ``seconds``, and how late the window started (s): processes given one
    window step at the same time (the 2-worker ceiling of ``bench perf``). A process that comes later than the
    window's end still steps one chunk: its rate is then its own, outside the common window, as its lateness says."""
    sim = Simulator(vehicle, RoadSpec(iso_class="C", length_m=256.0, width_m=12.8, seed=0))
    sim.reset(speed_m_per_s=20.0)
    sim.step(10)  # compile and warm up
    sensors = np.empty((chunk, sim.model.nsensordata))
    tires = np.empty((chunk,) + sim.tire_state.shape)
    late = time.time() - start_epoch_s
    if late < 0:
        time.sleep(-late)
    steps, c0 = 0, time.process_time()
    while steps == 0 or time.time() < start_epoch_s + seconds:
        if steps % 5000 == 0:  # 100 m at 20 m/s: back to the start before the road ends
            sim.reset(speed_m_per_s=20.0)
        sim.step_recording(chunk, sensors, tires)
        steps += chunk
    return steps / max(time.process_time() - c0, 1e-9), max(late, 0.0)
