"""What the operator sees of a lab run in Rerun, live, where rerun-sdk is importable on the lab's machine: the
robots where they report themselves (the entity paths and views of a simulated run's recording:
``world/robots/<name>``, ``grid/agents``, ``events``, ``plots/clearance/robots/<pair>``), streamed to a viewer
(``--connect``) or served to a browser from the runner (``--serve``). Without rerun-sdk the runner prints one
status line per robot as it changes, and nothing else is needed.

The view never holds the robots up: Rerun runs in a process of its own (``view_process``), fed through a pipe by
a writer thread that drops what a slow or dead viewer cannot take (a viewer that accepts a connection and never
answers would block Rerun's calls, and the process at exit). The runner only queues lines; on its way out it
gives the view ``CLOSE_TIMEOUT`` s to send what it has, then stops it. A bad URL, an absent viewer or a taken
port is refused before the run (``check_live``).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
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


CLOSE_TIMEOUT = 3.0
"""s the view process has, when the run ends, to send what it holds before it is stopped."""
WEB_PORT, GRPC_PORT = 9090, 9876


def check_live(connect: str | None, serve: bool) -> None:
    """Before the run: rerun-sdk importable, ``connect`` a Rerun URL where something listens, ``serve``'s ports free;
    else one ``GvdnError`` line."""
    import importlib.util
    import socket
    from urllib.parse import urlsplit

    if importlib.util.find_spec("rerun") is None:
        import_rerun()
    if connect is not None:
        parts = urlsplit(connect)
        try:
            port = parts.port
        except ValueError:
            port = None
        if not connect.startswith(("rerun://", "rerun+http://", "rerun+https://")) or not parts.hostname or not port:
            raise GvdnError(f"--connect takes a Rerun gRPC URL such as {DEFAULT_URL}, got {connect!r:.80}")
        try:
            with socket.create_connection((parts.hostname, port), timeout=2.0):
                pass
        except OSError as exc:
            raise GvdnError(f"no Rerun viewer answers at {connect} ({exc.strerror or exc}): start one (rerun) or "
                            "drop --connect") from None
    if serve:
        for number in (GRPC_PORT, WEB_PORT):
            with socket.socket() as s:
                try:
                    s.bind(("0.0.0.0", number))
                except OSError:
                    raise GvdnError(f"--serve needs port {number}, which another program holds") from None


def serve_here() -> tuple[Any, str]:
    """Start Rerun's server and web viewer bound to 127.0.0.1 (``rerun --serve-web --bind``), print the URL that opens
    the run in a browser; the server process and the gRPC URL to stream to."""
    import shutil
    import socket
    import subprocess
    import sys
    import time
    from urllib.parse import quote

    binary = Path(sys.executable).parent / "rerun"
    rerun = str(binary) if binary.is_file() else shutil.which("rerun")
    if rerun is None:
        raise GvdnError("--serve needs Rerun's viewer (rerun) on this machine: pip install rerun-sdk")
    server = subprocess.Popen([rerun, "--serve-web", "--bind", "127.0.0.1", "--port", str(GRPC_PORT),
                               "--web-viewer-port", str(WEB_PORT)], stdin=subprocess.DEVNULL,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and server.poll() is None:
        try:
            with socket.create_connection(("127.0.0.1", WEB_PORT), timeout=1.0):
                break
        except OSError:
            time.sleep(0.1)
    if server.poll() is not None:
        raise GvdnError(f"Rerun's server could not start (ports {GRPC_PORT} and {WEB_PORT})")
    url = f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy"
    print(f"live view: http://localhost:{WEB_PORT}/?url={quote(url, safe='')} (this machine only)", flush=True)
    return server, url


class LiveView:
    """The runner's side of the live view: a process of its own (``view_process``) fed through a pipe."""

    def __init__(self, schedule_file: Path, robots: Sequence[str], *, connect: str | None = None,
                 serve: bool = False) -> None:
        import json
        import subprocess
        import sys

        from gvdn_lab.terminal import Terminal

        self.json = json
        self.server = None
        if serve:  # Rerun's own server, on this machine only (the SDK's servers listen on every interface)
            self.server, connect = serve_here()
        here = str(Path(__file__).resolve().parent.parent)
        code = f"import sys; sys.path.insert(0, {here!r}); from gvdn_lab.live import view_process; view_process()"
        args = [sys.executable, "-B", "-c", code, str(schedule_file), connect or ""]
        # a session of its own: the operator's Ctrl-C and Ctrl-Z are the runner's, which then closes the view
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=None, stderr=subprocess.DEVNULL,
                                     start_new_session=True)
        self.pipe = Terminal(self.proc.stdin.fileno())
        self.robots = list(robots)

    def poses(self, t: float, poses: Mapping[str, tuple[float, float, float]]) -> None:
        self.pipe.say(self.json.dumps({"t": t, "poses": {k: [float(v) for v in p] for k, p in poses.items()}}))

    def event(self, t: float, level: str, text: str) -> None:
        self.pipe.say(self.json.dumps({"t": t, "level": level, "text": text}))

    def close(self) -> None:
        import subprocess

        self.pipe.close(timeout=CLOSE_TIMEOUT)
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=CLOSE_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.server is not None:
            import signal

            self.server.send_signal(signal.SIGINT)  # how Rerun's server stops; then harder
            try:
                self.server.wait(timeout=CLOSE_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.server.kill()
                self.server.wait()


def view_process() -> None:
    """The view's own process: ``argv`` the schedule file and the URL to stream to; JSON lines on stdin."""
    import json
    import sys

    from gvdn_lab.executor import layout_of

    schedule_file, connect = sys.argv[1], sys.argv[2] or None
    with open(schedule_file, encoding="utf-8") as f:
        schedule = json.load(f)
    stream = _Stream(layout_of(schedule), list(schedule["robots"]), connect=connect)
    for line in sys.stdin:
        msg = json.loads(line)
        if "poses" in msg:
            stream.poses(msg["t"], {k: tuple(v) for k, v in msg["poses"].items()})
        else:
            stream.event(msg["t"], msg["level"], msg["text"])
    stream.close()  # the view lives as long as the run: the report and the log keep it


class _Stream:
    """Streams one lab run to the Rerun viewer or server at ``connect`` (the view process's side)."""

    def __init__(self, layout: GridLayout, robots: Sequence[str], *, connect: str | None = None) -> None:
        rr = self.rr = import_rerun()
        self.layout, self.robots = layout, list(robots)
        self.rec = rr.RecordingStream("gvdn_sim2real", recording_id=None)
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
        self.rec.flush(timeout_sec=CLOSE_TIMEOUT)
