"""Pictures of a scenario: the env's frames, a transparent layer for overlays, and figures.

* :class:`Renderer`, the default for ``render_mode="rgb_array"`` and ``"human"``: a top view
  (x-y) and a side view (x-z) of the whole scene, a close-up that follows the vehicle and
  cuts the spheres at its depth (so "inside the circle" means "inside the sphere"), and a
  panel with the time, the current and the clearance. The figure and its static artists are
  drawn once per scenario; each frame restores that background and draws only the moving
  artists (Agg blitting), a few milliseconds instead of a full redraw.
* :class:`OverlayLayer`: a transparent figure with the :class:`Renderer`'s axes and limits,
  for a wrapper to draw on the env's frames without the env knowing (the safety layer's
  overlay). :func:`frame_geometry` is the one place the limits come from, so the layer lines
  up with the frame pixel for pixel.
* :func:`plot_scene`: several labelled paths in a 3-D and a top view, for figures like the
  paper's Fig. 1.

Coordinates are NED (z down): the side view's and the 3-D view's z axes point down. Frames
use private :class:`matplotlib.figure.Figure` objects on Agg canvases and never touch
pyplot's global state; ``human`` mode opens a pyplot window when a display is available
(paced to the ``fps`` the env passes, its ``render_fps``) and otherwise draws silently.

One job per module:

* :mod:`~auv_gym.render.frame`: :class:`Snapshot` and :class:`Renderer`, the env's frames;
* :mod:`~auv_gym.render.layout`: the frame's size, the views' rectangles and limits;
* :mod:`~auv_gym.render.style`: the colours;
* :mod:`~auv_gym.render.overlay`: :class:`OverlayLayer`, :func:`blend`, :class:`Arrow`,
  :func:`circles_path`, :func:`rotate_to_earth`;
* :mod:`~auv_gym.render.text`: :class:`TextLayer`, the frames' changing text;
* :mod:`~auv_gym.render.labels`: :func:`place_labels`, labels that do not overlap;
* :mod:`~auv_gym.render.scene`: the scenario's static drawing and :func:`plot_scene`;
* :mod:`~auv_gym.render.window`: the ``human`` mode window.

The package reads the env's state only through a :class:`Snapshot` and its frame rate only
as an argument: it imports nothing of :mod:`auv_gym.env`.
"""

from auv_gym.render.frame import Renderer, Snapshot
from auv_gym.render.labels import place_labels
from auv_gym.render.layout import (
    CLOSE_UP_HALF_WIDTH,
    COMPASS_RANGE,
    ENV_PANEL_LINES,
    FRAME_DPI,
    FRAME_INCHES,
    GROWTH_STEP,
    PANEL_LINE_PX,
    TITLE_OVERLAY_X,
    VIEW_MARGIN,
    VIEW_RECTS,
    FrameGeometry,
    Limits,
    frame_geometry,
    panel_line,
    set_limits,
    sphere_slice,
)
from auv_gym.render.overlay import Arrow, OverlayLayer, blend, circles_path, rotate_to_earth
from auv_gym.render.scene import plot_scene
from auv_gym.render.style import (
    DISTURBANCE_COLOR,
    GOAL_COLOR,
    HIT_COLOR,
    OBSTACLE_COLOR,
    PATH_COLOR,
    START_COLOR,
    VEHICLE_COLOR,
)
from auv_gym.render.text import FastText, TextLayer

__all__ = [
    "CLOSE_UP_HALF_WIDTH",
    "COMPASS_RANGE",
    "DISTURBANCE_COLOR",
    "ENV_PANEL_LINES",
    "FRAME_DPI",
    "FRAME_INCHES",
    "GOAL_COLOR",
    "GROWTH_STEP",
    "HIT_COLOR",
    "OBSTACLE_COLOR",
    "PANEL_LINE_PX",
    "PATH_COLOR",
    "START_COLOR",
    "TITLE_OVERLAY_X",
    "VEHICLE_COLOR",
    "VIEW_MARGIN",
    "VIEW_RECTS",
    "Arrow",
    "FastText",
    "FrameGeometry",
    "Limits",
    "OverlayLayer",
    "Renderer",
    "Snapshot",
    "TextLayer",
    "blend",
    "circles_path",
    "frame_geometry",
    "panel_line",
    "place_labels",
    "plot_scene",
    "rotate_to_earth",
    "set_limits",
    "sphere_slice",
]
