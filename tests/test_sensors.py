"""Sensor model: measured noise matches its spec, rates and filter, signs, truth loads, seeds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import sosfiltfilt

from datagen.schema import COLUMNS, SENSORS, TARGETS, clean_name, column
from datagen.sensors import (
    ChannelNoise,
    NoiseConfig,
    SensorConfig,
    anti_alias,
    decimation_factor,
    sample,
)
from scenarios.driver import VehicleState
from scenarios.registry import Scenario, ScenarioRun
from scenarios.runner import simulate
from suspension_sim.control import SpeedController
from suspension_sim.elasto import top_mount_force_N
from suspension_sim.mjcf import CORNERS
from suspension_sim.rawrun import RawRun
from suspension_sim.road import RoadSpec
from suspension_sim.simulator import T_FZ, Controls
from suspension_sim.trim import design_coilover_length_m
from suspension_sim.vehicle import Vehicle, load_vehicle


@dataclasses.dataclass
class SineSteer:
    """Open-loop sine steer at constant speed: excites every channel (yaw, roll, pitch, travel)."""

    vehicle: Vehicle
    speed_m_per_s: float
    amplitude_rad: float = 0.6
    frequency_hz: float = 0.4

    def __post_init__(self) -> None:
        self.speed = SpeedController(self.vehicle)

    def controls(self, state: VehicleState) -> Controls:
        steer = self.amplitude_rad * math.sin(2.0 * math.pi * self.frequency_hz * state.t_s)
        return self.speed.controls(self.speed_m_per_s, state.speed_m_per_s, 0.01, steer)


def _build(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    road = RoadSpec(iso_class="C", length_m=409.6, width_m=25.6, seed=int(rng.integers(2**31 - 1)), x_origin_m=-20.0)
    speed = sc.speed_band_m_per_s[0]
    return ScenarioRun(road, 0.0, 0.0, 0.0, speed, SineSteer(vehicle, speed), sc.duration_s, {"speed_m_per_s": speed})


ROAD_SINE = Scenario(name="test_sine_steer", group="normal", description="test: sine steer on a class C road",
                     vehicles=("compact",), duration_s=30.0, speed_band_m_per_s=(12.0, 12.0), road_class="C", mu=1.0, build=_build)
FS_SINE = dataclasses.replace(ROAD_SINE, name="test_fs_sine_steer", group="fs", vehicles=("fs_car",))


@pytest.fixture(scope="module")
def road_run() -> tuple[Vehicle, RawRun]:
    v = load_vehicle("compact")
    return v, simulate(v, ROAD_SINE, seed=3)


@pytest.fixture(scope="module")
def fs_run() -> tuple[Vehicle, RawRun]:
    v = load_vehicle("fs_car")
    return v, simulate(v, FS_SINE, seed=3)


def _expected_std(spec: ChannelNoise, rate: float) -> float:
    """From the datasheet numbers: white noise (std, density over the output band) and quantisation."""
    return math.sqrt(spec.noise_std**2 + spec.noise_density**2 * rate / 2.0 + spec.resolution**2 / 12.0)


def _residual_std(noisy: np.ndarray, clean: np.ndarray, spec: ChannelNoise, rate: float) -> float:
    """Std of noisy - clean without the bias, spikes (beyond 6 sigma) and saturated samples."""
    r = noisy.astype(float) - clean.astype(float)
    keep = np.abs(noisy) < spec.full_scale - spec.resolution
    r = r[keep] - np.median(r[keep])
    r = r[np.abs(r) < 6.0 * _expected_std(spec, rate)]
    return float(r.std())


@pytest.mark.parametrize("which", ["road", "fs"])
def test_measured_noise_std_matches_the_config_within_5_percent(which, road_run, fs_run):
    """Every channel of a 30 s run at 100 Hz (3000 samples: the std estimate scatters ~1.3 %)."""
    vehicle, raw = road_run if which == "road" else fs_run
    config = SensorConfig(rate_hz=100.0)
    s = sample(raw, vehicle, config)
    rate = s.rate_hz
    bad = []
    for name in SENSORS:
        spec = config.noise.for_column(name)
        measured = _residual_std(s.columns[name], s.columns[clean_name(name)], spec, rate)
        expected = _expected_std(spec, rate)
        assert spec.total_std(rate) == pytest.approx(expected)
        if abs(measured / expected - 1.0) > 0.05:
            bad.append(f"{name}: {measured:.4g} vs {expected:.4g}")
    assert not bad, bad


def test_noise_model_matches_spec_on_many_samples():
    """Each default channel spec alone, on 50 000 samples of a slow ramp (quantisation dithered)."""
    rng = np.random.default_rng(0)
    for f in dataclasses.fields(NoiseConfig):
        spec = getattr(NoiseConfig(), f.name)
        for rate in (100.0, 20.0):
            clean = np.linspace(-0.3, 0.3, 50_000) * min(spec.full_scale, 10.0)
            noisy = spec.apply(clean, rate, rng)
            assert _residual_std(noisy, clean, spec, rate) == pytest.approx(_expected_std(spec, rate), rel=0.02), (f.name, rate)
            spikes = np.abs(noisy - clean - np.median(noisy - clean)) > 6.0 * _expected_std(spec, rate)
            assert spikes.mean() == pytest.approx(spec.spike_prob, abs=4e-4), f.name


def test_no_channel_is_constant_and_truth_loads_are_not_negative(road_run):
    vehicle, raw = road_run
    s = sample(raw, vehicle)
    for col in COLUMNS:
        if col.kind in ("sensor", "sensor_clean", "truth"):
            assert np.ptp(s.columns[col.name]) > 0, col.name
    for name in TARGETS:
        assert s.columns[name].min() >= 0.0
        assert s.columns[name.replace("_fz_N", "_fz_sampled_N")].min() >= 0.0


def test_truth_load_is_clipped_at_zero_through_a_wheel_lift(road_run):
    """A lift-off makes the Butterworth ring below zero; the target stays >= 0 and is 0 in the air."""
    vehicle, raw = road_run
    tires = raw.tires.copy()
    tires[5000:5300, 0, T_FZ] = 0.0
    s = sample(dataclasses.replace(raw, tires=tires), vehicle)
    sos, _ = anti_alias(s.rate_hz, SensorConfig())
    assert sosfiltfilt(sos, tires[:, 0, T_FZ]).min() < -10.0  # without the clip it would pull
    fz = s.columns["fl_fz_N"]
    assert fz.min() >= 0.0
    assert fz[510:520].max() < 1.0  # in the air (the filter's tails from the edges fade below 1 N)
    assert np.array_equal(s.columns["fl_fz_sampled_N"], tires[::10, 0, T_FZ])


def test_rates_filter_and_decimation(road_run, fs_run):
    for (vehicle, raw), rate in ((road_run, 100.0), (fs_run, 20.0)):
        s = sample(raw, vehicle)
        step = decimation_factor(rate)
        assert s.rate_hz == rate and s.rows == math.ceil(len(raw.time_s) / step)
        assert np.allclose(np.diff(s.columns["time_s"]), 1.0 / rate)
        sos, info = anti_alias(rate, SensorConfig())
        assert info["cutoff_hz"] == pytest.approx(0.4 * rate)
        travel = design_coilover_length_m(vehicle, "front") - raw.sensor("fl_damper_length")[:, 0]
        assert np.allclose(s.columns["fl_susp_travel_clean_m"], sosfiltfilt(sos, travel)[::step].astype(np.float32))
    vehicle, raw = road_run
    assert sample(raw, vehicle, SensorConfig(rate_hz=50.0)).rate_hz == 50.0


def test_sign_conventions_and_strut_force_source(road_run, fs_run):
    for vehicle, raw in (road_run, fs_run):
        s = sample(raw, vehicle)
        for c in CORNERS:
            assert abs(np.median(s.columns[f"{c}_susp_travel_clean_m"])) < 0.01  # zero at the static length
            assert np.median(s.columns[f"{c}_strut_force_clean_N"]) > 0.3 * raw.static_fz_N[0]  # compression positive
            # Suspension velocity is the rate of travel (both + in bump).
            travel, vel = s.columns[f"{c}_susp_travel_clean_m"], s.columns[f"{c}_susp_vel_clean_m_per_s"]
            assert np.corrcoef(np.gradient(travel, 1.0 / s.rate_hz), vel)[0, 1] > 0.9
        pushrod = vehicle.front.suspension == "pushrod_rocker"
        if pushrod:
            src = raw.sensor("fl_pushrod_force")[:, 2]
        elif vehicle.front.compliance is not None:  # the load cell in the top mount
            src = top_mount_force_N(vehicle.front, raw.sensor("fl_top_mount_pos")[:, 0], raw.sensor("fl_top_mount_vel")[:, 0])
            assert np.corrcoef(src, raw.sensor("fl_coilover_force")[:, 0])[0, 1] > 0.98
        else:
            src = raw.sensor("fl_coilover_force")[:, 0]
        sos, _ = anti_alias(s.rate_hz, SensorConfig())
        expected = sosfiltfilt(sos, src)[:: decimation_factor(s.rate_hz)]
        assert np.allclose(s.columns["fl_strut_force_clean_N"], expected, rtol=1e-6, atol=1e-3)
    assert fs_run[0].front.suspension == "pushrod_rocker" and road_run[0].front.suspension == "double_wishbone"


def test_noise_is_reproducible_from_the_run_seed(road_run):
    vehicle, raw = road_run
    a, b = sample(raw, vehicle), sample(raw, vehicle)
    c = sample(dataclasses.replace(raw, seed=raw.seed + 1), vehicle)
    for name in SENSORS:
        assert np.array_equal(a.columns[name], b.columns[name])
        assert not np.array_equal(a.columns[name], c.columns[name])
        assert np.array_equal(a.columns[clean_name(name)], c.columns[clean_name(name)])


def test_runs_sharing_a_seed_but_not_a_vehicle_or_scenario_have_independent_noise(road_run):
    """Noise is seeded per run id: same seed, other vehicle (or scenario) -> other biases, uncorrelated noise."""
    vehicle, raw = road_run
    a = sample(raw, vehicle)
    for other in (dataclasses.replace(raw, vehicle_name="other_car"), dataclasses.replace(raw, scenario_name="other_manoeuvre")):
        b = sample(other, vehicle)
        biases_differ = 0
        for name in SENSORS:
            ea = a.columns[name] - a.columns[clean_name(name)]
            eb = b.columns[name] - b.columns[clean_name(name)]
            assert np.array_equal(a.columns[clean_name(name)], b.columns[clean_name(name)])
            wa, wb = ea - np.median(ea), eb - np.median(eb)
            if wa.std() > 0 and wb.std() > 0:
                assert abs(np.corrcoef(wa, wb)[0, 1]) < 0.1, name  # 3000 samples: |r| of independent noise ~ 0.02
            spec = NoiseConfig().for_column(name)
            if spec.bias_std > 0:
                biases_differ += abs(np.median(ea) - np.median(eb)) > 0.1 * spec.bias_std
        assert biases_differ >= 0.8 * sum(NoiseConfig().for_column(n).bias_std > 0 for n in SENSORS)


def test_without_errors_readings_equal_the_clean_twins(road_run):
    vehicle, raw = road_run
    s = sample(raw, vehicle, SensorConfig(noise=NoiseConfig().without_errors()))
    for name in SENSORS:
        assert np.array_equal(s.columns[name], s.columns[clean_name(name)]), name


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match=r"^noise\.sprung_acc\.bias_std: must be a number >= 0"):
        NoiseConfig(sprung_acc=ChannelNoise(bias_std=-1.0))
    with pytest.raises(ValueError, match=r"^noise\.rack_pos\.spike_prob: must be < 1"):
        NoiseConfig(rack_pos=ChannelNoise(spike_prob=1.5))
    with pytest.raises(ValueError, match=r"^sensors\.rate_hz: 30 does not divide 1000 Hz; valid:"):
        SensorConfig(rate_hz=30)
    assert column("fl_strut_force_N").channel == "strut_force"


def test_blocks_of_channels_filter_bit_for_bit_as_one_channel_at_a_time():
    """The anti-alias filter runs on blocks of channels (one ``sosfiltfilt`` call each); the data set's numbers are
    those of one call per channel, bit for bit, across block boundaries."""
    from datagen.sensors import FILTER_BLOCK_CHANNELS, _filter_decimate, anti_alias

    sos, info = anti_alias(100.0, SensorConfig())
    rng = np.random.default_rng(0)
    channels = {f"c{i}": rng.normal(size=3001).cumsum() for i in range(2 * FILTER_BLOCK_CHANNELS + 3)}
    got = _filter_decimate(sos, info["decimation"], channels)
    assert list(got) == list(channels)
    for name, x in channels.items():
        np.testing.assert_array_equal(got[name], sosfiltfilt(sos, x)[::info["decimation"]])
