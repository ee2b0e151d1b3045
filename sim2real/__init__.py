"""sim2real: drive MuJoCo TurtleBot4-like robots through the Switch grid, and record it with Rerun.

The grid env (``gvdn.Switch``) is the source of truth; this package turns each grid step into
waypoints for differential-drive robots in a lab replica, checks timing and collisions, and
writes a Rerun recording. Entry point: the ``rollout-physics`` command (``sim2real.cli``).
"""

from sim2real.controller import DriveLimits, WaypointConfig, WaypointController
from sim2real.lab import Lab, LabConfig, build_lab_spec, build_robot_spec
from sim2real.layout import GridLayout, MapFrame, load_layout

__all__ = [
    "DriveLimits",
    "GridLayout",
    "Lab",
    "LabConfig",
    "MapFrame",
    "WaypointConfig",
    "WaypointController",
    "build_lab_spec",
    "build_robot_spec",
    "load_layout",
]
