"""Wheel-load estimators behind one protocol (:mod:`estimators.base`) and one registry.

``estimators.available()`` lists them in the paper's table order (EKF, LSTM, B-PINN, A-PINN, PINN,
DBPnet) after the two physics references (static load, SLLM), then the baselines beyond the paper:
``sllm-residual`` (SLLM plus a learned correction, the grey-box baseline) and DBPnet-Cal (DBPnet with
an aleatoric head, calibrated); ``estimators.create(name, **config)`` builds one.
"""

from estimators.base import Estimator, EstimatorConfig, NotApplicableError, NotFittedError, Prediction, available, create, get, register

# Importing a built-in module registers its class; the import order is the registry's (the paper's table) order.
# isort: off
from estimators import static, sllm, ekf, lstm, bpinn, apinn, pinn, dbpnet, sllm_residual, dbpnet_cal  # noqa: F401
# isort: on

__all__ = ["Estimator", "EstimatorConfig", "NotApplicableError", "NotFittedError", "Prediction", "available", "create", "get", "register"]
