"""A ROS 2 bag of the robots' map-frame poses, the topics a lab records and ``compare-run`` reads.

Per robot namespace ``ns``: ``/<ns>/amcl_pose`` (``geometry_msgs/msg/PoseWithCovarianceStamped``,
frame ``map``, as nav2's AMCL publishes it) and, on ``/tf``, ``map`` -> ``<ns>/base_link``
(``tf2_msgs/msg/TFMessage``). The lab records them with

    ros2 bag record -o lab_bag /tf /red/tf /red/amcl_pose /blue/tf /blue/amcl_pose /green/tf /green/amcl_pose \
        /yellow/tf /yellow/amcl_pose

(``record_command`` writes that line for a schedule); ``write_pose_bag`` writes such a bag without ROS
(``scripts/example_bag.py``: a simulated run with known offsets and delays, to try ``compare-run``
without a lab). ``pick_topic`` chooses what to read from a bag: AMCL when every robot has it, else
``/tf``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Writer

from gvdn.errors import GvdnError
from sim2real.schedule import TYPESTORE

AMCL_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_TOPIC = "/tf"
TOPICS = ("amcl", "tf")
MAP_FRAME = "map"
BAG_VERSION = 8


def amcl_topic(namespace: str) -> str:
    """The AMCL pose topic of one robot namespace."""
    return f"/{namespace}/amcl_pose"


def base_frame(namespace: str) -> str:
    """The robot's body frame on ``/tf`` (TurtleBot4 namespaces its frames)."""
    return f"{namespace}/base_link"


def namespaces(schedule: Mapping[str, Any]) -> dict[str, str]:
    """robot -> its ROS namespace, from an exported schedule."""
    return {name: str(r["namespace"]) for name, r in schedule["robots"].items()}


def record_command(schedule: Mapping[str, Any], *, out: str = "lab_bag") -> str:
    """The ``ros2 bag record`` line for a lab run: every topic ``compare-run`` can read for this schedule (each
    robot's ``amcl_pose``; ``/tf`` where a tracking system publishes map -> ``<namespace>/base_link``), and each
    namespaced robot's own transform tree (``/<namespace>/tf``, for the record)."""
    per_robot = [t for ns in namespaces(schedule).values() for t in (f"/{ns.strip('/')}/tf", amcl_topic(ns))]
    topics = [TF_TOPIC, *per_robot]
    return f"ros2 bag record -o {out} " + " ".join(topics)


def pick_topic(types: Mapping[str, str], schedule: Mapping[str, Any]) -> str:
    """``amcl`` when the bag (topic -> message type) has every robot's AMCL poses, else ``tf`` when it
    has ``/tf``; else ``GvdnError`` naming what is missing."""
    want = [amcl_topic(ns) for ns in namespaces(schedule).values()]
    if all(types.get(t) == AMCL_TYPE for t in want):
        return "amcl"
    if types.get(TF_TOPIC) == TF_TYPE:
        return "tf"
    missing = [t for t in want if types.get(t) != AMCL_TYPE]
    have = ", ".join(f"{t} ({types[t]})" for t in sorted(types)) or "no topics"
    raise GvdnError(f"the bag has neither every robot's AMCL poses (missing {', '.join(missing)} as {AMCL_TYPE}) "
                    f"nor {TF_TOPIC}; it has {have} (record it with: {record_command(schedule)})")


def _time(ns: int) -> Any:
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _quat(yaw: float) -> Any:
    return TYPESTORE.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _header(ns: int) -> Any:
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=_time(ns), frame_id=MAP_FRAME)


def amcl_message(stamp_ns: int, x: float, y: float, yaw: float, *, sigma: float = 0.0) -> Any:
    """An AMCL pose at map ``x, y, yaw`` with position variance ``sigma**2`` on x and y."""
    t = TYPESTORE.types
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=_quat(yaw))
    covariance = np.zeros(36)
    covariance[0] = covariance[7] = sigma**2
    return t[AMCL_TYPE](header=_header(stamp_ns),
                        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=covariance))


def tf_message(stamp_ns: int, namespace: str, x: float, y: float, yaw: float) -> Any:
    """One ``map`` -> ``<namespace>/base_link`` transform."""
    t = TYPESTORE.types
    tr = t["geometry_msgs/msg/Transform"](translation=t["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
                                          rotation=_quat(yaw))
    return t[TF_TYPE](transforms=[t["geometry_msgs/msg/TransformStamped"](
        header=_header(stamp_ns), child_frame_id=base_frame(namespace), transform=tr)])


class PoseTrace:
    """Recording hooks (``sim2real.report.Hooks``) that keep a simulated run's true world poses and ignore
    the rest: ``t`` (T,) s and ``poses`` (T, n, 3) world x, y, yaw."""

    def __init__(self) -> None:
        self._t: list[float] = []
        self._poses: list[np.ndarray] = []

    def sample(self, *, t: float, step: int, position: np.ndarray, quat: np.ndarray, **_: Any) -> None:
        x, y, z, w = quat.T  # Rerun's order
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        self._t.append(t)
        self._poses.append(np.column_stack([position[:, :2], yaw]))

    @property
    def t(self) -> np.ndarray:
        return np.asarray(self._t, dtype=float)

    @property
    def poses(self) -> np.ndarray:
        return np.stack(self._poses)

    def grid_step(self, **_: Any) -> None: ...
    def step_done(self, **_: Any) -> None: ...
    def event(self, **_: Any) -> None: ...
    def contact(self, **_: Any) -> None: ...
    def interval(self, **_: Any) -> None: ...
    def wait(self, **_: Any) -> None: ...
    def move(self, **_: Any) -> None: ...


def write_pose_bag(path: str | Path, schedule: Mapping[str, Any], *, times: Sequence[float],
                   map_poses: Mapping[str, np.ndarray], start_ns: int, topics: Sequence[str] = TOPICS) -> None:
    """Write a bag (a folder that must not exist) of each robot's map-frame poses.

    ``times`` (T,) s after ``start_ns``; ``map_poses[robot]`` (T, 3) map x, y, yaw; ``topics``: amcl, tf
    or both. Messages are written in stamp order, as a recorder receives them.
    """
    ns = namespaces(schedule)
    unknown = [t for t in topics if t not in TOPICS]
    if unknown or not topics:
        raise GvdnError(f"topics must be among {', '.join(TOPICS)}, got {', '.join(topics) or 'none'}")
    stamps = [start_ns + round(float(t) * 1e9) for t in times]
    with Writer(Path(path), version=BAG_VERSION) as writer:
        amcl = ({robot: writer.add_connection(amcl_topic(ns[robot]), AMCL_TYPE, typestore=TYPESTORE)
                 for robot in map_poses} if "amcl" in topics else {})
        tf = writer.add_connection(TF_TOPIC, TF_TYPE, typestore=TYPESTORE) if "tf" in topics else None
        rows = sorted((stamps[k], robot, k) for robot in map_poses for k in range(len(stamps)))
        for stamp, robot, k in rows:
            x, y, yaw = (float(v) for v in map_poses[robot][k])
            if robot in amcl:
                writer.write(amcl[robot], stamp, TYPESTORE.serialize_cdr(amcl_message(stamp, x, y, yaw), AMCL_TYPE))
            if tf is not None:
                writer.write(tf, stamp, TYPESTORE.serialize_cdr(tf_message(stamp, ns[robot], x, y, yaw), TF_TYPE))
