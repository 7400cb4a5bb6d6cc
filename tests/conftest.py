"""Shared fixtures: the vehicle family, one torch thread, dataset frames made by the real pipeline, read-only
folders; no test may leave MuJoCo's ``MUJOCO_LOG.TXT`` in the working directory.

Frames come from the data set's own path (:func:`scenarios.runner.simulate`, then
:func:`datagen.sensors.sample`, then the run table of :func:`datagen.dataset.build_table`, as
:func:`datagen.generate.run_task` writes it), only without the file: the same columns, dtypes, keys
and sensor model as a generated data set. ``quarter_car_physics`` is a stand-in physics function
for the physics-informed estimators: ``Fz = MR * F_strut + m_u * a_unsprung_z`` per corner.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pandas as pd
import pytest
import torch

from benchmark import metrics
from datagen.dataset import build_table, run_id, run_metadata
from datagen.schema import RUN_KEY, TARGETS, VEHICLE_KEY
from datagen.sensors import SensorConfig, sample
from estimators.physics import PhysicsBatch, PhysicsFn
from estimators.training import torch_threads
from scenarios.runner import simulate
from suspension_sim.kinematics import CornerKinematics
from suspension_sim.mjcf import CORNERS
from suspension_sim.vehicle import Vehicle, load_vehicle, vehicle_names

E = TypeVar("E")
# (vehicle, seed) of the shared runs: rural road (class C, bends, 60-90 km/h); the training seeds
# drive about as many left as right bends, so a run's mean load is near the static load.
TRAIN_RUNS = (("compact", 3), ("midsize_sedan", 4))
VAL_RUNS = (("compact", 11), ("midsize_sedan", 12))
SCENARIO = "rural"

RunFrames = Callable[..., pd.DataFrame]


@pytest.fixture(scope="session")
def family() -> dict[str, Vehicle]:
    return {name: load_vehicle(name) for name in vehicle_names()}


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """Tiny networks run fastest on one thread, and a busy machine cannot stall them in OpenMP barriers."""
    with torch_threads(1):
        yield


@lru_cache(maxsize=None)
def _run_frames(vehicle: str, scenario: str, seed: int, duration_s: float | None, sensors: SensorConfig) -> pd.DataFrame:
    v = load_vehicle(vehicle)
    raw = simulate(v, scenario, seed, duration_s=duration_s)
    sampled = sample(raw, v, sensors)
    keys = {RUN_KEY: run_id(raw.group, raw.scenario_name, v.name, seed), VEHICLE_KEY: v.name, "scenario": raw.scenario_name,
            "group": raw.group, "seed": seed}
    return build_table({**keys, **sampled.columns}, run_metadata(raw, v, sampled, sensors)).to_pandas()


@pytest.fixture(scope="session")
def run_frames() -> RunFrames:
    """``run_frames(vehicle, scenario, seed, duration_s=None, sensors=SensorConfig())``: one run's dataset frames.

    Built once per session and arguments; the frames are shared, so copy before changing them.
    """
    def build(vehicle: str, scenario: str, seed: int, duration_s: float | None = None,
              sensors: SensorConfig = SensorConfig()) -> pd.DataFrame:
        return _run_frames(vehicle, scenario, seed, duration_s, sensors)

    return build


@pytest.fixture(scope="session")
def simulated_frames(run_frames: RunFrames) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(train, val): per test vehicle one 31 s training run and one 9 s validation run (other seed), 100 Hz."""
    train = pd.concat([run_frames(v, SCENARIO, seed, 31.0) for v, seed in TRAIN_RUNS], ignore_index=True)
    val = pd.concat([run_frames(v, SCENARIO, seed, 9.0) for v, seed in VAL_RUNS], ignore_index=True)
    return train, val


@pytest.fixture(scope="session")
def small_frames(simulated_frames: tuple[pd.DataFrame, pd.DataFrame]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(train, val): the first 8 s of every training run and 3 s of every validation run (fast fits)."""
    train, val = simulated_frames
    return (train.groupby(RUN_KEY, sort=False).head(800).reset_index(drop=True),
            val.groupby(RUN_KEY, sort=False).head(300).reset_index(drop=True))


@lru_cache(maxsize=None)
def _quarter_car_params(vehicle_name: str) -> tuple[np.ndarray, np.ndarray]:
    v = load_vehicle(vehicle_name)
    mr = [CornerKinematics(v.front, steered=True).motion_ratio()] * 2 + [CornerKinematics(v.rear).motion_ratio()] * 2
    mu = [v.front.unsprung_mass_kg] * 2 + [v.rear.unsprung_mass_kg] * 2
    return np.array(mr), np.array(mu)


def _quarter_car_physics(batch: PhysicsBatch) -> torch.Tensor:
    """Test stand-in for the SLLM: Fz = MR F_strut + m_u a_z per corner, parameters of the batch's vehicle."""
    mr, mu = _quarter_car_params(batch.vehicle.name)
    ch = batch.channels
    return torch.stack([mr[i] * ch[f"{c}_strut_force_N"] + mu[i] * ch[f"{c}_unsprung_acc_z_m_per_s2"]
                        for i, c in enumerate(CORNERS)], dim=-1)


@pytest.fixture(scope="session")
def quarter_car_physics() -> PhysicsFn:
    return _quarter_car_physics


@pytest.fixture(scope="session")
def rmse() -> Callable[[np.ndarray, pd.DataFrame], float]:
    """``rmse(pred, frames)``: RMSE (N) of (rows, 4) predicted loads against the frames' true loads."""
    return lambda pred, frames: metrics.rmse(frames[list(TARGETS)].to_numpy(), pred)


@pytest.fixture(scope="session")
def mean_load_rmse(simulated_frames: tuple[pd.DataFrame, pd.DataFrame]) -> float:
    """RMSE on the validation frames of each vehicle's mean training load per wheel (a data-driven static floor)."""
    train, val = simulated_frames
    means = train.groupby(VEHICLE_KEY)[list(TARGETS)].mean()
    return metrics.rmse(val[list(TARGETS)].to_numpy(), means.loc[val[VEHICLE_KEY]].to_numpy())


@pytest.fixture(scope="session")
def fit_simulated(simulated_frames: tuple[pd.DataFrame, pd.DataFrame], quarter_car_physics: PhysicsFn) -> Callable[..., Any]:
    """``fit_simulated(cls, train=None, val=None, physics=None, **config)``: ``cls(**config)`` fitted on the
    simulated frames (or ``train``/``val``) with the quarter-car physics, on one torch thread."""
    def fit(cls: type[E], train: pd.DataFrame | None = None, val: pd.DataFrame | None = None,
            physics: PhysicsFn | None = None, **config: Any) -> E:
        if train is None:
            train, val = simulated_frames
        with torch_threads(1):
            return cls(**config).fit(train, val, physics=physics or quarter_car_physics)

    return fit


@pytest.fixture
def read_only_dir():
    """``make(path)``: ``path`` (a folder) made read-only until the test ends: mode 0555, and for root
    (whom modes do not stop) the immutable attribute; skips where neither can stop this process."""
    import os
    import subprocess

    made: list[tuple[Path, bool]] = []

    def make(path: Path) -> Path:
        path.mkdir(parents=True, exist_ok=True)
        path.chmod(0o555)
        immutable = False
        if os.geteuid() == 0:
            immutable = subprocess.run(["chattr", "+i", str(path)], capture_output=True, check=False).returncode == 0
        made.append((path, immutable))
        probe = path / ".probe"
        try:
            probe.touch()
        except OSError:
            return path
        probe.unlink()
        pytest.skip("cannot make a read-only folder here (root without chattr)")

    yield make
    for path, immutable in made:
        if immutable:
            subprocess.run(["chattr", "-i", str(path)], capture_output=True, check=False)
        path.chmod(0o755)


@pytest.fixture(scope="session", autouse=True)
def no_mujoco_log_file():
    """MuJoCo's warnings go to suspension_sim.mujoco_log, never to a file in the working directory."""
    path = Path("MUJOCO_LOG.TXT").resolve()
    before = path.stat().st_mtime_ns if path.exists() else None
    yield
    after = path.stat().st_mtime_ns if path.exists() else None
    assert after == before, f"a test wrote {path}"


class RecordingDisplay:
    """A benchmark display that keeps its lines (no bars)."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def log(self, message: str) -> None:
        self.lines.append(message)

    def generation(self, description: str):
        return contextlib.nullcontext(None)

    def training(self, description: str):
        return contextlib.nullcontext(None)


@pytest.fixture
def recording_display() -> type[RecordingDisplay]:
    """The class of a display that records the benchmark's log lines: ``display = recording_display()``."""
    return RecordingDisplay
