"""Rerun recording of a rollout: the grid layer (2D), the physics layer (3D), time series, safety, events.

Timelines: ``grid_step`` (sequence) and ``sim_time`` (duration, seconds of simulated time); the
default blueprint opens on ``sim_time``. The "Safety" tab plots each robot pair's and each
robot's wall clearance (true poses, real shell) against the ``min_clearance`` line, and
``safety/*`` holds the labelled contact and clearance intervals and each robot's waits (whom it
waited for). ``network`` is the relational network itself, as a graph and as text.
Everything is buffered in memory during the rollout (physics samples at ``record_rate`` as the
plain arrays ``Lab.robot_state`` gives, grid steps and events as small records) and written once
at the end as columns (``send_columns``): no Rerun stream or writer thread competes with the
simulation while it runs, and what is derived (forward speeds, clearances) is computed for all
samples at once (each layer is one function of ``sim2real.rerun_layers``).
Quaternions are x, y, z, w (Rerun's order).
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from gvdn.checkpoint import check_output_file
from gvdn.errors import GvdnError
from gvdn.relational import RelationalNetwork
from gvdn.switch import AGENT_NAMES
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE
from gvdn_lab.layout import GridLayout
from sim2real.lab import forward_speed, quat_yaw, robot_outline
from sim2real.rerun_layers import (
    SIM_TIME,
    log_network,
    log_scene,
    send_clearances,
    send_contacts,
    send_findings,
    send_grid,
    send_log,
    send_physics,
)
from sim2real.safety import Interval

APP_ID = "gvdn_sim2real"
SAMPLE_ARRAYS = ("position", "quat", "velocity", "yaw_rate", "wheels")
"""The arrays of a recording sample (``Recorder.sample``'s keywords, ``Lab.robot_state``'s keys)."""


def planar_quat(yaw: np.ndarray) -> np.ndarray:
    """x, y, z, w quaternions (..., 4) of headings ``yaw`` (...) about the vertical."""
    half = np.asarray(yaw, dtype=float) / 2
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def viewer_hint(path: str | os.PathLike[str]) -> str:
    """How to open a recording on this machine: Rerun's native viewer where there is a display, its web
    viewer (served to a browser) on a Linux machine without one (over SSH, say)."""
    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if headless:
        return f"no display here: rerun --web-viewer {path} (then open http://localhost:9090)"
    return f"open it with: rerun {path}"


def default_blueprint(layout: GridLayout | None = None, *, end: float | None = None) -> rrb.Blueprint:
    """Opens on the answer: the verdict beside the grid (as executed) and the 3D lab seen whole from above at an
    angle; under them the event logs, the network, and the Safety tab first (clearances zoomed on the threshold,
    the findings as signals, the whole run's time range)."""
    lo, hi = (np.array([0.0, -2.4]), np.array([5.6, 0.0])) if layout is None else layout.extent()
    mid, size = (lo + hi) / 2, float(np.max(hi - lo))
    eye = rrb.EyeControls3D(position=[mid[0], mid[1] - 0.9 * size, 0.8 * size], look_target=[mid[0], mid[1], 0.0],
                            eye_up=[0.0, 0.0, 1.0])
    whole = rrb.VisibleTimeRange(SIM_TIME, start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.infinite())

    def plot(origin: str, name: str, y: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=[whole],
                                  axis_y=rrb.ScalarAxis(range=y) if y else None,
                                  plot_legend=rrb.PlotLegend(visible=True))

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TextDocumentView(origin="/verdict", name="Verdict"),
                rrb.Spatial2DView(origin="/grid", name="Grid as executed (halos: the plan)"),
                rrb.Spatial3DView(origin="/world", name="Lab (physics)", eye_controls=eye),
                column_shares=[2, 3, 4],
            ),
            rrb.Horizontal(
                rrb.Tabs(
                    rrb.TextLogView(origin="/safety", name="Safety events"),
                    rrb.TextLogView(origin="/events", name="Events"),
                    rrb.TextDocumentView(origin="/network_table", name="Network (weights)"),
                    rrb.GraphView(origin="/network", name="Network (graph)"),
                ),
                rrb.Tabs(
                    rrb.Vertical(
                        plot("/plots/clearance/robots", "Robot-robot clearance (m)", (0.0, 0.6)),
                        plot("/plots/clearance/walls", "Robot-wall clearance (m)", (0.0, 0.4)),
                        plot("/plots/findings", "Findings (1: contact or clearance below the threshold)",
                             (-0.1, 1.1)),
                        name="Safety",
                    ),
                    plot("/plots/linear_velocity", "Linear velocity (m/s)"),
                    plot("/plots/angular_velocity", "Angular velocity (rad/s)"),
                    plot("/plots/wheel_speed", "Wheel speeds (rad/s)"),
                    plot("/plots/min_distance", "Min robot distance (m)"),
                    plot("/plots/step_duration", "Grid step duration (s)"),
                ),
                column_shares=[2, 3],
            ),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=SIM_TIME, state="collapsed"),
        collapse_panels=True,
    )


def move_events(moves: Sequence[Any]) -> list[tuple[float, int, str, str]]:
    """The event log's lines for the executed moves: each release and each arrival (t, step, text, level)."""
    rows = []
    for m in moves:
        if m.released is not None:
            rows.append((m.released, m.step, f"{m.released:7.2f} s: {m.robot} released {tuple(m.src)} -> "
                         f"{tuple(m.dst)} (step {m.step})", "INFO"))
        if m.done is not None:
            rows.append((m.done, m.step, f"{m.done:7.2f} s: {m.robot} in {tuple(m.dst)} (step {m.step})", "INFO"))
    return rows


class Recorder:
    """Buffers one rollout and writes it as one ``.rrd`` in ``close``; implements the rollout's ``Hooks``.

    ``radius`` (m): the robots' shell for the clearance plots (None: ``robot_outline``'s, the lab's hull). The file
    has a sink of its own: a live view is fed from it once written (``sim2real.live``).
    """

    def __init__(self, path: str | Path, *, layout: GridLayout, n_agents: int, name: str = "rollout",
                 network: RelationalNetwork | None = None, min_clearance: float = DEFAULT_MIN_CLEARANCE,
                 radius: float | None = None) -> None:
        self.path = Path(path)
        self.network, self.min_clearance = network, min_clearance
        self.radius = robot_outline()[0] if radius is None else radius
        self.names = AGENT_NAMES[:n_agents]
        self.layout = layout
        self.name = name
        # samples: time, grid step, and ``sample``'s arrays in the order of SAMPLE_ARRAYS
        self._t: list[float] = []
        self._k: list[int] = []
        self._rows: list[tuple[np.ndarray | None, ...]] = []
        # grid steps (logged at the step's start) and step ends
        self._grid: list[dict] = []
        self._moves: list = []  # the executed moves (``sim2real.report.MoveRecord``)
        self._findings: list[tuple[str, str, float, float]] = []  # (contact or clearance, who, start, end)
        self.verdict_text: str | None = None  # the verdict document (markdown), set before ``close``
        self._ends: list[dict] = []
        self._trail_upto: list[int] = []
        # events and contacts: (t, step, ...)
        self._events: list[tuple[float, int, str, str]] = []
        self._contacts: list[tuple[float, int, np.ndarray]] = []
        self._safety: list[tuple[float, int, str, str]] = []  # (t, step, text, level)

    # --- hooks called by the rollout (cheap: appends only) ------------------------------------------
    def sample(self, *, t: float, step: int, position: np.ndarray, quat: np.ndarray,
               velocity: np.ndarray | None = None, yaw_rate: np.ndarray | None = None,
               wheels: np.ndarray | None = None) -> None:
        """Keep one sample of the robots (arrays kept as given: pass fresh ones): ``position`` (n, 3) world m,
        ``quat`` (n, 4) x, y, z, w, and when simulated the world ``velocity`` (n, 2) vx, vy (m/s), ``yaw_rate``
        (n,) (rad/s) and ``wheels`` (n, 2) left, right (rad/s). Appends only: ``close`` derives the rest."""
        self._t.append(t)
        self._k.append(step)
        self._rows.append((position, quat, velocity, yaw_rate, wheels))

    def grid_step(self, *, t: float, step: int, before: list, after: list, actions: np.ndarray,
                  blocked: list[int], targets: np.ndarray) -> None:
        """Keep one grid step: cells before/after, actions, blocked agents, waypoint targets (n, 2)."""
        self._grid.append({"t": t, "k": step, "before": list(before), "after": list(after),
                           "actions": np.asarray(actions).copy(), "blocked": list(blocked),
                           "targets": np.asarray(targets, dtype=float).copy()})

    def step_done(self, *, t: float, record) -> None:
        """Keep a finished grid step's end time and duration (the step-duration plot and the trails)."""
        self._ends.append({"t": t, "k": record.step, "duration": record.duration})
        self._trail_upto.append(int(np.searchsorted(np.asarray(self._t), t, side="right")))

    def interval(self, *, what: str, interval: Interval) -> None:
        """Keep a contact or clearance interval: a labelled line at its start and one at its end, and a signal."""
        iv = interval
        self._findings.append((what, "-".join(iv.who), iv.start, iv.end))
        step = iv.steps[0] if iv.steps else 0
        text = iv.describe(what)
        self._safety.append((iv.start, step, f"{what.upper()} BEGINS: {text}", "ERROR"))
        self._safety.append((iv.end, iv.steps[-1] if iv.steps else step, f"{what} ends: {' & '.join(iv.who)} "
                             f"after {iv.end - iv.start:.2f} s", "WARN"))

    def wait(self, *, robot: str, start: float, end: float, step: int, reason: str) -> None:
        """Keep a robot's wait before its move of grid step ``step``: whom it waited for (the graph's edges)."""
        self._safety.append((start, step, f"{robot} waits ({reason})", "INFO"))
        self._safety.append((end, step, f"{robot} goes after {end - start:.2f} s", "INFO"))

    def move(self, *, record) -> None:
        """Keep one executed move (the grid layer draws agents where the run has them)."""
        self._moves.append(record)

    def event(self, *, t: float, step: int, text: str, level: str) -> None:
        """Keep one line of the event log (``level``: INFO, WARN, ERROR)."""
        self._events.append((t, step, text, level))

    def contact(self, *, t: float, step: int, position: np.ndarray) -> None:
        """Keep one contact point (3,) for the 3D view."""
        self._contacts.append((t, step, np.asarray(position, dtype=float).copy()))

    # --- writing ------------------------------------------------------------------------------------
    def close(self) -> None:
        """Write the whole recording: static scene, then every layer as columns.

        The file is written next to ``path`` under a temporary name and moved into place when
        complete, so a failure never leaves a partial or empty ``.rrd`` behind.
        """
        check_output_file(self.path)  # a link, a device or a FIFO is refused, never replaced
        try:
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp")
        except OSError as exc:
            raise GvdnError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        os.close(fd)
        try:
            rec = rr.RecordingStream(APP_ID, send_properties=True)
            rec.set_sinks(rr.FileSink(tmp), default_blueprint=default_blueprint(self.layout))
            if self.verdict_text is not None:
                rec.log("verdict", rr.TextDocument(self.verdict_text, media_type=rr.MediaType.MARKDOWN), static=True)
            rec.send_recording_name(self.name)
            log_scene(rec, self.layout, self.names)
            if self.network is not None:
                log_network(rec, self.network, self.names)
            send_grid(rec, self._grid, self.names, self._moves)
            st = self.samples()
            send_physics(rec, st, self.names, ends=self._ends, trail_upto=self._trail_upto)
            if st is not None:
                send_clearances(rec, st, self.names, layout=self.layout, radius=self.radius,
                                min_clearance=self.min_clearance)
            send_log(rec, "safety", sorted(self._safety, key=lambda r: r[0]))
            send_log(rec, "events", sorted([*self._events, *move_events(self._moves)], key=lambda r: r[0]))
            send_findings(rec, self._findings)
            send_contacts(rec, self._contacts)
            self.extra_layers(rec)
            rec.flush()
            rec.disconnect()
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would hide the recording from the rest of the lab
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def extra_layers(self, rec: rr.RecordingStream) -> None:
        """Hook for subclasses (``sim2real.compare``): more layers, written after the others, before the file closes."""

    def samples(self) -> dict[str, np.ndarray] | None:
        """Every sample stacked: ``t`` (T,), ``step`` (T,), ``sample``'s arrays (T, n, ...) and the derived
        ``yaw`` (T, n), plus ``forward`` speed (T, n) when velocities were given; None without samples."""
        if not self._t:
            return None
        st = {key: np.stack(column) for key, column in zip(SAMPLE_ARRAYS, zip(*self._rows, strict=True), strict=True)
              if column[0] is not None}
        q = st["quat"]
        st["yaw"] = quat_yaw(w=q[..., 3], x=q[..., 0], y=q[..., 1], z=q[..., 2])
        if "velocity" in st:
            st["forward"] = forward_speed(velocity=st["velocity"], yaw=st["yaw"])
        return {"t": np.asarray(self._t, dtype=float), "step": np.asarray(self._k, dtype=np.int64), **st}
