"""A grid plan as a schedule for a real lab: per-robot waypoints in each robot's map frame, who waits for whom.

The grid is the source of truth (``sim2real.plan.play_grid``); its Action Dependency Graph
(``gvdn_lab.adg``) says what each move waits for. ``build_schedule`` turns both into one JSON
document (``gvdn.schedule/1``, its JSON Schema shipped as ``sim2real/schemas/schedule.schema.json``):

- per robot, its ROS 2 ``namespace`` and its ordered waypoints: the move's grid step and cells, the
  target cell's centre in the robot's map frame (``GridLayout.cell_to_map``: its measured centre,
  else the nominal centre through its ``MapFrame``), the heading of the move in that frame (the
  grid direction rotated by the frame's rotation; radians, and degrees counter-clockwise from the
  map's x axis as ``TurtleBot4Navigator.getPoseStamped`` takes it), and ``wait_for``: the other
  robots' waypoints that take them out of the target cell. A robot may go to waypoint k once it
  has reached waypoint k - 1 and every robot in ``wait_for`` has left the named cell (to be safe:
  has reached that waypoint);
- ``dispatch``: per grid step, the order in which to send that step's goals, a leader (leaving
  the cell another robot enters in the same step) before its follower.

``write_schedule`` writes it into a folder: ``schedule.json``, ``schedule.schema.json``, a CSV per
robot and a ROS 2 bag (``rosbags``, no ROS install): a ``nav_msgs/msg/Path`` per robot on
``/<namespace>/plan`` and the schedule as a ``std_msgs/msg/String`` on ``/schedule``; and the lab's runner,
``run_lab.py`` with its copy of ``gvdn_lab/`` (``sim2real.lab_bundle``).
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import io
import json
import math
import os
import shutil
import stat
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import Stores, get_typestore

from gvdn.checkpoint import (
    MAX_INPUT_BYTES,
    atomic_write_bytes,
    atomic_write_text,
    file_kind,
    open_regular,
    sha256_file,
)
from gvdn.errors import GvdnError, one_line
from gvdn.relational import RelationalNetwork
from gvdn.switch import AGENT_NAMES
from gvdn_lab.adg import Move, build_graph, dispatch_order
from gvdn_lab.crossing import crossing_order
from gvdn_lab.executor import SCHEDULE_FILE, SCHEMA, layout_of
from gvdn_lab.facts import ROBOT_RADIUS
from gvdn_lab.grid import start_yaw
from gvdn_lab.layout import GridLayout, move_yaw, wrap_angle
from gvdn_lab.plan_manifest import MANIFEST_FILE, manifest_text, read_plan_files
from gvdn_lab.schedule_check import FRAME_ID, NAMESPACE, verify_schedule
from sim2real.lab_bundle import LAB_PACKAGE, RUN_LAB, lab_files
from sim2real.plan import GridPlan
from sim2real.schemas import SCHEMA_FILE, schema_text

BAG_DIR = "bag"
BAG_FILES = ("metadata.yaml", "bag.db3")
"""What ``write_bag`` puts in ``bag/``: nothing else there was written by this project."""
MAX_BAG_METADATA_BYTES = 16 * 2**20
SCHEDULE_TOPIC = "/schedule"
PATH_TYPE = "nav_msgs/msg/Path"
STRING_TYPE = "std_msgs/msg/String"
BAG_VERSION = 8
"""rosbag2 metadata version 8 (QoS profiles as a YAML string), which Humble's rosbag2 reads; 9 is Jazzy's."""
CSV_COLUMNS = ("index", "step", "from_row", "from_col", "to_row", "to_col", "x", "y", "yaw_rad", "yaw_deg",
               "wait_for")
# Latched (transient local, depth 1), so a navigator that subscribes after `ros2 bag play` still gets its plan.
_LATCHED = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
               QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
"""ROS 2 Humble's message types (TurtleBot4's distribution)."""


def _clean(value: float, digits: int) -> float:
    """Rounded, and never ``-0.0``."""
    return round(float(value), digits) + 0.0


def resolve_namespaces(robots: Sequence[str], namespaces: Mapping[str, str] | None = None) -> dict[str, str]:
    """Each robot's ROS 2 namespace: ``namespaces[robot]``, else its colour; checked and unique.

    A namespace is one ROS name token (a letter, then letters, digits or underscores; a leading
    ``/`` is dropped): it names the topic ``/<namespace>/plan`` and the file ``<namespace>.csv``.
    Entries for colours that are not in this plan are ignored.
    """
    namespaces = dict(namespaces or {})
    unknown = sorted(set(namespaces) - set(AGENT_NAMES))
    if unknown:
        raise GvdnError(f"namespace for unknown robot(s) {unknown}; expected colours of {list(AGENT_NAMES)}")
    out = {}
    for robot in robots:
        ns = str(namespaces.get(robot, robot)).strip().lstrip("/")
        if not NAMESPACE.match(ns):
            raise GvdnError(f"namespace {ns!r} of {robot} is not a single ROS name (a letter, then letters, digits "
                            "or _)")
        out[robot] = ns
    clash = sorted({ns for ns in out.values() if list(out.values()).count(ns) > 1})
    if clash:
        raise GvdnError(f"robots share the namespace(s) {clash}: each robot needs its own")
    return out


def _cell(cell: Sequence[int]) -> list[int]:
    return [int(cell[0]), int(cell[1])]


def _pose(layout: GridLayout, robot: str, cell: Sequence[int], yaw: float) -> dict[str, Any]:
    x, y = layout.cell_to_map(int(cell[0]), int(cell[1]), robot=robot)
    return {"x": _clean(x, 6), "y": _clean(y, 6), "yaw": _clean(yaw, 9), "yaw_deg": _clean(math.degrees(yaw), 6)}


def _wait(dep_before: Move, cell: Sequence[int]) -> dict[str, Any]:
    leader = AGENT_NAMES[dep_before.robot]
    return {"robot": leader, "waypoint": dep_before.name, "cell": _cell(cell),
            "text": f"wait until {leader} has left cell ({cell[0]}, {cell[1]})"}


def build_schedule(
    plan: GridPlan,
    layout: GridLayout,
    *,
    network: RelationalNetwork,
    graph_name: str,
    policy_label: str,
    policy_file: str | Path | None,
    layout_file: str | Path | None = None,
    namespaces: Mapping[str, str] | None = None,
    provenance: Mapping[str, Any] | None = None,
    error_budget: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``gvdn.schedule/1`` document of a grid plan in a lab layout (see the module docstring).

    ``policy_file``: the policy's file (the shipped one's too), hashed; ``layout_file``: the
    layout's TOML file (None for the default layout), hashed; ``namespaces``: colour -> ROS 2
    namespace (default: the colour); ``provenance``: ``gvdn.provenance.provenance(argv)``; ``error_budget``:
    the budget the plan was verified with (``BudgetVerdict.record``; None: ``verify_plan``'s, for TurtleBot4's
    nav2 on a harsh day), which the lab's preflight checks against.
    """
    if error_budget is None:
        from sim2real.rollout_config import verify_plan  # the simulation's check (the rollout imports this module)

        error_budget = verify_plan(plan.trace, layout, radius=ROBOT_RADIUS)
    graph = build_graph(plan.trace)
    n = graph.n_robots
    robots = list(AGENT_NAMES[:n])
    ns = resolve_namespaces(robots, namespaces)
    doc: dict[str, Any] = {
        "schema": SCHEMA,
        "graph": graph_name,
        "network": network.to_dict(),
        "policy": {"label": policy_label, "file": None if policy_file is None else str(policy_file),
                   "sha256": None if policy_file is None else sha256_file(policy_file)},
        "layout": layout.to_dict(),
        "layout_file": {"path": None if layout_file is None else str(layout_file),
                        "sha256": None if layout_file is None else sha256_file(layout_file, what="layout file")},
        "provenance": dict(provenance or {}),
        "plan": {"grid_steps": plan.n_steps, "crossing_order": list(crossing_order(plan.trace)),
                 "arrival_step": dict(plan.arrival_step),
                 "moves": sum(len(ms) for ms in graph.moves), "dependencies": len(graph.edges)},
        "frame": FRAME_ID,
        "robots": {},
        "dispatch": dispatch_order(graph, plan.n_steps),
        "error_budget": dict(error_budget),
    }
    for i, robot in enumerate(robots):
        start = _cell(plan.trace[0, i])
        start_heading = wrap_angle(start_yaw(i) + math.radians(layout.frame(robot).rotation_deg))
        waypoints = []
        for m in graph.moves[i]:
            waits = [_wait(d.before, d.cell) for d in graph.deps.get((i, m.index), ())]
            waypoints.append({"id": m.name, "index": m.index, "step": m.step, "from": _cell(m.src),
                              "to": _cell(m.dst), **_pose(layout, robot, m.dst, move_yaw(layout, robot, m.src, m.dst)),
                              "frame": FRAME_ID, "wait_for": waits})
        doc["robots"][robot] = {
            "namespace": ns[robot],
            "plan_topic": f"/{ns[robot]}/plan",
            "map_frame": layout.frame(robot).to_dict(),
            "start": {"cell": start, **_pose(layout, robot, start, start_heading), "frame": FRAME_ID},
            "arrival_step": plan.arrival_step.get(robot),
            "waypoints": waypoints,
        }
    return doc


def csv_text(robot: Mapping[str, Any]) -> str:
    """One robot's waypoints as CSV (``CSV_COLUMNS``); ``wait_for`` like ``red#4@1,5;green#2@1,4``."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for w in robot["waypoints"]:
        waits = ";".join(f"{d['waypoint']}@{d['cell'][0]},{d['cell'][1]}" for d in w["wait_for"])
        writer.writerow([w["index"], w["step"], *w["from"], *w["to"], repr(w["x"]), repr(w["y"]), repr(w["yaw"]),
                         repr(w["yaw_deg"]), waits])
    return buf.getvalue()


def _stamp(ns: int) -> Any:
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def path_message(robot: Mapping[str, Any]) -> Any:
    """A ``nav_msgs/msg/Path`` of one robot's waypoints: frame ``map``, stamp 0 (latest transform), yaw about z."""
    t = TYPESTORE.types
    header = t["std_msgs/msg/Header"](stamp=_stamp(0), frame_id=FRAME_ID)
    poses = [t["geometry_msgs/msg/PoseStamped"](
        header=t["std_msgs/msg/Header"](stamp=_stamp(0), frame_id=FRAME_ID),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(w["x"]), y=float(w["y"]), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(w["yaw"] / 2),
                                                          w=math.cos(w["yaw"] / 2))))
        for w in robot["waypoints"]]
    return t[PATH_TYPE](header=header, poses=poses)


def write_bag(path: str | Path, schedule: Mapping[str, Any], schedule_json: str, *,
              stamp_ns: int | None = None) -> None:
    """Write the ROS 2 bag (sqlite3, rosbag2 version 8) at ``path``, a folder that must not exist yet."""
    stamp_ns = time.time_ns() if stamp_ns is None else stamp_ns
    with Writer(Path(path), version=BAG_VERSION) as writer:
        for robot in schedule["robots"].values():
            conn = writer.add_connection(robot["plan_topic"], PATH_TYPE, typestore=TYPESTORE,
                                         offered_qos_profiles=[_LATCHED])
            writer.write(conn, stamp_ns, TYPESTORE.serialize_cdr(path_message(robot), PATH_TYPE))
        conn = writer.add_connection(SCHEDULE_TOPIC, STRING_TYPE, typestore=TYPESTORE, offered_qos_profiles=[_LATCHED])
        writer.write(conn, stamp_ns, TYPESTORE.serialize_cdr(TYPESTORE.types[STRING_TYPE](data=schedule_json),
                                                             STRING_TYPE))


@dataclass(frozen=True)
class BagContents:
    """What a schedule bag holds: topic -> message type, topic -> message count, each ``/<ns>/plan``'s poses
    as ``(x, y, yaw)`` with the frames they name, and the ``/schedule`` document."""

    types: dict[str, str]
    counts: dict[str, int]
    plans: dict[str, list[tuple[float, float, float]]]
    frames: dict[str, set[str]]
    schedule: dict[str, Any] | None


def check_bag_folder(path: str | Path) -> Path:
    """Refuse, with one line, a bag that is not a folder of regular files with a ``metadata.yaml``: a FIFO or
    a device there would block ``rosbags`` (or feed it without end) instead of being read."""
    path = Path(path)
    if not path.is_dir():
        raise GvdnError(f"cannot read the bag {path}: " + ("it is not a folder" if os.path.lexists(path)
                                                            else "no such folder"))
    try:
        for entry in sorted(os.scandir(path), key=lambda e: e.name):
            st = os.stat(entry.path)  # a link to a regular file is fine in an input
            if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
                raise GvdnError(f"cannot read the bag {path}: {entry.name} is {file_kind(st.st_mode)}, "
                                "not a regular file")
            if entry.name == "metadata.yaml" and st.st_size > MAX_BAG_METADATA_BYTES:
                raise GvdnError(f"cannot read the bag {path}: its metadata.yaml is larger than "
                                f"{MAX_BAG_METADATA_BYTES // 2**20} MiB")
    except OSError as exc:
        raise GvdnError(f"cannot read the bag {path}: {exc.strerror or exc}") from None
    return path


@contextlib.contextmanager
def bag_reader(path: str | Path) -> Iterator[Reader]:
    """A ``rosbags`` ``Reader`` of the bag at ``path`` (checked by ``check_bag_folder`` first); any error of
    ``rosbags`` or of the messages read in the ``with`` block is one ``GvdnError`` line naming the bag."""
    path = check_bag_folder(path)
    try:
        with Reader(path) as reader:
            yield reader
    except GvdnError:
        raise
    except Exception as exc:  # rosbags raises its own ReaderError, YAML errors and others for a broken bag
        raise GvdnError(f"cannot read the bag {path}: {one_line(exc)}") from None


def read_bag(path: str | Path) -> BagContents:
    """Read a schedule bag back with ``rosbags`` (e.g. to check it before a lab run)."""
    types: dict[str, str] = {}
    counts: dict[str, int] = {}
    plans: dict[str, list[tuple[float, float, float]]] = {}
    frames: dict[str, set[str]] = {}
    schedule = None
    with bag_reader(path) as reader:
        for conn, _, raw in reader.messages():
            types[conn.topic] = conn.msgtype
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            msg: Any = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            if conn.msgtype == PATH_TYPE:
                frames[conn.topic] = {msg.header.frame_id, *(p.header.frame_id for p in msg.poses)}
                plans[conn.topic] = [(p.pose.position.x, p.pose.position.y,
                                      2 * math.atan2(p.pose.orientation.z, p.pose.orientation.w))
                                     for p in msg.poses]
            elif conn.topic == SCHEDULE_TOPIC:
                schedule = json.loads(msg.data)
    return BagContents(types, counts, plans, frames, schedule)


def _read_regular(path: Path, max_bytes: int = MAX_INPUT_BYTES) -> bytes | None:
    """The bytes of a regular file (not a link), or None."""
    try:
        with open_regular(path, follow_links=False) as f:
            return f.read(max_bytes + 1)
    except (GvdnError, OSError):
        return None


def _old_schedule(out: Path) -> dict[str, Any] | None:
    """The schedule an earlier export wrote into ``out``: ``schedule.json`` exactly as export-schedule
    writes it (a valid schedule, byte for byte its own rendering); a hand-edited one is the user's."""
    data = _read_regular(out / SCHEDULE_FILE)
    try:
        doc = json.loads(data) if data is not None else None
    except ValueError:
        return None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA or not isinstance(doc.get("robots"), dict):
        return None
    if data != (json.dumps(doc, indent=2) + "\n").encode():
        return None
    try:
        verify_schedule(doc, layout_of(doc), source=str(out / SCHEDULE_FILE), schema=schema_text())
    except (GvdnError, KeyError, TypeError, ValueError):
        return None
    return doc


def _our_csvs(old: dict[str, Any] | None) -> dict[str, bytes]:
    """name -> the bytes export-schedule wrote for each robot of the old plan (``<namespace>.csv``)."""
    out = {}
    for robot in (old or {}).get("robots", {}).values():
        try:
            out[f"{robot['namespace']}.csv"] = csv_text(robot).encode()
        except (KeyError, TypeError, ValueError):
            continue
    return out


def _is_plan_bag(path: Path, old: dict[str, Any] | None) -> bool:
    """A bag holding nothing but the old plan's topics (each robot's ``/<ns>/plan`` and ``/schedule``)."""
    if old is None:
        return False
    topics = {SCHEDULE_TOPIC} | {str(r.get("plan_topic")) for r in old["robots"].values() if isinstance(r, dict)}
    try:
        return set(read_bag(path).types) <= topics
    except GvdnError:
        return False


def _foreign_lab_files(folder: Path) -> list[str]:
    """What in a plan's ``gvdn_lab/`` is not this project's copy of the package (an edited file is foreign)."""
    ours, found = lab_files(), []
    for entry in sorted(os.scandir(folder), key=lambda e: e.name):
        rel = f"{LAB_PACKAGE}/{entry.name}"
        regular = stat.S_ISREG(os.lstat(entry.path).st_mode)
        if rel not in ours or not regular or _read_regular(Path(entry.path)) != ours[rel]:
            found.append(rel + ("/" if entry.is_dir(follow_symlinks=False) else ""))
    return found


def foreign_entries(out: Path) -> list[str]:
    """What in the folder ``out`` this project did not write (``out``-relative, folders with a ``/``): anything
    but ``schedule.json`` (a schedule), ``schedule.schema.json`` (the shipped schema), each robot's CSV
    exactly as the old schedule makes it and a ``bag/`` of ``BAG_FILES`` holding only the old plan's topics,
    each a regular file or a real folder (a link is foreign, wherever it points). An edited CSV, a lab
    recording kept as ``bag/``, or a folder whose ``schedule.json`` is not a schedule: foreign."""
    found, old = [], _old_schedule(out)
    csvs = _our_csvs(old)
    for entry in sorted(os.scandir(out), key=lambda e: e.name):
        path, name = Path(entry.path), entry.name
        mode = os.lstat(path).st_mode
        if old is None and (name.endswith(".csv") or name == BAG_DIR) and (stat.S_ISREG(mode) or stat.S_ISDIR(mode)) \
                and os.path.lexists(out / SCHEDULE_FILE):
            continue  # judged by the schedule they came from, which is itself named as not ours
        if name == BAG_DIR and stat.S_ISDIR(mode):
            inner_foreign = []
            for inner in sorted(os.scandir(path), key=lambda e: e.name):
                if inner.name not in BAG_FILES or not stat.S_ISREG(os.lstat(inner.path).st_mode):
                    folder = "/" if inner.is_dir(follow_symlinks=False) else ""
                    inner_foreign.append(f"{BAG_DIR}/{inner.name}{folder}")
            if inner_foreign:
                found += inner_foreign
            elif not _is_plan_bag(path, old):
                found.append(f"{BAG_DIR}/ (not this plan's bag: a recording?)")
            continue
        if name == LAB_PACKAGE and stat.S_ISDIR(mode):
            found += _foreign_lab_files(path)
            continue
        if not stat.S_ISREG(mode):
            found.append(name + ("/" if stat.S_ISDIR(mode) else "") + f" ({file_kind(mode)})")
            continue
        if name == RUN_LAB:
            ours = _read_regular(path) == lab_files()[RUN_LAB]
        elif name == SCHEDULE_FILE:
            ours = old is not None
        elif name == MANIFEST_FILE:
            ours = True  # rewritten with the plan it describes
        elif name == SCHEMA_FILE:
            ours = _read_regular(path) == schema_text().encode()
        else:
            ours = name in csvs and _read_regular(path) == csvs[name]
        if not ours:
            edited = name == SCHEDULE_FILE or (name.endswith(".csv") and name in csvs)
            found.append(name + (" (edited)" if edited else ""))
    return found


def check_out(out: str | Path, *, force: bool = False) -> None:
    """Refuse an ``--out`` that is a file or a broken link, a non-empty folder without ``force``, and with
    ``force`` a folder holding anything but an exported plan (``foreign_entries``): ``--force`` replaces
    a plan as a whole and never deletes what this project did not write."""
    out = Path(out)
    if os.path.lexists(out) and not out.exists():
        raise GvdnError(f"--out {out} is a symbolic link to nothing")
    if out.exists() and not out.is_dir():
        mode = os.stat(out).st_mode
        raise GvdnError(f"--out {out} is {'a file' if stat.S_ISREG(mode) else file_kind(mode)}, not a folder")
    if not out.is_dir():
        return
    try:
        entries = sorted(p.name for p in out.iterdir())
        foreign = foreign_entries(out) if force and entries else []
    except OSError as exc:
        raise GvdnError(f"cannot read --out {out}: {exc.strerror or exc}") from None
    if entries and not force:
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise GvdnError(f"--out {out} is not empty ({shown}); pass --force to replace the plan in it")
    if foreign:
        shown = ", ".join(foreign[:5]) + (f", ... ({len(foreign)} in all)" if len(foreign) > 5 else "")
        raise GvdnError(f"--out {out} holds what export-schedule did not write ({shown}); --force replaces only "
                        "an exported plan: move those away or choose another --out")


def _missing_parents(path: Path) -> list[Path]:
    """The ancestors of ``path`` that do not exist yet, outermost first."""
    missing = []
    for parent in path.absolute().parents:
        if parent.exists():
            break
        missing.append(parent)
    return missing[::-1]


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where the
    system or file system cannot, and nothing was changed."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    renameat2.restype = ctypes.c_int
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(stage: Path, target: Path) -> Path:
    """Put the folder ``stage`` at ``target`` (an existing folder) as one step where the system can, else
    by two renames (``target`` is then missing for an instant, never mixed); returns where the old folder went."""
    if _exchange(stage, target):
        return stage
    old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".old"))
    os.rmdir(old)
    os.rename(target, old)
    try:
        os.rename(stage, target)
    except BaseException:
        os.rename(old, target)
        raise
    return old


def _remove_plan(folder: Path) -> list[str]:
    """Delete an old plan's folder, file by file, deleting only what ``foreign_entries`` calls ours; returns
    what was left (something made since the check), the folder then kept."""
    left = foreign_entries(folder)
    if left:
        return left
    for entry in os.scandir(folder):
        path = Path(entry.path)
        if entry.name == BAG_DIR and entry.is_dir(follow_symlinks=False):
            for name in BAG_FILES:
                (path / name).unlink(missing_ok=True)
            path.rmdir()
        elif entry.name == LAB_PACKAGE and entry.is_dir(follow_symlinks=False):
            for name in lab_files():
                if name.startswith(f"{LAB_PACKAGE}/"):
                    (folder / name).unlink(missing_ok=True)
            path.rmdir()
        else:
            path.unlink()
    folder.rmdir()
    return []


STALE_AFTER = 600.0
"""s: a staging folder this old was left by an export that was killed (an export takes about a second)."""


_STAGE_NAME = "abcdefghijklmnopqrstuvwxyz0123456789_"
"""The characters of ``tempfile.mkdtemp``'s random part (8 of them)."""


def _is_stage_name(name: str, target: str) -> bool:
    head, tail = f".{target}.", name[len(target) + 2:]
    return (name.startswith(head) and tail[-4:] in (".tmp", ".old") and len(tail) == 12
            and all(ch in _STAGE_NAME for ch in tail[:8]))


def _stage_leftovers(stage: Path) -> list[Path]:
    """What a killed export leaves in its stage besides a plan: atomic writes' ``.<file>.*.tmp`` files and
    the bag's SQLite journal; empty when the stage holds anything else (then it is not removed)."""
    names = {SCHEDULE_FILE, SCHEMA_FILE, RUN_LAB, MANIFEST_FILE}
    lab = {name.split("/", 1)[1] for name in lab_files() if "/" in name}
    out = []
    for entry in stage.iterdir():
        if entry.is_symlink():
            return []
        inside = {BAG_DIR: (*BAG_FILES, "bag.db3-journal"), LAB_PACKAGE: lab}.get(entry.name)
        if inside is not None and entry.is_dir():
            for inner in entry.iterdir():
                temporary = inner.name.startswith(".") and inner.name.endswith(".tmp")
                if inner.is_symlink() or not inner.is_file() or not (inner.name in inside or temporary):
                    return []
                out.append(inner)
            continue
        plan_file = entry.name in names or entry.name.endswith(".csv")
        temporary = entry.name.startswith(".") and entry.name.endswith(".tmp")
        if not entry.is_file() or not (plan_file or temporary):
            return []
        out.append(entry)
    return out


def _remove_stale_stages(target: Path) -> None:
    """Remove the staging folders (``.<name>.XXXXXXXX.tmp``, made by ``tempfile.mkdtemp``) that a killed
    export left beside ``target``: older than ``STALE_AFTER`` and holding nothing but (part of) a plan."""
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        return
    now = time.time()
    for entry in parent.iterdir():
        try:
            st = os.lstat(entry)
            if (not _is_stage_name(entry.name, target.name) or not stat.S_ISDIR(st.st_mode)
                    or now - st.st_mtime < STALE_AFTER):
                continue
            files = _stage_leftovers(entry)
            if not files and any(entry.iterdir()):
                continue
            for f in files:
                f.unlink()
            for inner in (BAG_DIR, LAB_PACKAGE):
                with contextlib.suppress(OSError):
                    (entry / inner).rmdir()
            entry.rmdir()
        except OSError:
            continue


def write_schedule(schedule: Mapping[str, Any], out: str | Path, *, force: bool = False,
                   stamp_ns: int | None = None) -> list[Path]:
    """Write ``schedule.json``, ``schedule.schema.json``, ``<namespace>.csv`` per robot and ``bag/`` into ``out``.

    The plan is written into a hidden folder beside ``out`` and put in its place when complete, as
    one step (``renameat2`` exchange on Linux), so a failure leaves nothing behind (folders this
    made included) and ``out`` never holds a mix of two plans. An existing ``out`` must be empty
    unless ``force``; with ``force`` it may hold only an exported plan (``check_out``), which the
    new one replaces. Returns the paths written.
    """
    out = Path(out)
    check_out(out, force=force)
    text = json.dumps(schedule, indent=2) + "\n"
    try:  # export writes only what the lab's own check accepts (the check rollout-physics --schedule runs too)
        verify_schedule(json.loads(text), layout_of(schedule), source="the schedule", schema=schema_text())
    except GvdnError as exc:
        raise GvdnError(f"export-schedule would write a plan its own check refuses: {exc}") from None
    target = Path(os.path.realpath(out)) if out.exists() else out  # a link to a folder: swap the folder
    _remove_stale_stages(target)
    created = _missing_parents(target)
    stage: Path | None = None
    old: Path | None = None
    names = [SCHEDULE_FILE, SCHEMA_FILE]
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
        umask = os.umask(0)
        os.umask(umask)
        mode = stat.S_IMODE(os.stat(target).st_mode) if target.exists() else 0o777 & ~umask
        os.chmod(stage, mode)  # mkdtemp's folder is private; the schedule is for sharing (or as --out was)
        atomic_write_text(stage / SCHEDULE_FILE, text)
        atomic_write_bytes(stage / SCHEMA_FILE, schema_text().encode())
        for robot in schedule["robots"].values():
            name = f"{robot['namespace']}.csv"
            atomic_write_text(stage / name, csv_text(robot))
            names.append(name)
        write_bag(stage / BAG_DIR, schedule, text, stamp_ns=stamp_ns)
        names.append(BAG_DIR)
        (stage / LAB_PACKAGE).mkdir()
        for name, data in lab_files().items():
            atomic_write_bytes(stage / name, data)
        os.chmod(stage / RUN_LAB, 0o777 & ~umask)
        names += [RUN_LAB, LAB_PACKAGE]
        atomic_write_text(stage / MANIFEST_FILE, manifest_text(read_plan_files(stage)))  # last: it covers the rest
        names.append(MANIFEST_FILE)
        if target.exists():
            check_out(target, force=force)  # again, just before the swap
            old = _swap_in(stage, target)
        else:
            os.rename(stage, target)
        stage = None
    except OSError as exc:
        raise GvdnError(f"cannot write {out}: {exc.strerror or exc}") from None
    except Exception as exc:
        if type(exc).__module__.startswith("rosbags"):
            raise GvdnError(f"cannot write the bag in {out}: {one_line(exc)}") from None
        raise
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        if not target.exists():
            for folder in reversed(created):
                with contextlib.suppress(OSError):
                    folder.rmdir()
    if old is not None:
        try:
            left = _remove_plan(old)
        except OSError as exc:
            left = [f"({exc.strerror or exc})"]
        if left:
            print(f"warning: the replaced plan is kept in {old}: it holds {', '.join(left[:5])}", file=sys.stderr)
    return [out / name for name in names]


def rosbags_version() -> str | None:
    """The installed rosbags version, for the provenance."""
    try:
        return metadata.version("rosbags")
    except metadata.PackageNotFoundError:
        return None
