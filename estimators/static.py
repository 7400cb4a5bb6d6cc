"""Static-load predictor: the floor every estimator must beat.

Each wheel gets its vehicle's static load at rest from the schema's parameters (not the training
mean): half its axle load, ``R = g (m_s a + 2 m_u,rear L) / L`` on the rear axle and ``m g - R`` on
the front (:meth:`suspension_sim.vehicle.Vehicle.static_axle_loads_N`; m_s sprung mass, a its CG
behind the front axle, L wheelbase). It needs no
data, so it is defined for vehicles no training run has seen (the unseen-vehicle split) and does
not drift with the scenarios of the training set (aerodynamic load, mean load transfer). ``fit``
records the loads of the training vehicles; any other vehicle is read by name from
``suspension_sim/models/vehicles``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pandas as pd

from datagen.schema import RUN_KEY, VEHICLE_KEY
from estimators.base import Estimator, EstimatorConfig, Prediction, ProgressFn, register
from estimators.features import check_columns
from estimators.online import check_finite
from estimators.vehicles import vehicle


def schema_wheel_loads_N(vehicle_name: str) -> tuple[float, float, float, float]:
    """Static loads (N) of the wheels fl, fr, rl, rr of a vehicle, from its schema parameters (no simulation;
    :func:`scenarios.runner.static_wheel_loads_N` is the settled simulation's)."""
    front, rear = vehicle(vehicle_name).static_axle_loads_N()
    return (front / 2.0, front / 2.0, rear / 2.0, rear / 2.0)


@register
class StaticLoad(Estimator):
    """Predicts each wheel's static load (module docstring); deterministic."""

    name: ClassVar[str] = "static"
    config_class: ClassVar[type[EstimatorConfig]] = EstimatorConfig

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None) -> "StaticLoad":
        self.check_applicable()
        check_columns(train, (VEHICLE_KEY,), "key")
        self.loads_ = {str(v): schema_wheel_loads_N(str(v)) for v in pd.unique(train[VEHICLE_KEY])}
        return self

    def predict(self, frames: pd.DataFrame) -> Prediction:
        self._check_fitted()
        check_columns(frames, (VEHICLE_KEY,), "key")
        missing = frames[VEHICLE_KEY].isna().to_numpy()
        if missing.any():  # factorize would code them -1: the last vehicle's loads
            raise ValueError(f"frames: key column {VEHICLE_KEY!r} is missing at row {int(np.argmax(missing))} ({int(missing.sum())} rows)")
        codes, names = pd.factorize(frames[VEHICLE_KEY], sort=False)
        table = np.array([self.loads_.get(str(v)) or schema_wheel_loads_N(str(v)) for v in names], dtype=np.float64)
        return Prediction(table[codes].reshape(len(frames), 4))

    def _online(self) -> "StaticOnline":
        """The hook of :func:`estimators.online.online`: a table look-up per row."""
        return StaticOnline(self)

    def _state(self) -> dict[str, Any]:
        return {"loads": {k: list(v) for k, v in self.loads_.items()}}

    def _restore(self, state: dict[str, Any]) -> None:
        self.loads_ = {k: tuple(float(x) for x in v) for k, v in state["loads"].items()}


class StaticOnline:
    """The vehicle's static loads for every row (the sample's sensors checked finite, as any server does)."""

    def __init__(self, estimator: StaticLoad) -> None:
        self._est = estimator
        self._table: dict[str, np.ndarray] = {}

    def update(self, row: Any) -> tuple[np.ndarray, None]:
        check_finite(self._est.name, row)
        name = row.get(VEHICLE_KEY)
        if name is None or (isinstance(name, float) and np.isnan(name)):
            raise ValueError(f"{self._est.name} online: run {row.get(RUN_KEY)!r}: key column {VEHICLE_KEY!r} is missing")
        loads = self._table.get(str(name))
        if loads is None:
            loads = self._table[str(name)] = np.array(self._est.loads_.get(str(name)) or schema_wheel_loads_N(str(name)))
        return loads.copy(), None

    def reset(self, run_id: str | None = None) -> None:
        """Nothing to forget: the estimate does not depend on the run's past."""
