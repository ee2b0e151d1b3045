"""compare-run on a bag the project writes itself from a simulated run with known offsets (blue shifted
+0.05 m in x, green delayed 2.0 s, red and yellow exact): the offsets come back, the .rrd reads back with
both layers, and bad input is one ``error:`` line with exit status 2."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rerun.chunk import RrdReader
from rosbags.rosbag2 import Writer

from gvdn.policy import load_policy
from sim2real.compare import AMCL_TYPE, TF_TYPE, main
from sim2real.executor import layout_of
from sim2real.lab import quat_yaw
from sim2real.layout import GridLayout
from sim2real.plan import play_grid
from sim2real.rollout import RolloutConfig, run_schedule
from sim2real.schedule import TYPESTORE, build_schedule

T0 = 1_700_000_000 * 10**9
SHIFT = {"blue": (0.05, 0.0)}
DELAY = {"green": 2.0}


class _Poses:
    """Hooks that keep the true poses at every physics sample and ignore the rest."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.poses: list[np.ndarray] = []

    def sample(self, *, t: float, step: int, position: np.ndarray, quat: np.ndarray, **_: Any) -> None:
        self.t.append(t)
        yaw = quat_yaw(w=quat[:, 3], x=quat[:, 0], y=quat[:, 1], z=quat[:, 2])
        self.poses.append(np.column_stack([position[:, :2], yaw]))

    def grid_step(self, **_: Any) -> None: ...
    def step_done(self, **_: Any) -> None: ...
    def event(self, **_: Any) -> None: ...
    def contact(self, **_: Any) -> None: ...
    def interval(self, **_: Any) -> None: ...
    def wait(self, **_: Any) -> None: ...


def _quat(yaw: float) -> Any:
    return TYPESTORE.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _header(ns: int, frame: str) -> Any:
    t = TYPESTORE.types
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=frame)


def _amcl(ns: int, x: float, y: float, yaw: float) -> Any:
    t = TYPESTORE.types
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=_quat(yaw))
    return t[AMCL_TYPE](header=_header(ns, "map"), pose=t["geometry_msgs/msg/PoseWithCovariance"](
        pose=pose, covariance=np.zeros(36)))


def _tf(ns: int, robot: str, x: float, y: float, yaw: float) -> Any:
    t = TYPESTORE.types
    tr = t["geometry_msgs/msg/Transform"](translation=t["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
                                          rotation=_quat(yaw))
    return t[TF_TYPE](transforms=[t["geometry_msgs/msg/TransformStamped"](
        header=_header(ns, "map"), child_frame_id=f"{robot}/base_link", transform=tr)])


def write_lab_bag(path: Path, doc: dict[str, Any], hooks: _Poses, *, topic: str = "amcl",
                  skip: tuple[str, ...] = ()) -> None:
    """A bag of the simulated true poses in each robot's map frame, with ``SHIFT`` and ``DELAY`` applied."""
    layout = layout_of(doc)
    poses = np.stack(hooks.poses)
    with Writer(path, version=8) as writer:
        conns = {}
        for robot in doc["robots"]:
            if robot in skip:
                continue
            if topic == "amcl":
                conns[robot] = writer.add_connection(f"/{robot}/amcl_pose", AMCL_TYPE, typestore=TYPESTORE)
            elif "tf" not in conns:
                conns["tf"] = writer.add_connection("/tf", TF_TYPE, typestore=TYPESTORE)
        rows = []
        for i, robot in enumerate(doc["robots"]):
            if robot in skip:
                continue
            xy = layout.to_map(poses[:, i, :2] + SHIFT.get(robot, (0.0, 0.0)), robot)
            for k, t in enumerate(hooks.t):
                rows.append((T0 + round((t + DELAY.get(robot, 0.0)) * 1e9), robot, *xy[k], poses[k, i, 2]))
        for ns, robot, x, y, yaw in sorted(rows):
            if topic == "amcl":
                writer.write(conns[robot], ns, TYPESTORE.serialize_cdr(_amcl(ns, x, y, yaw), AMCL_TYPE))
            else:
                writer.write(conns["tf"], ns, TYPESTORE.serialize_cdr(_tf(ns, robot, x, y, yaw), TF_TYPE))


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], _Poses]:
    root = tmp_path_factory.mktemp("compare")
    policy = load_policy("fig2i")
    doc = build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2i",
                         policy_label="x", policy_file=None)
    (root / "plan").mkdir()
    (root / "plan" / "schedule.json").write_text(json.dumps(doc), encoding="utf-8")
    hooks = _Poses()
    assert run_schedule(schedule=doc, config=RolloutConfig(), hooks=hooks).completed
    write_lab_bag(root / "bag", doc, hooks)
    return root, doc, hooks


def _run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def _check_offsets(report: dict[str, Any]) -> None:
    robots = report["robots"]
    for name, rb in robots.items():
        assert rb["reached"] == len(rb["waypoints"]), name
    blue = robots["blue"]
    assert blue["error_vs_sim"]["mean"] == pytest.approx(0.05, abs=0.01)
    green = [w["arrival_delta"] for w in robots["green"]["waypoints"]]
    assert all(abs(d - 2.0) <= 0.2 for d in green), green
    for name in ("red", "yellow"):
        rb = robots[name]
        assert rb["error_vs_sim"]["max"] <= 0.01, (name, rb["error_vs_sim"])
        assert all(abs(w["arrival_delta"]) <= 0.1 for w in rb["waypoints"]), name
    assert robots["green"]["error_vs_sim"]["max"] <= 0.01
    assert report["summary"]["order_agrees"]


def test_compare_run_recovers_the_known_offsets(lab: tuple[Path, dict[str, Any], _Poses], capsys) -> None:
    root, _, _ = lab
    out, rep = root / "compare.rrd", root / "compare.json"
    assert _run(["--bag", str(root / "bag"), "--schedule", str(root / "plan"), "--out", str(out),
                 "--report", str(rep)]) == 0
    printed = capsys.readouterr().out
    assert "blue" in printed and "agree" in printed
    report = json.loads(rep.read_text(encoding="utf-8"))
    _check_offsets(report)
    entities = {chunk.entity_path for chunk in RrdReader(out).store().stream()}
    for path in ("/world/robots_real/blue", "/world/robots/blue", "/plots/step_duration_real/green",
                 "/plots/position_error/blue"):
        assert path in entities, path
    assert not list(root.glob(".compare.rrd.*"))


def test_compare_run_reads_tf(lab: tuple[Path, dict[str, Any], _Poses], tmp_path: Path) -> None:
    root, doc, hooks = lab
    write_lab_bag(tmp_path / "bag", doc, hooks, topic="tf")
    rep = tmp_path / "r.json"
    assert _run(["--bag", str(tmp_path / "bag"), "--schedule", str(root / "plan" / "schedule.json"),
                 "--topic", "tf", "--report", str(rep)]) == 0
    _check_offsets(json.loads(rep.read_text(encoding="utf-8")))


def test_bad_input_is_one_error_line(lab: tuple[Path, dict[str, Any], _Poses], tmp_path: Path, capsys) -> None:
    root, doc, hooks = lab
    plan, bag = str(root / "plan"), str(root / "bag")

    def refused(argv: list[str], *needles: str) -> None:
        assert _run(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, err
        for needle in needles:
            assert needle in err, err

    refused(["--bag", str(tmp_path / "nope"), "--schedule", plan], "no bag")
    refused(["--bag", bag, "--schedule", str(tmp_path / "nope")], "no schedule")
    refused(["--bag", bag, "--schedule", plan, "--topic", "tf"], "/tf")
    write_lab_bag(tmp_path / "partial", doc, hooks, skip=("yellow",))
    refused(["--bag", str(tmp_path / "partial"), "--schedule", plan], "/yellow/amcl_pose")
    write_lab_bag(tmp_path / "tf_partial", doc, hooks, topic="tf", skip=("red",))
    refused(["--bag", str(tmp_path / "tf_partial"), "--schedule", plan, "--topic", "tf"], "red", "never seen")
    (tmp_path / "bogus").mkdir()
    refused(["--bag", str(tmp_path / "bogus"), "--schedule", plan], "cannot read the bag")
    refused(["--bag", bag], "--schedule")
