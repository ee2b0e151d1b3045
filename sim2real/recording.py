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
samples at once. A run on real robots (``sim2real.lab_run``) feeds reported poses
(``sample_poses``) instead: the same layers, less the wheel and velocity plots it cannot know.
Quaternions are x, y, z, w (Rerun's order).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from gvdn.checkpoint import check_output_file
from gvdn.errors import GvdnError
from gvdn.relational import RelationalNetwork
from gvdn.switch import ACTION_DELTAS, AGENT_NAMES, COLS, GOALS, ROWS, is_open
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE
from gvdn_lab.layout import GridLayout
from sim2real.lab import COLOURS, LabConfig, forward_speed, quat_yaw, robot_outline, scenery
from sim2real.safety import Interval, SafetyMonitor, lab_wall_rects

APP_ID = "gvdn_sim2real"
TRAIL_EVERY = 3
SIM_TIME, GRID_STEP = "sim_time", "grid_step"
SAMPLE_ARRAYS = ("position", "quat", "velocity", "yaw_rate", "wheels")
"""The arrays of a recording sample (``Recorder.sample``'s keywords, ``Lab.robot_state``'s keys)."""


def rgb(name: str, alpha: float = 1.0) -> list[int]:
    """A robot's colour as 8-bit RGBA."""
    r, g, b, _ = COLOURS[name]
    return [round(255 * r), round(255 * g), round(255 * b), round(255 * alpha)]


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


def default_blueprint() -> rrb.Blueprint:
    """Grid view, network and event log on the left; 3D lab view and the tabs of plots (Safety first) on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="/grid", name="Grid (source of truth)"),
                rrb.Tabs(
                    rrb.TextLogView(origin="/events", name="Events"),
                    rrb.TextLogView(origin="/safety", name="Safety events"),
                    rrb.GraphView(origin="/network", name="Relational network"),
                ),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", name="Lab (physics)"),
                rrb.Tabs(
                    rrb.Vertical(
                        rrb.TimeSeriesView(origin="/plots/clearance/robots", name="Robot-robot clearance (m)"),
                        rrb.TimeSeriesView(origin="/plots/clearance/walls", name="Robot-wall clearance (m)"),
                        name="Safety",
                    ),
                    rrb.TimeSeriesView(origin="/plots/linear_velocity", name="Linear velocity (m/s)"),
                    rrb.TimeSeriesView(origin="/plots/angular_velocity", name="Angular velocity (rad/s)"),
                    rrb.TimeSeriesView(origin="/plots/wheel_speed", name="Wheel speeds (rad/s)"),
                    rrb.TimeSeriesView(origin="/plots/min_distance", name="Min robot distance (m)"),
                    rrb.TimeSeriesView(origin="/plots/step_duration", name="Grid step duration (s)"),
                ),
                row_shares=[3, 2],
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=True,
    )


class Recorder:
    """Buffers one rollout and writes it as one ``.rrd`` in ``close``; implements the rollout's ``Hooks``.

    ``radius`` (m): the robots' shell for the clearance plots (None: ``robot_outline``'s, the lab's hull).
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
        self._colours = np.array([rgb(n) for n in self.names], dtype=np.uint8)
        # samples: time, grid step, and ``sample``'s arrays in the order of SAMPLE_ARRAYS
        self._t: list[float] = []
        self._k: list[int] = []
        self._rows: list[tuple[np.ndarray | None, ...]] = []
        # grid steps (logged at the step's start) and step ends
        self._grid: list[dict] = []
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
        if self._rows and (velocity is None) != (self._rows[0][2] is None):
            raise GvdnError("a recording holds simulated samples (with velocities) or reported poses, not both")
        self._t.append(t)
        self._k.append(step)
        self._rows.append((position, quat, velocity, yaw_rate, wheels))

    def sample_poses(self, *, t: float, step: int, poses: np.ndarray) -> None:
        """Keep reported world poses (n, 3) x, y (m), yaw (rad) of robots that have no physics (a lab run)."""
        poses = np.asarray(poses, dtype=float)
        self.sample(t=t, step=step, position=np.column_stack([poses[:, :2], np.zeros(len(poses))]),
                    quat=planar_quat(poses[:, 2]))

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
        """Keep a contact or clearance interval: a labelled line at its start and one at its end."""
        iv = interval
        step = iv.steps[0] if iv.steps else 0
        text = iv.describe(what)
        self._safety.append((iv.start, step, f"{what.upper()} BEGINS: {text}", "ERROR"))
        self._safety.append((iv.end, iv.steps[-1] if iv.steps else step, f"{what} ends: {' & '.join(iv.who)} "
                             f"after {iv.end - iv.start:.2f} s", "WARN"))

    def wait(self, *, robot: str, start: float, end: float, step: int, reason: str) -> None:
        """Keep a robot's wait before its move of grid step ``step``: whom it waited for (the graph's edges)."""
        self._safety.append((start, step, f"{robot} waits ({reason})", "INFO"))
        self._safety.append((end, step, f"{robot} goes after {end - start:.2f} s", "INFO"))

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
            rec.save(tmp, default_blueprint=default_blueprint())
            rec.send_recording_name(self.name)
            self._log_static(rec)
            self._log_network(rec)
            self._send_grid(rec)
            st = self.samples()
            self._send_physics(rec, st)
            self._send_safety(rec, st)
            self._send_events(rec)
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

    @staticmethod
    def _index(t: list[float] | np.ndarray, k: list[int] | np.ndarray) -> list[rr.TimeColumn]:
        return [rr.TimeColumn(SIM_TIME, duration=np.asarray(t, dtype=float)),
                rr.TimeColumn(GRID_STEP, sequence=np.asarray(k, dtype=np.int64))]

    def _log_network(self, rec: rr.RecordingStream) -> None:
        """The relational network: a graph (node = agent, edge i -> j with its weight) and the matrix as text."""
        net = self.network
        if net is None:
            return
        names = self.names[: net.n_agents]
        angle = np.linspace(np.pi / 2, np.pi / 2 + 2 * np.pi, len(names), endpoint=False)
        c = net.team_weights
        rec.log("network", rr.GraphNodes(node_ids=list(names), positions=np.column_stack([np.cos(angle),
                                                                                          -np.sin(angle)]) * 120,
                                         colors=[rgb(n) for n in names],
                                         labels=[f"{n} (c={c[i]:g})" for i, n in enumerate(names)]), static=True)
        w = net.weights
        edges = [(names[i], names[j]) for i in range(len(names)) for j in range(len(names)) if w[i, j] > 0 and i != j]
        rec.log("network", rr.GraphEdges(edges=edges, graph_type="directed"), static=True)
        rows = [f"| {names[i]} | " + " | ".join(f"{w[i, j]:g}" for j in range(len(names))) + " |"
                for i in range(len(names))]
        text = (f"# Relational network {net.label or ''}\n\nweights[i][j]: agent i is vested in agent j "
                "(self-loops on the diagonal); team weight c_j = sum_i w_ij.\n\n| i \\ j | "
                + " | ".join(names) + " |\n|" + "---|" * (len(names) + 1) + "\n" + "\n".join(rows)
                + "\n\nc = " + ", ".join(f"{n} {c[i]:g}" for i, n in enumerate(names)))
        rec.log("network_table", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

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

    def _send_safety(self, rec: rr.RecordingStream, st: dict[str, np.ndarray] | None) -> None:
        """Clearance per robot pair and per robot to the walls (true poses, real shell) with the threshold
        line, and the safety event log (contact and clearance intervals, waits)."""
        if st is not None:
            index = self._index(st["t"], st["step"])
            xy = st["position"][..., :2]  # (T, n, 2)
            monitor = SafetyMonitor(n=len(self.names), radius=self.radius, rects=lab_wall_rects(self.layout),
                                    min_clearance=self.min_clearance)
            pairs = list(zip(monitor.pi, monitor.pj, strict=True))
            clear = [monitor.clearances(p) for p in xy]
            pair = np.array([c[0] for c in clear]).reshape(len(clear), -1)
            wall = np.array([c[1] for c in clear])
            for p, (a, b) in enumerate(pairs):
                label = f"{self.names[a]}-{self.names[b]}"
                rec.log(f"plots/clearance/robots/{label}", rr.SeriesLines(names=[label], colors=[rgb(self.names[a])]),
                        static=True)
                rec.send_columns(f"plots/clearance/robots/{label}", indexes=index,
                                 columns=rr.Scalars.columns(scalars=pair[:, p]))
            for i, name in enumerate(self.names):
                rec.log(f"plots/clearance/walls/{name}", rr.SeriesLines(names=[name], colors=[rgb(name)]),
                        static=True)
                rec.send_columns(f"plots/clearance/walls/{name}", indexes=index,
                                 columns=rr.Scalars.columns(scalars=wall[:, i]))
            ends = self._index(st["t"][[0, -1]], st["step"][[0, -1]])
            for group in ("robots", "walls"):
                path = f"plots/clearance/{group}/threshold"
                rec.log(path, rr.SeriesLines(names=[f"min clearance {self.min_clearance:g} m"], colors=[[255, 0, 0]],
                                             widths=[2.0]), static=True)
                rec.send_columns(path, indexes=ends, columns=rr.Scalars.columns(scalars=[self.min_clearance] * 2))
        if self._safety:
            rows = sorted(self._safety, key=lambda r: r[0])
            t, k, text, level = zip(*rows, strict=True)
            rec.send_columns("safety", indexes=self._index(t, k),
                             columns=rr.TextLog.columns(text=list(text), level=list(level)))

    def _log_static(self, rec: rr.RecordingStream) -> None:
        layout = self.layout
        cells = [(r, c) for r in range(ROWS) for c in range(COLS)]
        open_cells = [(c, r) for r, c in cells if is_open(r, c)]
        walls = [(c, r) for r, c in cells if not is_open(r, c)]
        rec.log("grid/cells", rr.Boxes2D(centers=open_cells, half_sizes=[[0.5, 0.5]] * len(open_cells),
                                         colors=[[200, 200, 190]]), static=True)
        rec.log("grid/walls", rr.Boxes2D(centers=walls, half_sizes=[[0.5, 0.5]] * len(walls),
                                         colors=[[115, 84, 56]], labels=["wall"] * len(walls)), static=True)
        goals = [(GOALS[i][1], GOALS[i][0]) for i in range(len(self.names))]
        rec.log("grid/goals", rr.Boxes2D(centers=goals, half_sizes=[[0.4, 0.4]] * len(goals),
                                         colors=[rgb(n, 0.6) for n in self.names],
                                         labels=[f"{n} goal" for n in self.names]), static=True)
        lo, hi = layout.extent()
        mid = (lo + hi) / 2
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/floor", rr.Boxes3D(centers=[[mid[0], mid[1], -0.005]],
                                          half_sizes=[[(hi - lo)[0] / 2, (hi - lo)[1] / 2, 0.005]],
                                          colors=[[70, 70, 75]], fill_mode="solid"), static=True)
        blocks = scenery(LabConfig(n_robots=len(self.names), cell_size=layout.cell_size, origin=layout.origin))
        for entity, kinds, extra in (
                ("world/cells", ("tile",), {"colors": [[200, 200, 190]]}),
                ("world/walls", ("wall", "fence"), {"colors": [[115, 84, 56]]}),
                ("world/goals", ("goal",), {"colors": [rgb(n) for n in self.names],
                                            "labels": [f"{n} goal" for n in self.names]})):
            drawn = [b for b in blocks if b.kind in kinds]
            rec.log(entity, rr.Boxes3D(centers=[b.pos for b in drawn], half_sizes=[b.size for b in drawn],
                                       fill_mode="solid", **extra), static=True)
        radius, height = robot_outline()
        for name in self.names:
            rec.log(f"world/robots/{name}/body",
                    rr.Cylinders3D(lengths=[height], radii=[radius], centers=[[0, 0, height / 2]],
                                   colors=[rgb(name)], fill_mode="solid", labels=[name]), static=True)
            rec.log(f"world/robots/{name}/heading",
                    rr.Arrows3D(origins=[[0, 0, height + 0.01]], vectors=[[0.25, 0, 0]],
                                colors=[[255, 255, 255]]), static=True)
            for part in ("linear_velocity", "angular_velocity"):
                rec.log(f"plots/{part}/{name}", rr.SeriesLines(colors=[rgb(name)], names=[name]), static=True)
            for side, dark in (("left", 1.0), ("right", 0.55)):
                shade = [round(c * dark) for c in rgb(name)[:3]]
                rec.log(f"plots/wheel_speed/{name}/{side}", rr.SeriesLines(colors=[shade], names=[f"{name} {side}"]),
                        static=True)

    def _send_grid(self, rec: rr.RecordingStream) -> None:
        """Agents' cells, planned and blocked moves, and waypoint targets: one row per grid step."""
        if not self._grid:
            return
        n, rows = len(self.names), self._grid
        index = self._index([g["t"] for g in rows], [g["k"] for g in rows])
        agents = np.array([[(c, r) for r, c in g["after"]] for g in rows], dtype=float).reshape(-1, 2)
        rec.send_columns("grid/agents", indexes=index, columns=rr.Points2D.columns(
            positions=agents, colors=np.tile(self._colours, (len(rows), 1)),
            labels=[name[0].upper() for _ in rows for name in self.names]).partition([n] * len(rows)))
        origins, vectors, colours, lengths = [], [], [], []
        b_origins, b_vectors, b_labels, b_lengths = [], [], [], []
        for g in rows:
            moves = [i for i in range(n) if g["after"][i] != g["before"][i]]
            for i in moves:
                (r0, c0), (r1, c1) = g["before"][i], g["after"][i]
                origins.append((c0, r0))
                vectors.append((c1 - c0, r1 - r0))
                colours.append(self._colours[i])
            lengths.append(len(moves))
            for i in g["blocked"]:
                dr, dc = ACTION_DELTAS[int(g["actions"][i])]
                b_origins.append((g["before"][i][1], g["before"][i][0]))
                b_vectors.append((0.5 * dc, 0.5 * dr))
                b_labels.append(f"{self.names[i]} blocked")
            b_lengths.append(len(g["blocked"]))
        rec.send_columns("grid/moves", indexes=index, columns=rr.Arrows2D.columns(
            origins=np.array(origins, dtype=float).reshape(-1, 2),
            vectors=np.array(vectors, dtype=float).reshape(-1, 2),
            colors=np.array(colours, dtype=np.uint8).reshape(-1, 4)).partition(lengths))
        rec.send_columns("grid/blocked", indexes=index, columns=rr.Arrows2D.columns(
            origins=np.array(b_origins, dtype=float).reshape(-1, 2),
            vectors=np.array(b_vectors, dtype=float).reshape(-1, 2),
            colors=np.tile([[255, 40, 40, 255]], (len(b_labels), 1)).astype(np.uint8),
            labels=b_labels).partition(b_lengths))
        targets = np.concatenate([np.column_stack([g["targets"], np.full(n, 0.02)]) for g in rows])
        rec.send_columns("world/targets", indexes=index, columns=rr.Points3D.columns(
            positions=targets, colors=np.tile(self._colours, (len(rows), 1))).partition([n] * len(rows)))

    def _send_physics(self, rec: rr.RecordingStream, st: dict[str, np.ndarray] | None) -> None:
        """Robot transforms, trails and the time series (less the velocity plots for reported poses)."""
        if st is not None:
            index = self._index(st["t"], st["step"])
            pos, quat = st["position"], st["quat"]
            for i, name in enumerate(self.names):
                rec.send_columns(f"world/robots/{name}", indexes=index, columns=rr.Transform3D.columns(
                    translation=pos[:, i], quaternion=quat[:, i]))
                if "forward" not in st:
                    continue
                rec.send_columns(f"plots/linear_velocity/{name}", indexes=index,
                                 columns=rr.Scalars.columns(scalars=st["forward"][:, i]))
                rec.send_columns(f"plots/angular_velocity/{name}", indexes=index,
                                 columns=rr.Scalars.columns(scalars=st["yaw_rate"][:, i]))
                for s, side in enumerate(("left", "right")):
                    rec.send_columns(f"plots/wheel_speed/{name}/{side}", indexes=index,
                                     columns=rr.Scalars.columns(scalars=st["wheels"][:, i, s]))
            n = len(self.names)
            if n > 1:
                a, b = np.triu_indices(n, 1)
                gaps = np.linalg.norm(pos[:, a, :2] - pos[:, b, :2], axis=-1).min(axis=1)
                rec.send_columns("plots/min_distance", indexes=index, columns=rr.Scalars.columns(scalars=gaps))
            if self._ends:  # each robot's path so far at the end of every grid step, thinned
                thin = pos[::TRAIL_EVERY].copy()
                thin[..., 2] = 0.01
                strips = [thin[: -(-upto // TRAIL_EVERY), i] for upto in self._trail_upto for i in range(n)]
                rec.send_columns("world/trails", indexes=self._index([e["t"] for e in self._ends],
                                                                      [e["k"] for e in self._ends]),
                                 columns=rr.LineStrips3D.columns(
                                     strips=strips, colors=np.tile(self._colours, (len(self._ends), 1))
                                 ).partition([n] * len(self._ends)))
        if self._ends:
            rec.send_columns("plots/step_duration",
                             indexes=self._index([e["t"] for e in self._ends], [e["k"] for e in self._ends]),
                             columns=rr.Scalars.columns(scalars=np.array([e["duration"] for e in self._ends])))

    def _send_events(self, rec: rr.RecordingStream) -> None:
        if self._events:
            t, k, text, level = zip(*self._events, strict=True)
            rec.send_columns("events", indexes=self._index(t, k),
                             columns=rr.TextLog.columns(text=list(text), level=list(level)))
        if self._contacts:
            t, k, where = zip(*self._contacts, strict=True)
            rec.send_columns("world/contacts", indexes=self._index(t, k),
                             columns=rr.Points3D.columns(positions=np.stack(where),
                                                         colors=np.tile([[255, 0, 0, 255]], (len(where), 1))
                                                         .astype(np.uint8)))
