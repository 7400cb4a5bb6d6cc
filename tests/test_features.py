"""The input contract and the shared input pipeline (estimators.features)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pandas as pd
import pytest

import estimators
from datagen.schema import COLUMN_NAMES, KEYS, SENSOR_INPUTS, SENSORS, TARGETS, column
from estimators.base import NotApplicableError
from estimators.features import INPUT_SETS, PAPER_INPUTS, InputSpec, Standardizer, input_columns, make_inputs, previous_index
from estimators.training import torch_threads
from suspension_sim.mjcf import CORNERS

# One or two epochs of small networks, for every config that has the field.
TINY: dict[str, Any] = {"max_epochs": 1, "hidden": (8, 8), "predict_samples": 4, "val_samples": 2, "dpc_hidden": 8, "dpc_dim": 4,
                        "window": 4, "hidden_size": 8, "samples_per_epoch": 500, "strut_noise_grid": (1.0,), "max_minutes": 5.0}
STRUTS = tuple(f"{c}_strut_force_N" for c in CORNERS)


def _two_runs(n: int = 6) -> pd.DataFrame:
    """Two short runs with interleaved rows; every input is row-identifying."""
    rows = []
    for r in range(2):
        for k in range(n):
            rows.append({"run_id": f"run{r}", "time_s": k * 0.01, **{c: 100.0 * r + k + j / 100.0
                                                                       for j, c in enumerate(PAPER_INPUTS)},
                         **{t: 1000.0 + k for t in TARGETS}})
    frame = pd.DataFrame(rows)
    order = np.ravel(np.column_stack([np.arange(n), np.arange(n, 2 * n)]))  # run0 k, run1 k, run0 k+1, ...
    return frame.iloc[order].reset_index(drop=True)


def test_inputs_follow_the_paper_vector_once_per_channel():
    assert PAPER_INPUTS[0] == "steering_wheel_angle_rad"
    assert len(PAPER_INPUTS) == 1 + 4 * 9 == len(set(PAPER_INPUTS))
    for c in CORNERS:
        assert set(SENSOR_INPUTS[c]) <= set(PAPER_INPUTS)
    inputs = make_inputs(_two_runs(), require_targets=True)
    assert inputs.x_t.shape == (12, 37) and inputs.x_t.dtype == np.float32
    assert inputs.y.shape == (12, 4) and make_inputs(_two_runs()).y is None  # prediction never reads the targets


def test_previous_sample_never_crosses_a_run_boundary():
    frame = _two_runs()
    inputs = make_inputs(frame)
    for i in range(len(frame)):
        same_run = np.flatnonzero((frame["run_id"] == frame["run_id"][i]).to_numpy())
        earlier = same_run[same_run < i]
        expected = inputs.x_t[earlier[-1]] if len(earlier) else inputs.x_t[i]
        np.testing.assert_array_equal(inputs.x_prev[i], expected)
    first = [0, 1]  # the first row of each interleaved run
    np.testing.assert_array_equal(inputs.x_prev[first], inputs.x_t[first])
    assert inputs.run_codes.tolist() == [0, 1] * 6


def test_previous_index_on_contiguous_runs():
    assert previous_index(np.array([0, 0, 0, 1, 1, 2])).tolist() == [0, 0, 1, 3, 3, 5]


def test_bad_frames_give_one_clear_error():
    frame = _two_runs()
    with pytest.raises(ValueError, match="input column 'fl_strut_force_N' missing"):
        make_inputs(frame.drop(columns=["fl_strut_force_N"]))
    with pytest.raises(ValueError, match="not in time order"):
        make_inputs(frame.iloc[::-1].reset_index(drop=True))
    broken = frame.copy()
    broken.loc[3, "rr_susp_vel_m_per_s"] = np.nan
    with pytest.raises(ValueError, match="'rr_susp_vel_m_per_s' is not finite at row 3"):
        make_inputs(broken)
    with pytest.raises(ValueError, match="target column 'fl_fz_N' missing"):
        make_inputs(frame.drop(columns=list(TARGETS)), require_targets=True)
    assert make_inputs(frame.drop(columns=list(TARGETS))).y is None


def test_standardizer_uses_training_statistics_and_round_trips():
    rng = np.random.default_rng(0)
    train = rng.normal(5.0, 2.0, (1000, 3)).astype(np.float32)
    train[:, 2] = 7.0  # a constant channel keeps scale 1
    s = Standardizer.fit(train)
    z = s.transform(train)
    np.testing.assert_allclose(z[:, :2].mean(axis=0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z[:, :2].std(axis=0), 1.0, atol=1e-5)
    assert s.scale[2] == 1.0 and np.all(z[:, 2] == 0.0)
    other = rng.normal(0.0, 1.0, (10, 3))
    np.testing.assert_allclose(s.transform(other), (other - s.mean) / s.scale, rtol=1e-6)
    back = Standardizer.from_state(s.state())
    np.testing.assert_array_equal(back.transform(other), s.transform(other))


def test_simulated_frames_have_the_dataset_columns(simulated_frames):
    train, val = simulated_frames
    spec = InputSpec()
    for frames in (train, val):
        assert list(frames.columns) == list(COLUMN_NAMES)  # a generated data set's run table
        assert set(spec.columns) | set(TARGETS) <= set(frames.columns)
        assert frames[list(TARGETS)].to_numpy().min() >= 0.0 and frames[list(TARGETS)].to_numpy().mean() > 1000.0
    assert set(train["vehicle"]) == {"compact", "midsize_sedan"}
    assert len(train) > 5000


def test_input_sets_are_sensor_channels_only():
    paper, full, no_cell = INPUT_SETS["paper"], INPUT_SETS["full"], INPUT_SETS["no-load-cell"]
    assert paper == PAPER_INPUTS and full[:len(paper)] == paper and set(full) == set(SENSORS) and len(full) == 49
    extra = set(full) - set(paper)
    assert extra == {"rack_pos_m", "vehicle_speed_m_per_s", *(f"{c}_wheel_speed_rad_per_s" for c in CORNERS),
                     *(f"imu_{k}_{a}_{u}" for k, u in (("acc", "m_per_s2"), ("gyro", "rad_per_s")) for a in "xyz")}
    assert no_cell == tuple(c for c in full if c not in STRUTS) and len(no_cell) == 45
    assert all(column(c).kind == "sensor" for cols in INPUT_SETS.values() for c in cols)
    with pytest.raises(ValueError, match="unknown input set 'gps'; valid: full, paper, no-load-cell"):
        input_columns("gps")


def test_the_cli_offers_exactly_the_input_sets():
    from benchmark.cli import INPUT_SET_NAMES

    assert INPUT_SET_NAMES == tuple(INPUT_SETS)


def _fit(name: str, inputs: str, train: pd.DataFrame, val: pd.DataFrame) -> estimators.Estimator:
    fields = {f.name for f in dataclasses.fields(estimators.get(name).config_class)}
    with torch_threads(1):
        return estimators.create(name, inputs=inputs, **{k: v for k, v in TINY.items() if k in fields}).fit(train, val)


def _garbage(frames: pd.DataFrame, keep: tuple[str, ...]) -> pd.DataFrame:
    """``frames`` with every numeric column but ``keep`` and the keys replaced by NaN."""
    out = frames.copy()
    for c in out.columns:
        if c not in keep and c not in KEYS and pd.api.types.is_float_dtype(out[c]):
            out[c] = np.nan
    return out


def _same(a: estimators.Prediction, b: estimators.Prediction) -> None:
    np.testing.assert_array_equal(a.mean, b.mean)
    assert (a.std is None) == (b.std is None)
    if a.std is not None:
        np.testing.assert_array_equal(a.std, b.std)


@pytest.mark.slow
@pytest.mark.parametrize("inputs", ["full", "no-load-cell"])
def test_every_estimator_reads_only_its_input_set(small_frames, inputs):
    """Predictions do not change when every column outside the input set (truth, clean twins, state and, without load
    cells, the strut forces) is NaN; training ignores the truth (beyond the targets), clean and state columns; the SLLM
    and the EKF, which need the strut forces, are not applicable without them."""
    train, val = small_frames
    sensors_and_targets = (*SENSORS, *TARGETS)
    needs_struts = set()
    for name in estimators.available():
        est = estimators.create(name, inputs=inputs)
        if any(c in est.required_channels for c in STRUTS):
            needs_struts.add(name)
        if inputs == "no-load-cell" and name in needs_struts:
            with pytest.raises(NotApplicableError, match=f"{name}: not applicable with inputs 'no-load-cell'"):
                _fit(name, inputs, train, val)
            continue
        fitted = _fit(name, inputs, train, val)
        frames = val.copy()
        reference = fitted.predict(frames)
        assert np.isfinite(reference.mean).all(), name
        _same(fitted.predict(_garbage(frames, input_columns(inputs))), reference)
        blind = _fit(name, inputs, _garbage(train, sensors_and_targets), _garbage(val, sensors_and_targets))
        _same(blind.predict(frames), reference)
    assert {"sllm", "ekf"} <= needs_struts
