"""Sensor model: what each sensor measures, anti-alias filter, decimation and sensor errors.

Pipeline of one run (1 kHz simulator channels in, output rate out):

1. **Measurands** at 1 kHz from the MuJoCo sensors (:func:`suspension_sim.channels.measurands`): suspension travel is the
   coil-over compression from its design length (the trimmed static length), + bump; the strut
   force is the pushrod's axial force (the load-cell site's z axis runs along the pushrod) on a
   pushrod corner and the coil-over force on a double wishbone, + compression.
2. **Anti-alias filter**: Butterworth low-pass (order 4, cut-off 0.8 x the output Nyquist
   frequency) run forward and backward (``scipy.signal.sosfiltfilt``): zero phase, so no channel
   lags the truth and the estimation target needs no delay compensation; the data set is made
   offline, so the filter need not be causal. Then every ``1 kHz / rate``-th sample is kept.
3. **Truth** goes through the same filter, so target and inputs see the same band; ``<c>_fz_N``
   is clipped at 0 (the filter's ringing after a wheel lift-off cannot make the tire pull), and
   the unfiltered 1 kHz load at the sample instant is kept as ``<c>_fz_sampled_N``.
4. **Sensor errors** on every measured channel (:class:`ChannelNoise`): ``y = Q(clip(x + b + w + s))``
   with a per-run bias ``b ~ N(0, bias_std)``, white noise ``w`` of std
   ``sqrt(noise_std^2 + noise_density^2 rate / 2)`` (a density spread over the output band),
   Bernoulli-Gaussian spikes ``s`` (probability ``spike_prob`` per sample, std ``spike_std``: the
   rare extreme observations), clipping at the full scale and quantisation to the resolution.
   Each channel draws from ``default_rng(run_entropy(NOISE_STREAM, vehicle, scenario, seed, column))``
   (:func:`suspension_sim.seeding.run_entropy`): reproducible from the run id and independent
   across runs (two runs sharing a seed but not a vehicle or a scenario get different biases and
   noise), across channels, and of the scenario's own randomness.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import butter, sosfiltfilt

from datagen.schema import COLUMNS, RAW_RATE_HZ, TIME_KEY, clean_name, column
from suspension_sim.channels import measurands, truth
from suspension_sim.mjcf import CORNERS
from suspension_sim.rawrun import RawRun
from suspension_sim.seeding import run_entropy
from suspension_sim.simulator import (
    T_FY,
    T_FZ,
)
from suspension_sim.variation import load_cell_reading_N
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Vehicle

NOISE_STREAM = 0x5E45  # separates the sensor-noise stream from other uses of the run seed
_G = GRAVITY_M_PER_S2
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class ChannelNoise:
    """Error model of one sensor, in the channel's SI unit (module docstring, step 4)."""

    noise_std: float = 0.0  # white noise, independent of the rate
    noise_density: float = 0.0  # white-noise density (unit / sqrt(Hz)) over the output band
    bias_std: float = 0.0  # std of the constant offset drawn once per run
    resolution: float = 0.0  # quantisation step (0: none)
    full_scale: float = math.inf  # output saturates at +-full_scale
    spike_prob: float = 0.0  # probability per output sample of an outlier
    spike_std: float = 0.0  # std of an outlier's amplitude
    source: str = ""  # what sensor / datasheet the numbers stand for

    def white_std(self, rate_hz: float) -> float:
        """Std of the white noise at the output rate."""
        return math.sqrt(self.noise_std**2 + self.noise_density**2 * rate_hz / 2.0)

    def total_std(self, rate_hz: float) -> float:
        """Std of ``noisy - clean - bias`` away from spikes and saturation: noise and quantisation."""
        return math.sqrt(self.white_std(rate_hz) ** 2 + self.resolution**2 / 12.0)

    def check(self, name: str) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "source":
                continue
            if not isinstance(value, (int, float)) or math.isnan(value) or value < 0:
                raise ValueError(f"noise.{name}.{f.name}: must be a number >= 0, got {value!r}")
        if self.spike_prob >= 1.0:
            raise ValueError(f"noise.{name}.spike_prob: must be < 1, got {self.spike_prob!r}")
        if self.full_scale == 0.0:
            raise ValueError(f"noise.{name}.full_scale: must be > 0")

    def apply(self, clean: np.ndarray, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
        """The noisy reading of ``clean`` (float64 in, float64 out)."""
        n = clean.shape[0]
        bias = rng.normal(0.0, self.bias_std) if self.bias_std > 0 else 0.0
        white = rng.normal(0.0, self.white_std(rate_hz), n)
        spikes = (rng.random(n) < self.spike_prob) * rng.normal(0.0, self.spike_std, n)
        y = np.clip(clean + bias + white + spikes, -self.full_scale, self.full_scale)
        if self.resolution > 0:
            y = np.round(y / self.resolution) * self.resolution
        return y


def _spikes(std: float) -> dict[str, float]:
    return {"spike_prob": 5e-4, "spike_std": std}


@dataclass(frozen=True)
class NoiseConfig:
    """Per-channel sensor error models; the field names are the schema's sensor channels."""

    steering_wheel_angle: ChannelNoise = ChannelNoise(
        noise_std=0.05 * _DEG, bias_std=0.2 * _DEG, resolution=0.1 * _DEG, full_scale=780 * _DEG, **_spikes(2.0 * _DEG),
        source="steering-angle sensor, 0.1 deg resolution, +-780 deg (Bosch LWS class)")
    sprung_acc: ChannelNoise = ChannelNoise(
        noise_density=200e-6 * _G, bias_std=30e-3 * _G, resolution=32 * _G / 2**16, full_scale=16 * _G, **_spikes(0.2 * _G),
        source="MEMS accelerometer, 200 ug/sqrt(Hz), 30 mg bias, 16 bit over +-16 g")
    unsprung_acc: ChannelNoise = ChannelNoise(
        noise_density=250e-6 * _G, bias_std=40e-3 * _G, resolution=80 * _G / 2**16, full_scale=40 * _G, **_spikes(1.0 * _G),
        source="MEMS accelerometer (knuckle), 250 ug/sqrt(Hz), 40 mg bias, 16 bit over +-40 g")
    susp_travel: ChannelNoise = ChannelNoise(
        noise_std=0.02e-3, bias_std=0.1e-3, resolution=0.01e-3, full_scale=0.1, **_spikes(1e-3),
        source="linear potentiometer, 0.02 mm noise, 0.01 mm resolution, 0.1 mm zero offset")
    susp_vel: ChannelNoise = ChannelNoise(
        noise_std=3e-3, resolution=1e-3, full_scale=5.0, **_spikes(0.05),
        source="differentiated potentiometer: 0.02 mm noise x sqrt(2) x 100 Hz, 0.01 mm x 100 Hz steps")
    strut_force: ChannelNoise = ChannelNoise(
        noise_std=20.0, bias_std=50.0, resolution=40e3 / 2**16, full_scale=20e3, **_spikes(500.0),
        source="strain-gauge load cell 20 kN: 0.1 % FS noise, 0.25 % FS offset, 16 bit")
    wheel_speed: ChannelNoise = ChannelNoise(
        noise_std=0.05, resolution=0.01, full_scale=400.0, **_spikes(2.0),
        source="ABS tone-wheel (48 teeth) period measurement, 0.05 rad/s jitter")
    vehicle_speed: ChannelNoise = ChannelNoise(
        noise_std=0.02, resolution=0.01 / 3.6, full_scale=70.0, **_spikes(0.5),
        source="optical speed-over-ground sensor (Correvit class), 0.01 km/h resolution")
    rack_pos: ChannelNoise = ChannelNoise(
        noise_std=0.01e-3, bias_std=0.05e-3, resolution=0.01e-3, full_scale=0.1, **_spikes(1e-3),
        source="rack linear potentiometer, 0.01 mm noise and resolution")
    imu_acc: ChannelNoise = ChannelNoise(
        noise_density=150e-6 * _G, bias_std=20e-3 * _G, resolution=32 * _G / 2**16, full_scale=16 * _G, **_spikes(0.2 * _G),
        source="IMU MEMS accelerometer, 150 ug/sqrt(Hz), 20 mg bias, 16 bit over +-16 g")
    imu_gyro: ChannelNoise = ChannelNoise(
        noise_density=0.014 * _DEG, bias_std=0.3 * _DEG, resolution=2000 * _DEG / 2**16, full_scale=1000 * _DEG, **_spikes(3.0 * _DEG),
        source="IMU MEMS gyroscope, 0.014 deg/s/sqrt(Hz), 0.3 deg/s bias, 16 bit over +-1000 deg/s")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            spec = getattr(self, f.name)
            if not isinstance(spec, ChannelNoise):
                raise ValueError(f"noise.{f.name}: must be a ChannelNoise, got {type(spec).__name__}")
            spec.check(f.name)

    def for_column(self, name: str) -> ChannelNoise:
        """The error model of sensor column ``name``."""
        return getattr(self, column(name).channel)

    def without_errors(self) -> NoiseConfig:
        """Every channel noise-free (the clean twins then equal the readings)."""
        return NoiseConfig(**{f.name: ChannelNoise(source="none") for f in dataclasses.fields(self)})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SensorConfig:
    """Output rate, anti-alias filter and sensor errors; ``rate_hz=None`` picks the group's rate."""

    noise: NoiseConfig = field(default_factory=NoiseConfig)
    rate_hz: float | None = None
    default_rate_hz: float = 100.0
    group_rates_hz: tuple[tuple[str, float], ...] = (("fs", 20.0),)  # the paper's FS data logger
    filter_order: int = 4
    cutoff_fraction: float = 0.8  # of the output Nyquist frequency

    def __post_init__(self) -> None:
        if not 0.0 < self.cutoff_fraction <= 1.0:
            raise ValueError(f"sensors.cutoff_fraction: must be in (0, 1], got {self.cutoff_fraction!r}")
        if not (isinstance(self.filter_order, int) and self.filter_order >= 1):
            raise ValueError(f"sensors.filter_order: must be an int >= 1, got {self.filter_order!r}")
        for rate in [self.rate_hz, self.default_rate_hz, *(r for _, r in self.group_rates_hz)]:
            if rate is not None:
                decimation_factor(rate)

    def output_rate_hz(self, group: str) -> float:
        if self.rate_hz is not None:
            return float(self.rate_hz)
        return float(dict(self.group_rates_hz).get(group, self.default_rate_hz))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def decimation_factor(rate_hz: float) -> int:
    """Samples of the 1 kHz simulation per output sample; the rate must divide 1 kHz."""
    ratio = RAW_RATE_HZ / rate_hz if rate_hz > 0 else math.nan
    step = round(ratio) if math.isfinite(ratio) else 0
    if step < 1 or abs(ratio - step) > 1e-9 * ratio:
        raise ValueError(f"sensors.rate_hz: {rate_hz!r} does not divide {RAW_RATE_HZ:g} Hz; valid: e.g. 500, 200, 100, 50, 20, 10")
    return step


@dataclass(frozen=True)
class SampledRun:
    """Output-rate channels of one run, keyed by schema column (keys not included)."""

    columns: dict[str, np.ndarray]
    rate_hz: float
    filter: dict[str, Any]

    @property
    def rows(self) -> int:
        return len(self.columns[TIME_KEY])


def anti_alias(rate_hz: float, config: SensorConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """Second-order sections of the anti-alias low-pass at 1 kHz, and its description."""
    cutoff = config.cutoff_fraction * rate_hz / 2.0
    sos = butter(config.filter_order, cutoff, btype="low", fs=RAW_RATE_HZ, output="sos")
    info = {"type": "butterworth", "order": config.filter_order, "cutoff_hz": cutoff, "zero_phase": True,
            "implementation": "scipy.signal.sosfiltfilt", "raw_rate_hz": RAW_RATE_HZ, "output_rate_hz": rate_hz,
            "decimation": decimation_factor(rate_hz)}
    return sos, info


FILTER_BLOCK_CHANNELS = 8  # channels per sosfiltfilt call: fastest measured (2x one per call on 5 s runs, 1.45x on 20 s)
FILTER_BLOCK_VALUES = 1 << 22  # at most this many samples per call (32 MiB of float64): a few copies of it bound the memory


def _filter_decimate(sos: np.ndarray, step: int, channels: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every channel zero-phase filtered, then every ``step``-th sample: blocks of channels per
    ``sosfiltfilt`` call along the time axis (the same numbers as one call per channel, bit for bit,
    without the per-call set-up; a long run goes a channel or a few at a time)."""
    names = list(channels)
    if not names:
        return {}
    length = len(np.asarray(channels[names[0]]))
    block = max(1, min(FILTER_BLOCK_CHANNELS, FILTER_BLOCK_VALUES // max(length, 1)))
    out: dict[str, np.ndarray] = {}
    for start in range(0, len(names), block):
        part = names[start:start + block]
        stacked = np.stack([np.asarray(channels[n], dtype=float) for n in part])
        filtered = sosfiltfilt(sos, stacked, axis=-1)[:, ::step]
        out.update((n, filtered[i].copy()) for i, n in enumerate(part))
    return out


def sample(raw: RawRun, vehicle: Vehicle, config: SensorConfig = SensorConfig(), instance_truth: Mapping[str, Any] | None = None,
           plant: Vehicle | None = None) -> SampledRun:
    """Filter, decimate and corrupt one raw 1 kHz run into the output-rate columns (module docstring); ``plant``: the
    car the run simulated, where it is not ``vehicle`` (an as-built instance: its top mounts give the strut force).

    ``instance_truth`` (an as-built instance's truth, :mod:`suspension_sim.variation`) adds each strut load
    cell's error (:func:`~suspension_sim.variation.load_cell_reading_N`) to the measured strut force before noise."""
    time = np.asarray(raw.time_s, dtype=float)
    if time.ndim != 1 or len(time) < 2:
        raise ValueError(f"run {raw.scenario_name}/{raw.vehicle_name}/{raw.seed}: time_s: needs >= 2 samples")
    dt = np.diff(time)
    if np.abs(dt - 1.0 / RAW_RATE_HZ).max() > 1e-6:
        raise ValueError(f"run {raw.scenario_name}/{raw.vehicle_name}/{raw.seed}: time_s: not sampled at {RAW_RATE_HZ:g} Hz")
    rate = config.output_rate_hz(raw.group)
    step = decimation_factor(rate)
    sos, info = anti_alias(rate, config)
    if len(time) <= 3 * (2 * len(sos) + 1):
        raise ValueError(f"run {raw.scenario_name}/{raw.vehicle_name}/{raw.seed}: time_s: {len(time)} samples is too short to filter")
    meas, tru = measurands(raw, vehicle, plant), truth(raw)
    by_name = _filter_decimate(sos, step, {**meas, **tru})
    out: dict[str, np.ndarray] = {TIME_KEY: time[::step].copy()}
    truth_values = instance_truth or {}
    for name in meas:
        clean = reading = by_name[name]
        if name.endswith("_strut_force_N") and f"{name[:2]}_load_cell_gain" in truth_values:
            lateral = sosfiltfilt(sos, raw.tires[:, CORNERS.index(name[:2]), T_FY].astype(float))[::step]
            reading = load_cell_reading_N(clean, lateral, out[TIME_KEY], truth_values, name[:2])
        spec = config.noise.for_column(name)
        rng = np.random.default_rng(run_entropy(NOISE_STREAM, raw.vehicle_name, raw.scenario_name, int(raw.seed), name))
        out[name] = spec.apply(reading, rate, rng)
        out[clean_name(name)] = clean
    for i, c in enumerate(CORNERS):
        out[f"{c}_fz_sampled_N"] = raw.tires[::step, i, T_FZ].astype(float)
    for name in tru:
        out[name] = np.maximum(by_name[name], 0.0) if name.endswith("_fz_N") else by_name[name]
    ordered = {c.name: out[c.name] for c in COLUMNS if c.name in out}
    return SampledRun(ordered, rate, info)
