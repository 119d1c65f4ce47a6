"""The paper's safety layer in CasADi: CBF variants, the MHE of eq. (29), the safe MPC of
eq. (30), and :class:`SafetyFilter`, a Gymnasium wrapper that projects actions onto the safe
set; :class:`VectorSafetyFilter` (Gymnasium) and :class:`VecSafetyFilter` (stable-baselines3)
filter a vector env's envs in one compiled call."""

from typing import Any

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
    "VecSafetyFilter",
    "VectorSafetyFilter",
    "cbf_row",
    "dcbf_row",
    "kappa",
    "rcbf_row",
    "safety_function",
]


def __getattr__(name: str) -> Any:
    """``VecSafetyFilter`` is imported when first read: it needs stable-baselines3 (and
    through it torch), which the rest of the package does not."""
    if name == "VecSafetyFilter":
        from safety.compiled.sb3 import VecSafetyFilter

        return VecSafetyFilter
    raise AttributeError(f"module 'safety' has no attribute {name!r}")
