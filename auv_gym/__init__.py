"""auv-safe-gym: the AUV of "Safe MPC-based Motion Planning of AUVs Using MHE-based
Approximate Robust Control Barrier Functions" as a Gymnasium environment.

``import auv_gym`` registers ``AUVObstacle-v0``.
"""

from gymnasium.envs.registration import register

from auv_gym.disturbances import (
    ConstantCurrent,
    Disturbance,
    NoDisturbance,
    SinusoidalDisturbance,
    make_disturbance,
)
from auv_gym.env import DT, AUVObstacleEnv, MapError, RewardWeights
from auv_gym.params import BLUEROV2_HEAVY, NPS_AUV_RESCALED, InputBounds, VehicleParams
from auv_gym.scenario import RandomLayout, Scenario, Sphere, make_scenario, random_scenario

__version__ = "0.1.0"

register(
    id="AUVObstacle-v0",
    entry_point="auv_gym.env:AUVObstacleEnv",
    max_episode_steps=2400,  # the default scenario's 120 s at 0.05 s
)

__all__ = [
    "AUVObstacleEnv",
    "BLUEROV2_HEAVY",
    "ConstantCurrent",
    "DT",
    "Disturbance",
    "InputBounds",
    "MapError",
    "NPS_AUV_RESCALED",
    "NoDisturbance",
    "RandomLayout",
    "RewardWeights",
    "Scenario",
    "SinusoidalDisturbance",
    "Sphere",
    "VehicleParams",
    "make_disturbance",
    "make_scenario",
    "random_scenario",
]
