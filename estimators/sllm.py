"""SLLM: the pure-physics wheel-load estimator, the suspension linkage-level model in estimation mode.

Every wheel load comes from that sample's sensor channels and the vehicle's parameters alone
(:mod:`suspension_sim.sllm.estimation`: RSSR kinematics from rack and damper travel, the knuckle and
lower-arm equilibrium with the measured strut force, tire forces in proportion to the load by the
IMU's friction ratios), evaluated as the physics term f(x; lambda) of :mod:`estimators.physics`.
Nothing is learned: ``fit`` checks the channels and records the training vehicles; any vehicle in
``suspension_sim/models/vehicles`` can be predicted. It needs rack, IMU, vehicle and wheel speeds and the strut
forces, so it is not applicable to the ``paper`` and ``no-load-cell`` input sets. ``clean_channels`` reads the
noise-free twins instead of the sensor readings (a diagnostic of the model without sensor errors, outside the
input contract; never set by the benchmark).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from datagen.schema import RUN_KEY, VEHICLE_KEY, clean_name
from estimators.base import Estimator, EstimatorConfig, Prediction, ProgressFn, register
from estimators.features import check_columns
from estimators.online import RowReader
from estimators.physics import PhysicsUndefinedError, physics_loads
from estimators.vehicles import vehicle as named_vehicle
from suspension_sim.sllm.estimation import CHANNELS
from suspension_sim.sllm.fast import FastSLLM


@dataclass(frozen=True)
class SLLMConfig(EstimatorConfig):
    clean_channels: bool = False  # read the ``*_clean_*`` twins (no sensor errors)


@register
class SLLMEstimator(Estimator):
    """Suspension linkage-level model, estimation mode (module docstring); deterministic."""

    name: ClassVar[str] = "sllm"
    config_class: ClassVar[type[EstimatorConfig]] = SLLMConfig
    required_channels: ClassVar[tuple[str, ...]] = CHANNELS  # every channel of the estimation mode, strut forces included

    def _columns(self) -> tuple[str, ...]:
        return tuple(clean_name(c) for c in CHANNELS) if self.config.clean_channels else CHANNELS

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None) -> "SLLMEstimator":
        self.check_applicable()
        check_columns(train, (VEHICLE_KEY, *self._columns()), "input")
        self.vehicles_ = tuple(sorted(str(v) for v in pd.unique(train[VEHICLE_KEY])))
        return self

    def predict(self, frames: pd.DataFrame) -> Prediction:
        self._check_fitted()
        columns = self._columns()
        check_columns(frames, (VEHICLE_KEY, *columns), "input")
        channels = frames[[VEHICLE_KEY, *columns]].set_axis([VEHICLE_KEY, *CHANNELS], axis=1)
        return Prediction(physics_loads(channels))

    def _online(self) -> "SLLMOnline":
        """The hook of :func:`estimators.online.online`: the numpy SLLM on one row, no DataFrame or torch."""
        return SLLMOnline(self.name, self._columns())

    def _state(self) -> dict[str, Any]:
        return {"vehicles": list(self.vehicles_)}

    def _restore(self, state: dict[str, Any]) -> None:
        self.vehicles_ = tuple(state["vehicles"])


class SLLMOnline:
    """One row through the compiled one-sample SLLM (:mod:`suspension_sim.sllm.fast`, the equations of
    :func:`suspension_sim.sllm.estimation.wheel_load`): the channels read into a float64 buffer, each vehicle's
    parameters packed once; ``predict`` evaluates the same equations in torch."""

    def __init__(self, who: str, columns: Sequence[str] = CHANNELS) -> None:
        """``who`` names the serving estimator in errors; ``columns``: the row's columns of :data:`CHANNELS`, in its order."""
        self._name = who
        self._reader = RowReader(who, columns, np.float64)
        self._models: dict[str, FastSLLM] = {}

    def loads(self, row: Any) -> np.ndarray:
        """The SLLM's loads (4,) in N of this row (read and checked); the caller owns the array."""
        channels = self._reader.read(row)
        name = str(row[VEHICLE_KEY])
        model = self._models.get(name)
        if model is None:
            try:
                model = self._models[name] = FastSLLM(named_vehicle(name))
            except (OSError, ValueError) as exc:
                raise PhysicsUndefinedError(f"{self._name} online: run {row.get(RUN_KEY)!r}: vehicle {name!r}: {exc}") from None
        fz = model.wheel_load(channels)
        if not np.isfinite(fz).all():
            raise PhysicsUndefinedError(f"{self._name} online: run {row.get(RUN_KEY)!r}: non-finite wheel load "
                                        "(a linkage that cannot close at these inputs)")
        return fz

    def update(self, row: Any) -> tuple[np.ndarray, None]:
        return self.loads(row), None

    def reset(self, run_id: str | None = None) -> None:
        """Nothing to forget: every estimate reads its own sample only."""
