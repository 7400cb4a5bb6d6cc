"""Suspension linkage-level model (SLLM, paper Section "Suspension Linkage-Level Modeling").

* kinematics: :func:`vehicle_model` -> per corner :class:`CornerModel` with ``poses(x_a, x_d)``
  (the paper's hardpoints as functions of rack travel and damper compression, by RSSR closures) and
  ``geometry(poses, contact)``;
* link forces: :func:`link_forces` (numpy, batched; :mod:`suspension_sim.sllm.torch` the same in
  torch) solves the knuckle and lower-arm equilibrium for the tire load and every link force;
* :func:`wheel_load`: estimation mode, the four tire loads from sensor channels alone
  (:mod:`suspension_sim.sllm.estimation`); :mod:`suspension_sim.sllm.fast` the same for one sample,
  compiled (online serving).
"""

from suspension_sim.sllm.equilibrium import CornerGeometry, CornerLoads, LinkForces
from suspension_sim.sllm.equilibrium import solve as link_forces
from suspension_sim.sllm.estimation import corner_inputs, wheel_load
from suspension_sim.sllm.model import CornerModel, VehicleModel, vehicle_model

__all__ = ["CornerGeometry", "CornerLoads", "CornerModel", "LinkForces", "VehicleModel", "corner_inputs", "link_forces",
           "vehicle_model", "wheel_load"]
