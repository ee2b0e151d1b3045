"""sim2real: drive MuJoCo TurtleBot4-like robots through the Switch grid, and record it with Rerun.

The grid env (``gvdn.Switch``) is the source of truth; this package turns each grid step into
waypoints for differential-drive robots in a lab replica, checks timing and collisions, and
writes a Rerun recording. Entry point: the ``rollout-physics`` command (``sim2real.cli``).
"""

import importlib
from typing import Any

_EXPORTS = {
    "DriveLimits": "sim2real.controller",
    "WaypointConfig": "sim2real.controller",
    "WaypointController": "sim2real.controller",
    "Lab": "sim2real.lab",
    "LabConfig": "sim2real.lab",
    "build_lab_spec": "sim2real.lab",
    "build_robot_spec": "sim2real.lab",
    "GridLayout": "gvdn_lab.layout",
    "MapFrame": "gvdn_lab.layout",
    "load_layout": "sim2real.layout",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """The names above, imported on first use: ``import sim2real.executor`` (the lab side) must not pull in
    MuJoCo through this package's ``__init__``."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'sim2real' has no attribute {name!r}")
