"""``compare-run``: a lab run (a rosbag2 of the robots' poses) against the simulation of the same schedule.

    compare-run --bag lab_bag/ | --lab-run plan/lab_runs/T/lab_run.json  --schedule plan/
                [--out compare-lab_bag.rrd] [--report R.json] [--no-record]
                [--topic auto|amcl|tf] [--tolerance 0.15] [--seed N] [--force]

The schedule (``export-schedule``'s ``schedule.json``) is played in MuJoCo (``run_schedule``); the
bag holds each robot's map-frame poses on ``/<namespace>/amcl_pose``
(``geometry_msgs/msg/PoseWithCovarianceStamped``) or on ``/tf`` (``map`` -> ``<namespace>/base_link``),
the topics ``sim2real.pose_bag.record_command`` records; ``--topic auto`` (the default) reads AMCL when
every robot has it, else ``/tf``. Times are the header stamps, counted from the bag's first pose stamp.
A pose that is not finite or lies outside the lab is refused, naming its topic and time. Without a bag,
``--lab-run`` reads the poses the robots reported from the report ``run_lab.py`` wrote (``read_lab_run``).

Both runs are read the same way: a robot *arrives* at a waypoint the first time (after its
previous arrival) its world pose is in the waypoint's cell (``GridLayout.locate``) and within
``tolerance`` of the waypoint's target, else at its nearest approach (marked not reached). Its
*end-of-step pose* is where it stands still at that waypoint: the last still sample before it
leaves the tolerance circle again. Per robot and waypoint: arrival times real and simulated, the
step durations (between successive arrivals; the first from t = 0), the end-of-step position
error against the target and against the simulation's ``end_xy``; per robot their mean and max,
the makespan (the last arrival) and the crossing order (``gvdn_lab.crossing.crossing_order``) real
against simulated.

It writes one Rerun recording (``--out``, default ``compare-<bag folder>.rrd``; ``--no-record`` skips it):
the simulation as ``rollout-physics`` records it, plus ``world/robots_real/<name>`` (the bag's poses on
``sim_time``), ``plots/step_duration_real/<name>``, ``plots/step_duration_sim/<name>`` and
``plots/position_error/<name>``; and the JSON report (``--report``, default ``--out`` with ``.json``),
with its provenance. A report that another command wrote is not replaced without ``--force``.
Bad input: one ``error:`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from gvdn.checkpoint import atomic_write_json, read_json_file
from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError, one_line
from gvdn.provenance import provenance
from gvdn.relational import RelationalNetwork
from gvdn_lab.crossing import crossing_order
from gvdn_lab.executor import layout_of
from gvdn_lab.facts import ROBOT_RADIUS
from gvdn_lab.layout import GridLayout
from gvdn_lab.runner import SCHEMA as LAB_RUN_SCHEMA
from gvdn_lab.runner import schedule_digest
from sim2real.cli import input_digests, refuse_another_runs_outputs, refuse_writing_inputs
from sim2real.executor import load_schedule
from sim2real.lab import robot_outline, warn_if_untested_mujoco
from sim2real.pose_bag import AMCL_TYPE, TF_TOPIC, TF_TYPE, TOPICS, amcl_topic, base_frame, pick_topic
from sim2real.recording import Recorder, planar_quat, viewer_hint
from sim2real.report import RolloutReport
from sim2real.rerun_layers import SIM_TIME, rgb
from sim2real.rollout import RolloutConfig, run_schedule
from sim2real.schedule import TYPESTORE, bag_reader

LAB_MARGIN = 1.0
"""m outside the grid's outer edge beyond which a pose cannot be a robot in the fenced lab (a broken
localization, a wrong map)."""
DEFAULT_TOLERANCE = 0.15
STILL_SPEED = 0.02
"""m/s below which a robot counts as standing still (its end-of-step pose)."""


@dataclass(frozen=True)
class Track:
    """One robot's poses in the world frame: ``t`` (T,) s from the first stamp, ``xy`` (T, 2) m, ``yaw`` (T,) rad."""

    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray


@dataclass(frozen=True)
class Arrival:
    """A robot at one waypoint: when it arrived, whether within tolerance (else its nearest approach),
    its closest distance to the target (m) and its end-of-step pose (the sample index and world x, y)."""

    time: float
    reached: bool
    approach: float
    stop: int
    stop_xy: tuple[float, float]


def _yaw(q: Any) -> float:
    """Heading (rad) of a quaternion message about z; nan for a quaternion far from unit length (no rotation)."""
    norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w
    if not abs(norm - 1) < 0.1:
        return math.nan
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _stamp(header: Any) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


MAX_STAMP_SKEW = 30.0
"""s: how far a pose's header stamp may lie from the time the recorder logged it (robot clocks synced by NTP
or chrony are within milliseconds; beyond this the stamp is a clock jump or an edit, and the times would lie)."""


def _check_stamp(header: Any, logged_ns: int, where: str) -> None:
    if not 0 <= header.stamp.nanosec < 10**9:
        raise GvdnError(f"{where}: a header stamp with {header.stamp.nanosec} ns (a stamp's nanoseconds are "
                        "0..999999999): not a ROS time")
    stamp, logged = _stamp(header), logged_ns * 1e-9
    if not abs(stamp - logged) <= MAX_STAMP_SKEW:  # also refuses a non-finite stamp
        raise GvdnError(f"{where}: a pose logged at {logged:.3f} s carries the header stamp {stamp:.3f} s, "
                        f"{stamp - logged:+.3g} s off the recorder's clock (more than {MAX_STAMP_SKEW:g} s: a clock "
                        "jump or an edited bag); fix the robots' clock sync and record again")


def read_tracks(bag: str | Path, schedule: Mapping[str, Any], *, topic: str = "auto") -> tuple[dict[str, Track], str]:
    """Each schedule robot's world-frame poses from the bag, t from the first stamp, and the topic read
    (``topic``: amcl, tf, or auto: amcl when every robot has it, else tf).

    Raises ``GvdnError`` for a missing or broken bag, missing topics (named), a robot never seen, or a
    pose that is not finite or not in the lab (named with its topic and time).
    """
    if topic not in ("auto", *TOPICS):
        raise GvdnError(f"--topic must be one of auto, {', '.join(TOPICS)}, got {topic!r}")
    bag = Path(bag)
    if not bag.exists():
        raise GvdnError(f"no bag at {bag}")
    layout = layout_of(schedule)
    ns = {name: str(r["namespace"]) for name, r in schedule["robots"].items()}
    raw: dict[str, list[tuple[float, float, float, float]]] = {name: [] for name in ns}
    with bag_reader(bag) as reader:
        have = {c.topic: c.msgtype for c in reader.connections}
        if topic == "auto":
            topic = pick_topic(have, schedule)
        if topic == "amcl":
            want = {amcl_topic(n): name for name, n in ns.items()}
            missing = [t for t in want if have.get(t) != AMCL_TYPE]
        else:
            want = {TF_TOPIC: ""}
            missing = [TF_TOPIC] if have.get(TF_TOPIC) != TF_TYPE else []
        if missing:
            raise GvdnError(f"the bag {bag} lacks {', '.join(missing)} as "
                            f"{AMCL_TYPE if topic == 'amcl' else TF_TYPE}; it has "
                            + (", ".join(f"{t} ({have[t]})" for t in sorted(have)) or "no topics"))
        frames = {base_frame(n): name for name, n in ns.items()}
        conns = [c for c in reader.connections if c.topic in want]
        for conn, logged, data in reader.messages(connections=conns):
            msg: Any = TYPESTORE.deserialize_cdr(data, conn.msgtype)
            if topic == "amcl":
                p = msg.pose.pose
                _check_stamp(msg.header, logged, f"{conn.topic}")
                if msg.header.frame_id.lstrip("/") != "map":
                    raise GvdnError(f"{conn.topic}: a pose in the frame {msg.header.frame_id!r:.40}, not map: "
                                    "record AMCL's map-frame poses")
                raw[want[conn.topic]].append((_stamp(msg.header), p.position.x, p.position.y, _yaw(p.orientation)))
                continue
            for tf in msg.transforms:
                name = frames.get(tf.child_frame_id.lstrip("/"))
                if name is not None and tf.header.frame_id.lstrip("/") == "map":
                    _check_stamp(tf.header, logged, f"{TF_TOPIC} ({tf.child_frame_id})")
                    tr = tf.transform
                    raw[name].append((_stamp(tf.header), tr.translation.x, tr.translation.y, _yaw(tr.rotation)))
    unseen = [name for name, rows in raw.items() if not rows]
    if unseen:
        where = (", ".join(f"/{ns[n]}/amcl_pose" for n in unseen) + " has no messages" if topic == "amcl"
                 else "no map -> " + ", ".join(f"{ns[n]}/base_link" for n in unseen) + " transform on /tf")
        raise GvdnError(f"robot(s) {', '.join(unseen)} never seen in the bag {bag}: {where}")
    for name, rows in raw.items():  # in the order recorded: a pose track only moves forward in time
        stamps = np.array([r[0] for r in rows])
        back = np.flatnonzero(np.diff(stamps) <= 0)
        if len(rows) < 2 or back.size:
            where = f"/{ns[name]}/amcl_pose" if topic == "amcl" else f"{TF_TOPIC} ({base_frame(ns[name])})"
            why = (f"only {len(rows)} pose" if len(rows) < 2 else
                   f"its stamps go back or repeat ({stamps[back[0]]:.3f} s, then {stamps[back[0] + 1]:.3f} s): "
                   f"duplicated, reordered or conflicting poses, {back.size} time(s)")
            raise GvdnError(f"{where}: {name}'s track in the bag {bag} has {why}")
    t0 = min(min(r[0] for r in rows) for rows in raw.values())
    (lo, hi), tracks = layout.extent(), {}
    for name, rows in raw.items():
        a = np.array(sorted(rows, key=lambda r: r[0]), dtype=float)
        rotation = math.radians(layout.frame(name).rotation_deg)
        with np.errstate(all="ignore"):
            xy = layout.from_map(a[:, 1:3], name)
            bad = ~np.isfinite(a).all(axis=1) | ~np.isfinite(xy).all(axis=1)
            bad |= ((xy < lo - LAB_MARGIN) | (xy > hi + LAB_MARGIN)).any(axis=1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            where = amcl_topic(ns[name]) if topic == "amcl" else f"{TF_TOPIC} ({base_frame(ns[name])})"
            what = ("not finite (map x, y, yaw = " + ", ".join(f"{v:.4g}" for v in a[k, 1:]) + ")"
                    if not np.isfinite(a[k]).all() else f"not in the lab (map x, y = {a[k, 1]:.4g}, {a[k, 2]:.4g})")
            raise GvdnError(f"{where}: {name}'s pose at {a[k, 0] - t0:.2f} s (stamp {a[k, 0]:.3f}) is {what}; "
                            f"{int(bad.sum())} such pose(s) in the bag")
        tracks[name] = Track(t=a[:, 0] - t0, xy=xy, yaw=a[:, 3] - rotation)
    _refuse_overlaps(tracks, bag)
    return tracks, topic


MAX_LAB_RUN_SECONDS = 86400.0
"""s: the longest lab run a report may hold (run_lab.py's own time limit is at most a day)."""


def read_lab_run(path: str | Path, schedule: Mapping[str, Any]) -> dict[str, Track]:
    """Each robot's world-frame poses from the report ``run_lab.py`` wrote (``lab_run.json``: the poses the robots
    reported, in their map frames), for a lab run recorded without a bag.

    Raises ``GvdnError`` for a file that is not such a report, one made with another schedule, and a track that
    is empty, not finite, not in the lab, or whose times go back.
    """
    path = Path(path)
    doc = read_json_file(path, what="lab run report")
    if not isinstance(doc, dict) or doc.get("schema") != LAB_RUN_SCHEMA or not isinstance(doc.get("track"), dict):
        raise GvdnError(f"{path} is not a report of run_lab.py (schema {LAB_RUN_SCHEMA})")
    if not isinstance(doc.get("schedule"), dict) or doc["schedule"].get("sha256") != schedule_digest(schedule):
        raise GvdnError(f"{path} is the run of another schedule than this one (its sha256 differs)")
    layout, tracks = layout_of(schedule), {}
    lo, hi = layout.extent()
    for name in schedule["robots"]:
        rows = doc["track"].get(name)
        if not isinstance(rows, dict) or not all(
                isinstance(rows.get(k), list) and all(v is None or (isinstance(v, int | float) and not isinstance(
                    v, bool)) for v in rows[k]) for k in ("t", "x", "y", "yaw")):
            raise GvdnError(f"{path}: {name}'s track is not lists t, x, y, yaw of numbers")
        try:
            a = np.array([[math.nan if v is None else v for v in rows[k]] for k in ("t", "x", "y", "yaw")],
                         dtype=float).T
        except ValueError:  # lists of unequal lengths
            raise GvdnError(f"{path}: {name}'s track is not lists t, x, y, yaw of one length") from None
        except OverflowError:
            raise GvdnError(f"{path}: {name}'s track holds an integer beyond any float") from None
        with np.errstate(invalid="ignore"):
            if (np.abs(a[:, 3]) > 100).any():
                raise GvdnError(f"{path}: {name}'s track holds a heading beyond 100 rad: not a robot's")
        if a.ndim != 2 or len(a) < 2:
            raise GvdnError(f"{path}: {name}'s track has fewer than two poses")
        with np.errstate(all="ignore"):
            xy = layout.from_map(a[:, 1:3], name)
            bad = ~np.isfinite(a).all(axis=1) | ((xy < lo - LAB_MARGIN) | (xy > hi + LAB_MARGIN)).any(axis=1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise GvdnError(f"{path}: {name}'s pose at {a[k, 0]:.2f} s is not finite or not in the lab")
        if (np.diff(a[:, 0]) <= 0).any():
            raise GvdnError(f"{path}: {name}'s track times do not increase")
        if a[0, 0] < 0 or a[-1, 0] > MAX_LAB_RUN_SECONDS:
            raise GvdnError(f"{path}: {name}'s track runs from {a[0, 0]:.4g} s to {a[-1, 0]:.4g} s, outside a lab run "
                            f"(0 to {MAX_LAB_RUN_SECONDS:g} s)")
        tracks[name] = Track(t=a[:, 0], xy=xy, yaw=a[:, 3] - math.radians(layout.frame(name).rotation_deg))
    _refuse_overlaps(tracks, path)
    return tracks


def _refuse_overlaps(tracks: Mapping[str, Track], bag: Path) -> None:
    """Two robots whose reported centres come within one shell radius of each other cannot both be where their
    poses say (localization is far better than 0.17 m): a robot's clock or map frame is off, or the bag is not
    a run. Positions are compared at every stamp of either robot once both have begun, each track held between
    its stamps and after its last (a robot that stops publishing still stands where it was)."""
    names = list(tracks)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ta, tb = tracks[a], tracks[b]
            t = np.union1d(ta.t, tb.t)
            t = t[t >= max(ta.t[0], tb.t[0])]
            if not t.size:
                continue
            pa = ta.xy[np.searchsorted(ta.t, t, side="right") - 1]
            pb = tb.xy[np.searchsorted(tb.t, t, side="right") - 1]
            d = np.hypot(*(pa - pb).T)
            k = int(np.argmin(d))
            if d[k] < ROBOT_RADIUS:
                raise GvdnError(f"the bag {bag} puts {a} and {b} {d[k]:.3f} m apart at {t[k]:.2f} s, closer than one "
                                f"shell radius ({ROBOT_RADIUS:g} m): a robot's clock or map frame is off, or the bag "
                                "is not a run")


def targets_of(schedule: Mapping[str, Any], layout: GridLayout, robot: str) -> np.ndarray:
    """(K, 2) world x, y of ``robot``'s waypoints (their map-frame x, y mapped back)."""
    w = schedule["robots"][robot]["waypoints"]
    return layout.from_map(np.array([[p["x"], p["y"]] for p in w], dtype=float).reshape(-1, 2), robot)


def _cells_of(layout: GridLayout, robot: str, xy: np.ndarray) -> tuple[list[tuple[int, int]], np.ndarray]:
    """``GridLayout.locate`` for every row of ``xy``: the open cells and (T,) index into them."""
    cells, centres = layout.cell_centres(robot)
    d = ((centres[None, :, :] - xy[:, None, :]) ** 2).sum(axis=-1)
    return cells, d.argmin(axis=1)


def _stop_index(track: Track, a: int, leave: int) -> int:
    """The last still sample in [a, leave): where the robot stood at the end of its step (else the slowest)."""
    if leave - a < 2:
        return a
    speed = np.hypot(*np.diff(track.xy[a:leave], axis=0).T) / np.maximum(np.diff(track.t[a:leave]), 1e-3)
    still = np.flatnonzero(speed < STILL_SPEED)
    return a + int(still[-1] if still.size else speed.argmin())


def find_arrivals(track: Track, targets: np.ndarray, cells: Sequence[Sequence[int]], layout: GridLayout,
                  robot: str, *, tolerance: float = DEFAULT_TOLERANCE) -> list[Arrival]:
    """``robot``'s arrival at each waypoint in order (see the module docstring); ``targets`` (K, 2) world."""
    open_cells, where = _cells_of(layout, robot, track.xy)
    out: list[Arrival] = []
    start = 0
    for target, cell in zip(targets, cells, strict=True):
        d = np.hypot(*(track.xy[start:] - target).T)
        inside = (d <= tolerance) & (where[start:] == open_cells.index((int(cell[0]), int(cell[1]))))
        reached = bool(inside.any())
        a = start + int(inside.argmax() if reached else d.argmin())
        leave = a + 1
        if reached:
            out_again = np.flatnonzero(d[a - start:] > tolerance)
            leave = a + int(out_again[0]) if out_again.size else len(track.t)
        s = _stop_index(track, a, leave)
        out.append(Arrival(time=float(track.t[a]), reached=reached, approach=float(d.min()), stop=s,
                           stop_xy=(float(track.xy[s, 0]), float(track.xy[s, 1]))))
        start = a
    return out


def cell_trace(tracks: Mapping[str, Track], layout: GridLayout) -> np.ndarray:
    """(T, n, 2) the robots' cells (row, col), a row each time one changes (the tracks merged by time)."""
    names = list(tracks)
    located = [_cells_of(layout, n, tracks[n].xy) for n in names]
    events = sorted((float(t), i, k) for i, n in enumerate(names) for k, t in enumerate(tracks[n].t))
    current = [located[i][0][located[i][1][0]] for i in range(len(names))]
    rows = [list(current)]
    for _, i, k in events:
        cell = located[i][0][located[i][1][k]]
        if cell != current[i]:
            current[i] = cell
            rows.append(list(current))
    return np.array(rows, dtype=np.int64)


class CompareRecorder(Recorder):
    """``Recorder`` that also keeps the simulated true poses and adds the real run's layer to the recording."""

    def __init__(self, path: str | Path | None, *, layout: GridLayout, n_agents: int, name: str = "compare-run",
                 network: RelationalNetwork | None = None) -> None:
        super().__init__(path or "compare.rrd", layout=layout, n_agents=n_agents, name=name, network=network)
        self.real: dict[str, Track] = {}
        self.result: dict[str, Any] = {}

    def sim_tracks(self) -> dict[str, Track]:
        """The simulated robots' true world poses, as recorded, as tracks (for the arrival detection)."""
        st = self.samples()
        if st is None:
            raise GvdnError("the simulation of the schedule recorded no samples")
        return {name: Track(t=st["t"], xy=st["position"][:, i, :2].copy(), yaw=st["yaw"][:, i].copy())
                for i, name in enumerate(self.names)}

    def extra_layers(self, rec: rr.RecordingStream) -> None:
        """The real robots, their step durations and position errors, and the comparison's blueprint."""
        self._send_real(rec)

    def _send_real(self, rec: rr.RecordingStream) -> None:
        """The bag's robots (translucent, on ``sim_time``), step durations real and simulated, position errors."""
        radius, height = robot_outline()
        for name, track in self.real.items():
            entity = f"world/robots_real/{name}"
            rec.log(f"{entity}/body", rr.Cylinders3D(lengths=[height], radii=[radius], centers=[[0, 0, height / 2]],
                                                     colors=[rgb(name, 0.35)], fill_mode="solid",
                                                     labels=[f"{name} (real)"]), static=True)
            quat = planar_quat(track.yaw)
            rec.send_columns(entity, indexes=[rr.TimeColumn(SIM_TIME, duration=track.t)],
                             columns=rr.Transform3D.columns(
                                 translation=np.column_stack([track.xy, np.zeros(len(track.t))]), quaternion=quat))
            rows = self.result.get(name, {}).get("waypoints", [])
            for series, when, key in (("step_duration_real", "real_arrival", "real_duration"),
                                      ("step_duration_sim", "sim_arrival", "sim_duration"),
                                      ("position_error", "real_arrival", "error_vs_sim")):
                pts = [(w[when], w[key]) for w in rows if w[when] is not None and w[key] is not None]
                path = f"plots/{series}/{name}"
                rec.log(path, rr.SeriesLines(names=[name], colors=[rgb(name)]), static=True)
                if pts:
                    t, v = zip(*pts, strict=True)
                    rec.send_columns(path, indexes=[rr.TimeColumn(SIM_TIME, duration=np.array(t, dtype=float))],
                                     columns=rr.Scalars.columns(scalars=np.array(v, dtype=float)))
        rec.send_blueprint(compare_blueprint(), make_active=True, make_default=True)


def compare_blueprint() -> rrb.Blueprint:
    """The 3D lab (simulated and real robots), the grid, and tabs of the comparison plots and the logs."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial2DView(origin="/grid", name="Grid (source of truth)"),
                         rrb.Tabs(rrb.TextLogView(origin="/events", name="Events"),
                                  rrb.TextLogView(origin="/safety", name="Safety events")),
                         row_shares=[3, 2]),
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", name="Lab: simulated (solid) and real (translucent)"),
                rrb.Tabs(rrb.TimeSeriesView(origin="/plots/step_duration_real", name="Step duration, real (s)"),
                         rrb.TimeSeriesView(origin="/plots/step_duration_sim", name="Step duration, sim (s)"),
                         rrb.TimeSeriesView(origin="/plots/position_error", name="End-of-step error vs sim (m)"),
                         rrb.TimeSeriesView(origin="/plots/linear_velocity", name="Linear velocity, sim (m/s)"),
                         rrb.TimeSeriesView(origin="/plots/clearance", name="Clearance, sim (m)")),
                row_shares=[3, 2]),
            column_shares=[2, 3]),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=True,
    )


def _r(x: float | None, digits: int = 4) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), digits) + 0.0


def _stats(values: Sequence[float | None]) -> dict[str, float | None]:
    v = [x for x in values if x is not None]
    return {"mean": _r(float(np.mean(v))) if v else None, "max": _r(max(v)) if v else None}


def compare(schedule: Mapping[str, Any], real: Mapping[str, Track], sim: Mapping[str, Track],
            report: RolloutReport, *, tolerance: float = DEFAULT_TOLERANCE) -> dict[str, Any]:
    """The comparison (the ``--report`` document): per robot its waypoints real and simulated, and a summary."""
    layout = layout_of(schedule)
    moves = {(m.robot, m.index): m for m in report.moves}
    robots: dict[str, Any] = {}
    for name, robot in schedule["robots"].items():
        wps = robot["waypoints"]
        targets = targets_of(schedule, layout, name)
        cells = [w["to"] for w in wps]
        ra = find_arrivals(real[name], targets, cells, layout, name, tolerance=tolerance)
        sa = find_arrivals(sim[name], targets, cells, layout, name, tolerance=tolerance)
        rows = []
        prev_r = prev_s = 0.0
        for k, (w, a, s) in enumerate(zip(wps, ra, sa, strict=True)):
            m = moves.get((name, k))
            end = m.end_xy if m is not None and m.end_xy is not None else None
            target = targets[k]
            rows.append({
                "id": w["id"], "step": w["step"], "to": list(w["to"]), "target_xy": [_r(v) for v in target],
                "real_arrival": _r(a.time), "sim_arrival": _r(s.time), "arrival_delta": _r(a.time - s.time),
                "real_reached": a.reached, "sim_reached": s.reached, "real_approach": _r(a.approach),
                "real_duration": _r(a.time - prev_r), "sim_duration": _r(s.time - prev_s),
                "real_xy": [_r(v) for v in a.stop_xy], "sim_xy": [_r(v) for v in s.stop_xy],
                "sim_end_xy": end, "sim_released": _r(m.released) if m else None, "sim_done": _r(m.done) if m else None,
                "error_vs_target": _r(math.dist(a.stop_xy, target)),
                "sim_error_vs_target": _r(math.dist(s.stop_xy, target)),
                "error_vs_sim": _r(math.dist(a.stop_xy, end)) if end is not None else None,
            })
            prev_r, prev_s = a.time, s.time
        robots[name] = {
            "namespace": robot["namespace"], "waypoints": rows,
            "reached": sum(r["real_reached"] for r in rows),
            "arrival_delta": _stats([r["arrival_delta"] for r in rows]),
            "duration_delta": _stats([None if r["real_duration"] is None else r["real_duration"] - r["sim_duration"]
                                      for r in rows]),
            "error_vs_target": _stats([r["error_vs_target"] for r in rows]),
            "error_vs_sim": _stats([r["error_vs_sim"] for r in rows]),
            "makespan_real": rows[-1]["real_arrival"] if rows else 0.0,
            "makespan_sim": rows[-1]["sim_arrival"] if rows else 0.0,
        }
    n = len(schedule["robots"])
    real_order = list(crossing_order(cell_trace(real, layout), n))
    sim_order = list(report.physics_crossing_order)
    errors = [r["error_vs_sim"] for rb in robots.values() for r in rb["waypoints"] if r["error_vs_sim"] is not None]
    return {
        "schema": "gvdn.compare/1", "graph": schedule.get("graph"), "tolerance": tolerance,
        "robots": robots,
        "summary": {
            "error_vs_sim": _stats(errors),
            "error_vs_target": _stats([r["error_vs_target"] for rb in robots.values() for r in rb["waypoints"]]),
            "makespan_real": _r(max((rb["makespan_real"] for rb in robots.values()), default=0.0)),
            "makespan_sim": _r(max((rb["makespan_sim"] for rb in robots.values()), default=0.0)),
            "sim_makespan_done": _r(report.makespan), "sim_completed": report.completed,
            "unreached": [f"{name}:{r['id']}" for name, rb in robots.items() for r in rb["waypoints"]
                          if not r["real_reached"]],
            "crossing_order_real": real_order, "crossing_order_sim": sim_order,
            "crossing_order_grid": list(schedule["plan"]["crossing_order"]),
            "order_agrees": real_order == sim_order,
        },
    }


def table_lines(result: Mapping[str, Any]) -> list[str]:
    """Per robot: waypoints reached, arrival delay, step-duration difference, errors, makespans; then the order."""
    def f(x: float | None, spec: str = ".3f") -> str:
        return "-" if x is None else format(x, spec)

    rows = [("robot", "reached", "delay mean/max s", "dur diff mean s", "err vs sim mean/max m",
             "err vs target mean/max m", "makespan real/sim s")]
    for name, rb in result["robots"].items():
        rows.append((name, f"{rb['reached']}/{len(rb['waypoints'])}",
                     f"{f(rb['arrival_delta']['mean'], '+.2f')}/{f(rb['arrival_delta']['max'], '+.2f')}",
                     f(rb["duration_delta"]["mean"], "+.2f"),
                     f"{f(rb['error_vs_sim']['mean'])}/{f(rb['error_vs_sim']['max'])}",
                     f"{f(rb['error_vs_target']['mean'])}/{f(rb['error_vs_target']['max'])}",
                     f"{f(rb['makespan_real'], '.1f')}/{f(rb['makespan_sim'], '.1f')}"))
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ["  " + "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    s = result["summary"]
    lines.append(f"makespan real {f(s['makespan_real'], '.1f')} s, sim {f(s['makespan_sim'], '.1f')} s; "
                 f"error vs sim mean {f(s['error_vs_sim']['mean'])} m, max {f(s['error_vs_sim']['max'])} m")
    lines.append(f"crossing order real {', '.join(s['crossing_order_real']) or '(nobody)'}, sim "
                 f"{', '.join(s['crossing_order_sim']) or '(nobody)'}: "
                 + ("agree" if s["order_agrees"] else "DIFFER"))
    if s["unreached"]:
        lines.append(f"not within tolerance (nearest approach used): {', '.join(s['unreached'])}")
    return lines


def _network(schedule: Mapping[str, Any]) -> RelationalNetwork | None:
    net = schedule.get("network") or {}
    try:
        return RelationalNetwork(np.asarray(net["weights"], dtype=float), net.get("names"), label=net.get("label"),
                                 warn=False)
    except (KeyError, TypeError, ValueError):
        return None


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="compare-run", description="Compare a lab run (a ROS 2 bag of the robots' poses) with "
                       "the MuJoCo simulation of the same exported schedule: arrivals, step durations, end-of-step "
                       "errors and crossing order, in one Rerun recording and a JSON report.")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--bag", help="rosbag2 folder of the lab run")
    source.add_argument("--lab-run", help="the lab_run.json that run_lab.py wrote (the poses the robots reported)")
    p.add_argument("--schedule", required=True, help="export-schedule's folder (or its schedule.json)")
    p.add_argument("--allow-modified-plan", action="store_true",
                   help="compare with a plan folder whose files differ from its manifest (research only)")
    p.add_argument("--out", help="Rerun recording to write, the simulation and the real robots "
                   "(default compare-<bag folder>.rrd)")
    p.add_argument("--report", help="JSON report to write (default: --out with .json)")
    p.add_argument("--no-record", action="store_true", help="skip the Rerun recording")
    p.add_argument("--topic", choices=("auto", *TOPICS), default="auto",
                   help="poses from /<namespace>/amcl_pose, or /tf (map -> <namespace>/base_link); auto (default): "
                   "amcl when every robot has it, else tf")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE,
                   help=f"metres from a waypoint's target that count as arrived (default {DEFAULT_TOLERANCE})")
    p.add_argument("--seed", type=int, default=0, help="the simulation's seed (start-pose jitter; default 0)")
    p.add_argument("--force", action="store_true", help="replace a report that another comparison wrote")
    return p


def _default_name(bag: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(bag).name).strip("._")[:40]
    return f"compare-{stem or 'bag'}"


def run(argv: list[str] | None = None) -> int:
    """``compare-run`` itself; bad input raises ``GvdnError``."""
    args = build_parser().parse_args(argv)
    warn_if_untested_mujoco()
    if not (math.isfinite(args.tolerance) and 0 < args.tolerance < 1):
        raise GvdnError(f"--tolerance must be in (0, 1) m, got {args.tolerance}")
    source = args.bag if args.bag is not None else str(Path(args.lab_run).parent)
    out = None if args.no_record else Path(args.out or f"{_default_name(source)}.rrd")
    report_path = (Path(args.report) if args.report else
                   out.with_suffix(".json") if out is not None else Path(f"{_default_name(source)}.json"))
    if out is not None and out.resolve() == report_path.resolve():
        raise GvdnError("--out and --report name the same file")
    for what, path in (("--out", out), ("--report", report_path)):
        if path is not None and not path.absolute().parent.is_dir():
            raise GvdnError(f"{what} {path}: its folder does not exist")
    prov = provenance(argv)
    inputs = input_digests({"--bag": args.bag, "--schedule": args.schedule} if args.bag is not None else
                           {"--lab-run": args.lab_run, "--schedule": args.schedule})
    refuse_writing_inputs({"--out": out, "--report": report_path},
                          {"--bag": args.bag, "--lab-run": args.lab_run, "--schedule": args.schedule})
    if not args.force:
        refuse_another_runs_outputs(out, report_path, command=prov["command"], inputs=inputs)
    schedule = load_schedule(args.schedule, allow_modified=args.allow_modified_plan)
    if args.bag is not None:
        real, topic = read_tracks(args.bag, schedule, topic=args.topic)
    else:
        real, topic = read_lab_run(args.lab_run, schedule), "the lab run's report"
        outcome = read_json_file(args.lab_run, what="lab run report").get("outcome")
        if outcome != "finished":
            shown = one_line(outcome if isinstance(outcome, str) else repr(outcome)).encode("ascii", "replace")
            print(f"note: the lab run did not finish ({shown.decode()[:300]}): compared up to where it stopped")
    layout = layout_of(schedule)
    recorder = CompareRecorder(out, layout=layout, n_agents=len(schedule["robots"]),
                               name=f"compare-run {schedule.get('graph', '')}".strip(), network=_network(schedule))
    report = run_schedule(schedule=schedule, config=RolloutConfig(seed=args.seed), hooks=recorder)
    result = compare(schedule, real, recorder.sim_tracks(), report, tolerance=args.tolerance)
    result["bag"], result["schedule"], result["topic"] = args.bag or args.lab_run, str(args.schedule), topic
    result["run"] = {**prov, "inputs": inputs}
    print(f"compare-run: {args.bag or args.lab_run} against the simulation of {args.schedule} "
          f"({len(schedule['robots'])} robots, poses from {topic})")
    print("\n".join(table_lines(result)))
    if out is not None:
        recorder.real, recorder.result = real, result["robots"]
        recorder.close()
    atomic_write_json(report_path, result)
    print(f"report: {report_path}")
    if out is not None:
        print(f"recording: {out}   {viewer_hint(out)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
