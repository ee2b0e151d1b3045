"""What the operator sees of a lab run in Rerun, live, where rerun-sdk is importable on the lab's machine: the
robots where they report themselves (the entity paths and views of a simulated run's recording:
``world/robots/<name>``, ``grid/agents``, ``events``, ``plots/clearance/robots/<pair>``), streamed to a viewer
(``--connect``) or served to a browser from the runner (``--serve``). Without rerun-sdk the runner prints one
status line per robot as it changes, and nothing else is needed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from gvdn_lab.errors import GvdnError
from gvdn_lab.facts import ROBOT_RADIUS
from gvdn_lab.grid import AGENT_NAMES, COLS, ROWS, is_open
from gvdn_lab.layout import GridLayout

DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
SIM_TIME = "sim_time"
HEIGHT = 0.351
"""m: the TurtleBot4's height, as a simulated run draws it."""
COLOURS = {"red": (230, 60, 50), "blue": (50, 110, 230), "green": (50, 170, 80), "yellow": (230, 190, 40)}


def import_rerun() -> Any:
    """rerun-sdk, or a one-line error saying the view needs it (the run itself does not)."""
    try:
        import rerun as rr
    except ImportError:
        raise GvdnError("the live view needs rerun-sdk on this machine (pip install rerun-sdk); without it the "
                        "status lines say the same") from None
    return rr


class LiveView:
    """Streams one lab run to Rerun: ``connect`` a viewer's URL, or ``serve`` the web viewer on ``web_port``."""

    def __init__(self, layout: GridLayout, robots: Sequence[str], *, connect: str | None = None,
                 serve: bool = False, web_port: int = 9090) -> None:
        rr = self.rr = import_rerun()
        self.layout, self.robots = layout, list(robots)
        self.rec = rr.RecordingStream("gvdn_sim2real", recording_id=None)
        if serve:
            url = self.rec.serve_grpc()
            rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=url)
            # Rerun's servers take no bind address: they listen on every interface of this machine
            print(f"live view: http://localhost:{web_port}/?url={url} (served on every interface of this machine: on "
                  "a shared network, use --connect to a viewer instead)", flush=True)
        else:
            self.rec.connect_grpc(connect or DEFAULT_URL)
        self.rec.send_recording_name("lab run")
        self._scene()

    def _scene(self) -> None:
        rr, rec = self.rr, self.rec
        cells = [(c, r) for r in range(ROWS) for c in range(COLS) if is_open(r, c)]
        rec.log("grid/cells", rr.Boxes2D(centers=cells, half_sizes=[[0.5, 0.5]] * len(cells),
                                         colors=[[200, 200, 190]]), static=True)
        world = [self.layout.cell_to_world(r, c) for c, r in cells]
        half = self.layout.cell_size / 2
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/cells", rr.Boxes3D(centers=[[x, y, -0.005] for x, y in world],
                                          half_sizes=[[half * 0.98, half * 0.98, 0.005]] * len(world),
                                          colors=[[200, 200, 190]], fill_mode="solid"), static=True)
        for name in self.robots:
            rec.log(f"world/robots/{name}/body", rr.Cylinders3D(lengths=[HEIGHT], radii=[ROBOT_RADIUS],
                                                                 centers=[[0, 0, HEIGHT / 2]], colors=[COLOURS[name]],
                                                                 fill_mode="solid", labels=[name]), static=True)
            rec.log(f"world/robots/{name}/heading", rr.Arrows3D(origins=[[0, 0, HEIGHT + 0.01]],
                                                                 vectors=[[0.25, 0, 0]]), static=True)

    def poses(self, t: float, poses: Mapping[str, tuple[float, float, float]]) -> None:
        """The robots' reported map-frame poses at run time ``t`` (s)."""
        rr, rec = self.rr, self.rec
        rec.set_time(SIM_TIME, duration=t)
        xy = {}
        for name, (x, y, yaw) in poses.items():
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
                continue
            wx, wy = self.layout.from_map(np.array([x, y]), name)
            world_yaw = yaw - math.radians(self.layout.frame(name).rotation_deg)
            xy[name] = (float(wx), float(wy))
            rec.log(f"world/robots/{name}", rr.Transform3D(
                translation=[wx, wy, 0.0], quaternion=[0, 0, math.sin(world_yaw / 2), math.cos(world_yaw / 2)]))
        if xy:
            cells = [self.layout.locate(*p, robot=n) for n, p in xy.items()]
            rec.log("grid/agents", rr.Points2D(positions=[(c, r) for r, c in cells],
                                               colors=[COLOURS[n] for n in xy], labels=[n[0].upper() for n in xy]))
        names = [n for n in AGENT_NAMES if n in xy]
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                gap = math.dist(xy[a], xy[b]) - 2 * ROBOT_RADIUS
                rec.log(f"plots/clearance/robots/{a}-{b}", rr.Scalars([gap]))

    def event(self, t: float, level: str, text: str) -> None:
        """One line of the run's event log."""
        self.rec.set_time(SIM_TIME, duration=t)
        self.rec.log("events", self.rr.TextLog(text, level=level))

    def close(self) -> None:
        self.rec.flush()
