"""compare-run on a bag that ``scripts/example_bag.py`` writes from a simulated run with known offsets (blue
shifted +0.05 m in x, green delayed 2.0 s, red and yellow exact): the offsets come back, the .rrd reads
back with both layers, and bad input (garbage poses included) is one ``error:`` line with exit status 2."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rerun.chunk import RrdReader

from gvdn.policy import load_policy
from gvdn_lab.errors import GvdnError
from gvdn_lab.layout import GridLayout
from sim2real.compare import main
from sim2real.plan import play_grid
from sim2real.pose_bag import AMCL_TYPE, TF_TYPE, pick_topic, record_command, write_pose_bag
from sim2real.schedule import build_schedule

SHIFT = {"blue": (0.05, 0.0)}
DELAY = {"green": 2.0}
EXAMPLE_BAG = Path(__file__).resolve().parents[1] / "scripts" / "example_bag.py"


def example_bag(out: Path, plan: Path, *extra: str) -> subprocess.CompletedProcess:
    """``scripts/example_bag.py``, as a user runs it: blue shifted +0.05 m in x, green 2 s late (its defaults),
    30 poses a second (the simulation's recording rate, so arrivals compare to a tick)."""
    return subprocess.run([sys.executable, str(EXAMPLE_BAG), "--schedule", str(plan), "--out", str(out),
                           "--rate", "30", *extra], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    root = tmp_path_factory.mktemp("compare")
    policy = load_policy("fig2i")
    doc = build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2i",
                         policy_label="x", policy_file=None)
    (root / "plan").mkdir()
    (root / "plan" / "schedule.json").write_text(json.dumps(doc), encoding="utf-8")
    made = example_bag(root / "bag", root / "plan")
    assert made.returncode == 0, made.stderr
    return root, doc


def _poses_bag(path: Path, doc: dict[str, Any], *, xy: tuple[float, float], topics: tuple[str, ...] = ("amcl",),
               skip: tuple[str, ...] = ()) -> None:
    """A bag in which every robot reports the map pose ``xy`` (non-finite or far away, to be refused) 20 times."""
    poses = {r: np.tile([*xy, 0.0], (20, 1)) for r in doc["robots"] if r not in skip}
    write_pose_bag(path, doc, times=np.arange(20) * 0.1, map_poses=poses, start_ns=10**18, topics=topics)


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


def test_compare_run_recovers_the_known_offsets(lab: tuple[Path, dict[str, Any]], capsys,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The lab-free path: example_bag.py's bag (AMCL and /tf, as the lab records), compare-run's defaults."""
    root, _ = lab
    monkeypatch.chdir(root)
    assert _run(["--bag", "bag", "--schedule", "plan"]) == 0
    printed = capsys.readouterr().out
    assert "blue" in printed and "agree" in printed and "poses from amcl" in printed
    out, rep = root / "compare-bag.rrd", root / "compare-bag.json"  # the defaults: named after the bag
    assert f"report: {rep.name}" in printed and f"recording: {out.name}" in printed
    report = json.loads(rep.read_text(encoding="utf-8"))
    _check_offsets(report)
    assert report["topic"] == "amcl" and report["run"]["versions"]["mujoco"] and "git" in report["run"]
    entities = {chunk.entity_path for chunk in RrdReader(out).store().stream()}
    for path in ("/world/robots_real/blue", "/world/robots/blue", "/plots/step_duration_real/green",
                 "/plots/position_error/blue"):
        assert path in entities, path
    assert not list(root.glob(".compare*"))
    assert _run(["--bag", "bag", "--schedule", "plan", "--seed", "1"]) == 2  # another comparison, same names
    assert "holds another run" in capsys.readouterr().err


@pytest.mark.slow  # a few seconds: the full tier runs it
def test_compare_run_reads_tf_when_the_bag_has_no_amcl(lab: tuple[Path, dict[str, Any]], tmp_path: Path,
                                                       capsys) -> None:
    root, _ = lab
    assert example_bag(tmp_path / "bag", root / "plan", "--topics", "tf").returncode == 0
    rep = tmp_path / "r.json"
    assert _run(["--bag", str(tmp_path / "bag"), "--schedule", str(root / "plan" / "schedule.json"),
                 "--report", str(rep), "--no-record"]) == 0
    assert "poses from tf" in capsys.readouterr().out and not list(tmp_path.glob("*.rrd"))
    report = json.loads(rep.read_text(encoding="utf-8"))
    assert report["topic"] == "tf"
    _check_offsets(report)


def test_the_recording_command_records_what_compare_run_reads(lab: tuple[Path, dict[str, Any]]) -> None:
    _, doc = lab
    line = record_command(doc)
    assert line == ("ros2 bag record -o lab_bag /tf /red/tf /red/amcl_pose /blue/tf /blue/amcl_pose /green/tf "
                    "/green/amcl_pose /yellow/tf /yellow/amcl_pose")
    assert pick_topic({"/tf": TF_TYPE}, doc) == "tf"
    assert pick_topic({"/tf": TF_TYPE, **{f"/{r}/amcl_pose": AMCL_TYPE for r in doc["robots"]}}, doc) == "amcl"
    readme = (Path(__file__).resolve().parents[1] / "sim2real" / "README.md").read_text(encoding="utf-8")
    assert line in readme


@pytest.mark.parametrize(("xy", "what"), [((math.nan, 0.5), "not finite"), ((1e300, 1e300), "not in the lab"),
                                          ((30.0, 0.0), "not in the lab")])
def test_garbage_poses_are_refused_with_topic_and_time(lab: tuple[Path, dict[str, Any]], tmp_path: Path, capsys,
                                                       xy: tuple[float, float], what: str) -> None:
    root, doc = lab
    _poses_bag(tmp_path / "bag", doc, xy=xy)
    assert _run(["--bag", str(tmp_path / "bag"), "--schedule", str(root / "plan"), "--no-record",
                 "--report", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: /red/amcl_pose: red's pose at 0.00 s") and what in err and err.count("\n") == 1
    assert not (tmp_path / "r.json").exists()


def test_a_header_stamp_off_the_recorders_clock_is_refused(lab: tuple[Path, dict[str, Any]], tmp_path: Path,
                                                           capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    """One pose stamped a million seconds before it was recorded would make every time a lie."""
    import sim2real.pose_bag as pose_bag

    root, doc = lab
    made = pose_bag.amcl_message
    calls = {"n": 0}

    def shifted(stamp_ns: int, *args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        return made(stamp_ns - 10**15 if calls["n"] == 7 else stamp_ns, *args, **kwargs)

    monkeypatch.setattr(pose_bag, "amcl_message", shifted)
    _poses_bag(tmp_path / "bag", doc, xy=(0.8, -0.8))
    assert _run(["--bag", str(tmp_path / "bag"), "--schedule", str(root / "plan"), "--no-record",
                 "--report", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "off the recorder's clock" in err and err.startswith("error: /") and err.count("\n") == 1
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("case", ["odom frame", "repeated stamps", "one pose", "two robots in one place"])
def test_tracks_that_cannot_be_a_run_are_refused(lab: tuple[Path, dict[str, Any]], tmp_path: Path, capsys,
                                                 monkeypatch: pytest.MonkeyPatch, case: str) -> None:
    import sim2real.pose_bag as pose_bag

    root, doc = lab
    times = np.arange(20) * 0.1
    if case == "odom frame":
        monkeypatch.setattr(pose_bag, "MAP_FRAME", "odom")
    elif case == "repeated stamps":
        times = np.repeat(np.arange(10) * 0.1, 2)
    elif case == "one pose":
        times = times[:1]
    poses = {r: np.tile([0.8, -0.8, 0.0], (len(times), 1)) for r in doc["robots"]}
    write_pose_bag(tmp_path / "bag", doc, times=times, map_poses=poses, start_ns=10**18, topics=("amcl",))
    assert _run(["--bag", str(tmp_path / "bag"), "--schedule", str(root / "plan"), "--no-record",
                 "--report", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    want = {"odom frame": "not map", "repeated stamps": "go back or repeat", "one pose": "only 1 pose",
            "two robots in one place": "closer than one shell radius"}[case]
    assert want in err and err.startswith("error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "r.json").exists()


def test_a_robot_that_stops_publishing_still_stands_where_it_was(lab: tuple[Path, dict[str, Any]], tmp_path: Path,
                                                                 capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    """Blue's poses stamped 25 s late (within the clock check) begin after red's end, on the spot red stands."""
    import sim2real.pose_bag as pose_bag

    root, doc = lab
    made = pose_bag.amcl_message
    blue = {"xy": (0.8, -0.8)}

    def late_blue(stamp_ns: int, x: float, y: float, yaw: float, **kwargs: Any) -> Any:
        late = (x, y) == blue["xy"] and late_blue.turn % 4 == 0  # rows go by stamp, then name: blue first
        late_blue.turn += 1
        return made(stamp_ns + (25 * 10**9 if late else 0), x, y, yaw, **kwargs)

    late_blue.turn = 0
    monkeypatch.setattr(pose_bag, "amcl_message", late_blue)
    spots = {"red": (0.8, -0.8), "blue": (0.8, -0.8), "green": (2.4, -0.8), "yellow": (4.0, -0.8)}
    poses = {r: np.tile([*spots[r], 0.0], (20, 1)) for r in doc["robots"]}
    write_pose_bag(tmp_path / "bag", doc, times=np.arange(20) * 0.1, map_poses=poses, start_ns=10**18,
                   topics=("amcl",))
    assert _run(["--bag", str(tmp_path / "bag"), "--schedule", str(root / "plan"), "--no-record",
                 "--report", str(tmp_path / "r.json")]) == 2
    assert "red and blue 0.000 m apart" in capsys.readouterr().err


def test_bad_input_is_one_error_line(lab: tuple[Path, dict[str, Any]], tmp_path: Path, capsys) -> None:
    root, doc = lab
    plan, bag = str(root / "plan"), str(root / "bag")

    def refused(argv: list[str], *needles: str) -> None:
        assert _run([*argv, "--no-record", "--report", str(tmp_path / "r.json")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, err
        for needle in needles:
            assert needle in err, err

    refused(["--bag", str(tmp_path / "nope"), "--schedule", plan], "no bag")
    refused(["--bag", bag, "--schedule", str(tmp_path / "nope")], "no schedule")
    _poses_bag(tmp_path / "amcl_only", doc, xy=(0.0, 0.0))
    refused(["--bag", str(tmp_path / "amcl_only"), "--schedule", plan, "--topic", "tf"], "/tf")
    _poses_bag(tmp_path / "partial", doc, xy=(0.0, 0.0), skip=("yellow",))
    refused(["--bag", str(tmp_path / "partial"), "--schedule", plan], "/yellow/amcl_pose", "ros2 bag record")
    refused(["--bag", str(tmp_path / "partial"), "--schedule", plan, "--topic", "amcl"], "/yellow/amcl_pose")
    _poses_bag(tmp_path / "tf_partial", doc, xy=(0.0, 0.0), topics=("tf",), skip=("red",))
    refused(["--bag", str(tmp_path / "tf_partial"), "--schedule", plan], "red", "never seen")
    (tmp_path / "bogus").mkdir()
    refused(["--bag", str(tmp_path / "bogus"), "--schedule", plan], "cannot read the bag")
    assert _run(["--bag", bag]) == 2 and "--schedule" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


@pytest.mark.slow  # a few seconds: the full tier runs it
def test_example_bag_refuses_bad_input(lab: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    root, _ = lab
    for extra, needle in ((("--shift", "purple:1,0"), "no robot purple"), (("--delay", "green:x"), "--delay"),
                          (("--topics", "odom"), "--topics")):
        made = example_bag(tmp_path / "b", root / "plan", *extra)
        assert made.returncode == 2 and needle in made.stderr and made.stderr.count("\n") == 1, made.stderr
    assert example_bag(root / "bag", root / "plan").returncode == 2  # exists: never overwritten


def test_a_bag_whose_metadata_is_a_fifo_is_one_error_line(lab: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    root, _ = lab
    bag = tmp_path / "bag"
    bag.mkdir()
    os.mkfifo(bag / "metadata.yaml")
    done = subprocess.run([sys.executable, "-m", "sim2real.compare", "--bag", str(bag), "--schedule",
                           str(root / "plan"), "--no-record", "--report", str(tmp_path / "r.json")],
                          capture_output=True, text=True, timeout=60)  # a reader that opened the FIFO would hang
    assert done.returncode == 2 and done.stderr.startswith("error: ") and done.stderr.count("\n") == 1, done.stderr
    assert "metadata.yaml" in done.stderr


@pytest.mark.parametrize(("spoil", "what"), [
    (lambda track: track["x"].__setitem__(1, "1.5"), "is not lists t, x, y, yaw of numbers"),
    (lambda track: track["y"].__setitem__(0, True), "is not lists t, x, y, yaw of numbers"),
    (lambda track: track["t"].__setitem__(1, 1e12), "outside a lab run"),
    (lambda track: track["yaw"].pop(), "of one length"),
    (lambda track: track["x"].__setitem__(1, 10 ** 400), "an integer beyond any float"),
    (lambda track: track["yaw"].__setitem__(1, 1e300), "a heading beyond 100 rad")])
def test_a_lab_run_report_is_read_with_strict_numbers(lab: tuple[Path, dict[str, Any]], tmp_path: Path, spoil,
                                                       what: str) -> None:
    """compare-run --lab-run takes numbers as numbers only (no strings, no booleans) and times of a lab run."""
    from gvdn_lab.runner import SCHEMA as LAB_RUN_SCHEMA
    from gvdn_lab.runner import schedule_digest
    from sim2real.compare import read_lab_run

    _, doc = lab
    track = {}
    for name, robot in doc["robots"].items():
        track[name] = {"t": [0.0, 0.1], "x": [robot["start"]["x"]] * 2, "y": [robot["start"]["y"]] * 2,
                       "yaw": [0.0, 0.0], "sigma": [0.01, 0.01]}
    report = {"schema": LAB_RUN_SCHEMA, "schedule": {"sha256": schedule_digest(doc)}, "track": track}
    path = tmp_path / "lab_run.json"
    path.write_text(json.dumps(report))
    assert set(read_lab_run(path, doc)) == set(doc["robots"])  # as written, it is read
    spoil(track["red"])
    path.write_text(json.dumps(report))
    with pytest.raises(GvdnError, match=what):
        read_lab_run(path, doc)
    for schedule in ([1], "x"):  # not even an object where the schedule's digest goes
        path.write_text(json.dumps({**report, "schedule": schedule}))
        with pytest.raises(GvdnError, match="the run of another schedule"):
            read_lab_run(path, doc)
