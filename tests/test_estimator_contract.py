"""The estimator contract (estimators.base), checked on every registered estimator, in the spirit of
scikit-learn's ``check_estimator``.

Each estimator is built with a fast budget (:func:`fast_config`: the fields its config has of
:data:`FAST`) and fitted once on the small shared frames of the real data pipeline. Checked: the
constructor only stores a config dataclass; predict, save and online raise ``NotFittedError``
before ``fit``; ``fit`` takes ``progress``, returns self and sets attributes ending in ``_``;
``predict`` gives a :class:`Prediction` of finite loads in N of the vehicles' static-load scale,
with a positive std of the same shape exactly when the estimator is probabilistic; save/load
gives identical predictions; ``online()`` reproduces ``predict`` row by row on interleaved runs
and after a run restarts, and refuses a non-finite sample without losing the run; a NaN input to
``predict`` is one clear ``ValueError``. What an estimator does beyond
the contract (its physics, accuracy, uncertainty) is tested in its own module.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import numpy as np
import pandas as pd
import pytest

import estimators
from datagen.schema import RUN_KEY, VEHICLE_KEY
from estimators.base import STOP_REASONS, Estimator, FitRecord, NotFittedError, Prediction, TrainingProgress
from estimators.static import schema_wheel_loads_N

pytestmark = pytest.mark.usefixtures("one_torch_thread")

NAMES = estimators.available()
# Budget settings applied to every config that has the field: one or two epochs of small networks.
FAST: dict[str, Any] = {
    "max_epochs": 2, "hidden": (16, 16), "predict_samples": 8, "val_samples": 2, "dpc_hidden": 16, "dpc_dim": 8,
    "window": 4, "hidden_size": 8, "samples_per_epoch": 1000, "strut_noise_grid": (1.0,),
}
# The online check on a deterministic variant where the estimator's own online server draws other samples
# than predict (DBPnet's local reparameterisation: the same predictive distribution, see test_dbpnet).
ONLINE_EXACT: dict[str, dict[str, Any]] = {"dbpnet": {"bayesian": False}, "dbpnet-cal": {"bayesian": False}}
NAN_COLUMN = {"static": VEHICLE_KEY}  # the static floor reads no sensor, only the vehicle
DEFAULT_NAN_COLUMN = "fl_strut_force_N"  # read by every estimator that reads the sensors


def fast_config(name: str, **overrides: Any) -> dict[str, Any]:
    fields = {f.name for f in dataclasses.fields(estimators.get(name).config_class)}
    return {**{k: v for k, v in FAST.items() if k in fields}, **overrides}


def _public_attributes(est: Estimator) -> set[str]:
    return {k for k in vars(est) if not k.startswith("_")}


@dataclasses.dataclass
class Fitted:
    est: Estimator
    returned: Any
    before: set[str]
    config_before: Any
    reports: list[Any]


@pytest.fixture(scope="module", params=NAMES)
def fitted(request, small_frames) -> Fitted:
    train, val = small_frames
    est = estimators.create(request.param, **fast_config(request.param))
    before, config = _public_attributes(est), est.config
    reports: list[Any] = []
    returned = est.fit(train, val, progress=reports.append)
    return Fitted(est, returned, before, config, reports)


def _stream(frames: pd.DataFrame, rows_per_run: int) -> pd.DataFrame:
    """The first rows of every run, interleaved row by row (each run in time order)."""
    head = frames.groupby(RUN_KEY, sort=False).head(rows_per_run)
    rank = head.groupby(RUN_KEY, sort=False).cumcount().to_numpy()
    return head.iloc[np.argsort(rank, kind="stable")].reset_index(drop=True)


@pytest.mark.parametrize("name", NAMES)
def test_constructor_stores_a_config_dataclass_and_nothing_else(name):
    cls = estimators.get(name)
    assert cls.name == name
    est = estimators.create(name, **fast_config(name, seed=3))
    assert isinstance(est, cls) and dataclasses.is_dataclass(est.config) and isinstance(est.config, cls.config_class)
    assert est.config == cls.config_class(**fast_config(name, seed=3))
    assert _public_attributes(est) == {"config"} and not est.fitted
    with pytest.raises(ValueError, match="unknown config field"):
        estimators.create(name, no_such_field=1)


@pytest.mark.parametrize("name", NAMES)
def test_predict_save_and_online_before_fit_raise_not_fitted(name, small_frames, tmp_path):
    est = estimators.create(name, **fast_config(name))
    with pytest.raises(NotFittedError, match="call fit"):
        est.predict(small_frames[1])
    with pytest.raises(NotFittedError):
        est.save(tmp_path / "model.pt")
    with pytest.raises(NotFittedError):
        est.online()
    assert not (tmp_path / "model.pt").exists()


def test_fit_returns_self_and_sets_trailing_underscore_attributes(fitted):
    est = fitted.est
    assert list(inspect.signature(type(est).fit).parameters)[:4] == ["self", "train", "val", "progress"]
    assert fitted.returned is est and est.fitted
    learned = _public_attributes(est) - fitted.before
    assert learned and all(k.endswith("_") for k in learned), sorted(learned)
    assert est.config == fitted.config_before  # fit leaves the config alone
    assert all(isinstance(r, TrainingProgress) and r.estimator == est.name for r in fitted.reports)
    record = est.fit_record_  # learned by epochs: one progress report per epoch of the record; else None
    assert record is None or (isinstance(record, FitRecord) and record.stop_reason in STOP_REASONS
                              and record.epochs == len(fitted.reports) and fitted.reports[-1].stopped == record.stop_reason)


def test_predict_gives_finite_loads_of_the_static_scale(fitted, small_frames):
    est, (_, val) = fitted.est, small_frames
    pred = est.predict(val)
    assert isinstance(pred, Prediction) and pred.mean.shape == (len(val), 4) and pred.mean.dtype == np.float64
    assert np.isfinite(pred.mean).all()
    static = np.array([schema_wheel_loads_N(v) for v in val[VEHICLE_KEY]])
    assert np.all(np.abs(pred.mean - static) < 1.5 * static)  # a few epochs: not accurate, but loads in N
    assert np.all(np.abs(pred.mean.mean(axis=0) - static.mean(axis=0)) < 0.5 * static.mean(axis=0))
    if est.probabilistic:
        assert pred.std is not None and pred.std.shape == pred.mean.shape
        assert np.isfinite(pred.std).all() and np.all(pred.std > 0.0)
    else:
        assert pred.std is None


def test_save_load_round_trip_gives_identical_predictions(fitted, small_frames, tmp_path):
    est, (_, val) = fitted.est, small_frames
    loaded = Estimator.load(est.save(tmp_path / f"{est.name}.pt"))
    assert type(loaded) is type(est) and loaded.config == est.config and loaded.fitted
    a, b = est.predict(val), loaded.predict(val)
    np.testing.assert_array_equal(a.mean, b.mean)
    if a.std is None:
        assert b.std is None
    else:
        np.testing.assert_array_equal(a.std, b.std)


def test_online_reproduces_batch_predict_row_by_row(fitted, small_frames):
    est, (train, val) = fitted.est, small_frames
    if est.name in ONLINE_EXACT:
        est = estimators.create(est.name, **fast_config(est.name, **ONLINE_EXACT[est.name])).fit(train, val)
    frames = _stream(val, 40)  # two runs, interleaved
    batch = est.predict(frames)
    server = est.online()
    rows = [server.update(row) for row in frames.to_dict("records")]
    np.testing.assert_allclose(np.stack([m for m, _ in rows]), batch.mean, rtol=1e-6, atol=1e-6)
    if batch.std is None:
        assert all(s is None for _, s in rows)
    else:
        np.testing.assert_allclose(np.stack([s for _, s in rows]), batch.std, rtol=1e-6, atol=1e-6)
    first = frames[RUN_KEY].iloc[0]
    server.reset(first)  # the run starts over; the other run keeps its state
    again = [server.update(row) for row in frames[frames[RUN_KEY] == first].to_dict("records")]
    np.testing.assert_allclose(np.stack([m for m, _ in again]), batch.mean[(frames[RUN_KEY] == first).to_numpy()],
                               rtol=1e-6, atol=1e-6)


def test_nan_input_to_predict_is_a_clear_value_error(fitted, small_frames):
    est, (_, val) = fitted.est, small_frames
    column = NAN_COLUMN.get(est.name, DEFAULT_NAN_COLUMN)
    broken = val.copy()
    broken[column] = broken[column].astype(object if column == VEHICLE_KEY else broken[column].dtype)
    broken.loc[7, column] = np.nan
    with pytest.raises(ValueError, match=r"not finite|non-finite|missing") as info:
        est.predict(broken)
    assert "\n" not in str(info.value) and "row 7" in str(info.value)


def test_online_refuses_a_non_finite_sample_and_keeps_the_run_state(fitted, small_frames):
    """A NaN or infinite sample is one clear error, and the run goes on as if it had never been sent
    (one NaN used to turn every later EKF output into NaN, and DBPnet answered NaN silently)."""
    est, (_, val) = fitted.est, small_frames
    run = val[RUN_KEY].iloc[0]
    rows = val[val[RUN_KEY] == run].head(20).to_dict("records")
    clean, dirty = est.online(), est.online()
    expected = [clean.update(r)[0] for r in rows[:10] + rows[11:]]
    got = [dirty.update(r)[0] for r in rows[:10]]
    for column, value in ((DEFAULT_NAN_COLUMN, float("nan")), ("time_s", float("inf"))):
        with pytest.raises(ValueError) as info:
            dirty.update({**rows[10], column: value})
        assert type(info.value).__name__ == "NonFiniteInputError"
        assert "\n" not in str(info.value) and f"run {run!r}" in str(info.value) and repr(column) in str(info.value)
    got += [dirty.update(r)[0] for r in rows[11:]]
    assert np.isfinite(np.stack(got)).all()
    np.testing.assert_allclose(np.stack(got), np.stack(expected), rtol=1e-9, atol=1e-9)
