"""The paper's safety layer in CasADi: CBF variants, the MHE of eq. (29), the safe MPC of
eq. (30), and :class:`SafetyFilter`, a Gymnasium wrapper that projects actions onto the safe
set; :class:`VectorSafetyFilter` filters a vector env's envs in one compiled call."""

from safety.cbf import CBFSpec, cbf_row, dcbf_row, kappa, rcbf_row, safety_function
from safety.compiled.vector import VectorSafetyFilter
from safety.controller import ControlStep, SafetyController, Task
from safety.filter import SafetyFilter
from safety.mhe import MHE, MHEConfig, MHEEstimate
from safety.mpc import MPCConfig, MPCProblem, MPCSolution, ProblemSpec, SafeMPC

__all__ = [
    "CBFSpec",
    "ControlStep",
    "MHE",
    "MHEConfig",
    "MHEEstimate",
    "MPCConfig",
    "MPCProblem",
    "MPCSolution",
    "ProblemSpec",
    "SafeMPC",
    "SafetyController",
    "SafetyFilter",
    "Task",
    "VectorSafetyFilter",
    "cbf_row",
    "dcbf_row",
    "kappa",
    "rcbf_row",
    "safety_function",
]
