"""The colours of the frames and figures: one per kind of thing drawn."""

OBSTACLE_COLOR = "tab:blue"
HIT_COLOR = "tab:red"  # an obstacle the vehicle has entered, and collision marks
PATH_COLOR = "tab:orange"
START_COLOR = "tab:green"  # A
GOAL_COLOR = "tab:purple"  # B and its tolerance
VEHICLE_COLOR = "black"
DISTURBANCE_COLOR = "tab:cyan"  # the current's force

__all__ = [
    "DISTURBANCE_COLOR",
    "GOAL_COLOR",
    "HIT_COLOR",
    "OBSTACLE_COLOR",
    "PATH_COLOR",
    "START_COLOR",
    "VEHICLE_COLOR",
]
