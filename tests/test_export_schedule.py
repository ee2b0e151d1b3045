"""export-schedule: the fig2i schedule pinned by a golden file, its bag read back, its schema, its waits and
dispatch order against the dependency graph, map frames, namespaces, and its refusals.

Regenerate the golden file (after checking the change by eye against the dependency graph) with
``GVDN_UPDATE_GOLDEN=1 python -m pytest tests/test_export_schedule.py -k golden``.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import hashlib
import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from gvdn.policy import shipped_policy_path
from gvdn_lab.adg import DependencyGraph, build_graph
from gvdn_lab.layout import GridLayout, MapFrame
from sim2real.cli import resolve_policy
from sim2real.plan import play_grid
from sim2real.pose_bag import write_pose_bag
from sim2real.schedule import CSV_COLUMNS, read_bag, schema_text
from sim2real.schedule_cli import main

GOLDEN = Path(__file__).parent / "golden" / "fig2i_schedule.json"
TOPICS = {"/red/plan", "/blue/plan", "/green/plan", "/yellow/plan", "/schedule"}
FILES = {"schedule.json", "schedule.schema.json", "red.csv", "blue.csv", "green.csv", "yellow.csv", "bag", "run_lab.py",
         "gvdn_lab", "manifest.json"}


def _main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals exit from the parser, with one line too
        return int(exc.code or 0)


def _export(out: Path, *extra: str) -> dict[str, Any]:
    assert _main(["--graph", "fig2i", "--out", str(out), *extra]) == 0
    return json.loads((out / "schedule.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("export") / "plan"
    return out, _export(out)


@pytest.fixture(scope="module")
def fig2i_graph() -> DependencyGraph:
    return build_graph(play_grid(resolve_policy("fig2i", None).policy).trace)


def _portable(doc: dict[str, Any]) -> dict[str, Any]:
    """The schedule without what differs by machine: provenance, and the shipped policy's install path."""
    doc = copy.deepcopy(doc)
    doc.pop("provenance")
    doc["policy"].pop("file")
    return doc


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def test_fig2i_schedule_matches_the_golden_file(exported: tuple[Path, dict[str, Any]]) -> None:
    out, doc = exported
    assert {p.name for p in out.iterdir()} == FILES
    got = _portable(doc)
    if os.environ.get("GVDN_UPDATE_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(got, indent=2) + "\n", encoding="utf-8")
    assert got == json.loads(GOLDEN.read_text(encoding="utf-8"))
    # the policy hash is the shipped file's; the default layout has no file
    assert doc["policy"]["sha256"] == hashlib.sha256(shipped_policy_path("fig2i").read_bytes()).hexdigest()
    assert doc["layout_file"] == {"path": None, "sha256": None}
    assert doc["provenance"]["command"].endswith(f"--graph fig2i --out {out}")
    assert doc["provenance"]["versions"]["rosbags"]


def test_golden_plan_facts(exported: tuple[Path, dict[str, Any]]) -> None:
    """What the golden file says, spelled out: fig2i's grid plan and two same-step followers."""
    doc = exported[1]
    assert doc["plan"] == {"grid_steps": 16, "crossing_order": ["yellow", "blue", "green", "red"],
                           "arrival_step": {"red": 16, "blue": 9, "green": 14, "yellow": 7},
                           "moves": 32, "dependencies": 37}
    blue = doc["robots"]["blue"]["waypoints"]
    assert blue[3]["id"] == "blue#3" and blue[3]["from"] == [1, 3] and blue[3]["to"] == [1, 2]
    assert (blue[3]["x"], blue[3]["y"], blue[3]["yaw_deg"]) == (1.6, -0.8, 180.0)  # west along the bridge
    assert blue[3]["wait_for"] == [{"robot": "yellow", "waypoint": "yellow#4", "cell": [1, 2],
                                    "text": "wait until yellow has left cell (1, 2)"}]
    assert blue[0]["yaw_deg"] == -90.0  # south, from (0, 5) to (1, 5)
    follows = {d["step"]: d["follows"] for d in doc["dispatch"] if d["follows"]}
    assert follows == {8: [{"leader": "blue#5", "follower": "green#2", "cell": [1, 1]}],
                       9: [{"leader": "red#1", "follower": "blue#6", "cell": [0, 0]}]}


def test_bag_holds_one_path_per_robot_and_the_schedule(exported: tuple[Path, dict[str, Any]]) -> None:
    out, doc = exported
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(out / "bag") as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            **{f"/{r}/plan": "nav_msgs/msg/Path" for r in doc["robots"]}, "/schedule": "std_msgs/msg/String"}
        assert {t: info.msgcount for t, info in reader.topics.items()} == dict.fromkeys(TOPICS, 1)
        assert reader.message_count == 5
        messages = {c.topic: typestore.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()}
    assert messages["/schedule"].data == (out / "schedule.json").read_text(encoding="utf-8")
    for name, robot in doc["robots"].items():
        path = messages[f"/{robot['namespace']}/plan"]
        assert path.header.frame_id == "map"
        assert len(path.poses) == len(robot["waypoints"]) > 0
        for pose, w in zip(path.poses, robot["waypoints"], strict=True):
            assert pose.header.frame_id == "map", name
            p, q = pose.pose.position, pose.pose.orientation
            assert (p.x, p.y, p.z) == (w["x"], w["y"], 0.0)
            assert (q.x, q.y) == (0.0, 0.0) and q.z**2 + q.w**2 == pytest.approx(1.0)
            assert 2 * math.atan2(q.z, q.w) == pytest.approx(w["yaw"], abs=1e-12)
    contents = read_bag(out / "bag")  # the module's own reader agrees
    assert contents.schedule == doc and set(contents.types) == TOPICS
    assert contents.plans["/red/plan"] == [(w["x"], w["y"], pytest.approx(w["yaw"], abs=1e-12))
                                           for w in doc["robots"]["red"]["waypoints"]]
    assert all(frames == {"map"} for frames in contents.frames.values())


def test_schedule_validates_against_its_schema(exported: tuple[Path, dict[str, Any]]) -> None:
    out, doc = exported
    schema = json.loads((out / "schedule.schema.json").read_text(encoding="utf-8"))
    assert schema == json.loads(schema_text())  # the shipped file, copied
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    validator.validate(doc)
    bad = copy.deepcopy(doc)
    del bad["robots"]["blue"]["waypoints"][3]["x"]
    with pytest.raises(jsonschema.ValidationError, match="'x' is a required property"):
        validator.validate(bad)
    for edit in (lambda d: d.update(schema="gvdn.schedule/2"),
                 lambda d: d["robots"]["red"]["waypoints"][0].update(frame="odom"),
                 lambda d: d["robots"]["red"]["waypoints"][0]["wait_for"].append({"robot": "red"}),
                 lambda d: d["dispatch"][0]["order"].append("purple#1"),
                 lambda d: d["robots"]["green"]["waypoints"][1].update(to=[3, 1])):
        bad = copy.deepcopy(doc)
        edit(bad)
        assert not validator.is_valid(bad)


def test_every_dependency_is_a_wait_and_leaders_are_dispatched_first(
    exported: tuple[Path, dict[str, Any]], fig2i_graph: DependencyGraph
) -> None:
    doc = exported[1]
    robots = list(doc["robots"].values())
    waits = {(w["id"], d["waypoint"], tuple(d["cell"])) for r in robots for w in r["waypoints"] for d in w["wait_for"]}
    assert waits == {(d.after.name, d.before.name, d.cell) for d in fig2i_graph.edges}
    for i, robot in enumerate(robots):
        assert [w["id"] for w in robot["waypoints"]] == [m.name for m in fig2i_graph.moves[i]]
    assert [d["step"] for d in doc["dispatch"]] == list(range(1, 17))
    for d in doc["dispatch"]:
        moves = {m.name for ms in fig2i_graph.moves for m in ms if m.step == d["step"]}
        assert set(d["order"]) == moves and len(d["order"]) == len(moves)
    same_step = [d for d in fig2i_graph.edges if d.before.step == d.after.step]
    assert len(same_step) == 2  # blue#5 -> green#2 at step 8, red#1 -> blue#6 at step 9
    for dep in same_step:
        order = doc["dispatch"][dep.after.step - 1]["order"]
        assert order.index(dep.before.name) < order.index(dep.after.name)


def test_csv_per_robot_matches_the_waypoints(exported: tuple[Path, dict[str, Any]]) -> None:
    out, doc = exported
    for robot in doc["robots"].values():
        with (out / f"{robot['namespace']}.csv").open(encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(f))
        assert list(rows[0]) == list(CSV_COLUMNS)
        assert len(rows) == len(robot["waypoints"])
        for row, w in zip(rows, robot["waypoints"], strict=True):
            assert [int(row[k]) for k in ("index", "step", "from_row", "from_col", "to_row", "to_col")] == [
                w["index"], w["step"], *w["from"], *w["to"]]
            assert [float(row[k]) for k in ("x", "y", "yaw_rad", "yaw_deg")] == [w["x"], w["y"], w["yaw"], w["yaw_deg"]]
            assert row["wait_for"] == ";".join(f"{d['waypoint']}@{d['cell'][0]},{d['cell'][1]}" for d in w["wait_for"])
    red = {r["index"]: r["wait_for"] for r in csv.DictReader((out / "red.csv").open(encoding="utf-8"))}
    assert red["4"] == "blue#3@1,3;green#5@1,3;yellow#3@1,3"


def test_a_rotated_map_frame_moves_waypoints_and_turns_yaws(
    tmp_path: Path, exported: tuple[Path, dict[str, Any]]
) -> None:
    layout_file = tmp_path / "lab.toml"
    layout_file.write_text("[frame]\nrotation_deg = 10\ntranslation = [1.0, 0.5]\n", encoding="utf-8")
    doc = _export(tmp_path / "plan", "--layout", str(layout_file))
    nominal = exported[1]
    frame, grid = MapFrame(10.0, (1.0, 0.5)), GridLayout()
    assert doc["layout"]["frames"] == {"*": frame.to_dict()}
    assert doc["layout_file"] == {"path": str(layout_file),
                                  "sha256": hashlib.sha256(layout_file.read_bytes()).hexdigest()}
    for name, robot in doc["robots"].items():
        assert robot["map_frame"] == frame.to_dict()
        start = robot["start"]
        assert [start["x"], start["y"]] == pytest.approx(frame.apply(grid.nominal(*start["cell"])), abs=1e-6)
        for w, w0 in zip(robot["waypoints"], nominal["robots"][name]["waypoints"], strict=True):
            assert [w["x"], w["y"]] == pytest.approx(frame.apply(grid.nominal(*w["to"])), abs=1e-6)
            assert (w["x"], w["y"]) != (w0["x"], w0["y"])
            assert _wrap_deg(w["yaw_deg"] - w0["yaw_deg"] - 10.0) == pytest.approx(0.0, abs=1e-6)
            assert math.degrees(w["yaw"]) == pytest.approx(w["yaw_deg"], abs=1e-6)
            assert {k: w[k] for k in ("id", "step", "from", "to", "wait_for")} == {
                k: w0[k] for k in ("id", "step", "from", "to", "wait_for")}
    bag = read_bag(tmp_path / "plan" / "bag")
    red = doc["robots"]["red"]["waypoints"]
    assert [p[:2] for p in bag.plans["/red/plan"]] == [(w["x"], w["y"]) for w in red]


def test_per_robot_frames_and_measured_cells_are_each_robots_own(tmp_path: Path) -> None:
    layout_file = tmp_path / "lab.toml"
    layout_file.write_text('[frames.blue]\nrotation_deg = -90\ntranslation = [0.0, 0.0]\n'
                           '[robots.red]\n"0,0" = [0.03, -0.02]\n', encoding="utf-8")
    # red's (0, 0) measured 3.6 cm towards (0, 1): red, stopped there, is harder to confirm out of (0, 1)
    assert _main(["--graph", "fig2i", "--out", str(tmp_path / "harsh"), "--layout", str(layout_file)]) == 2
    assert not (tmp_path / "harsh").exists()
    doc = _export(tmp_path / "plan", "--layout", str(layout_file), "--disturb", "moderate")
    assert (doc["error_budget"]["disturbances"], doc["error_budget"]["errors"]["loc_bias"]) == ("moderate", 0.03)
    red0 = doc["robots"]["red"]["waypoints"][0]
    assert red0["to"] == [0, 0] and (red0["x"], red0["y"]) == (0.03, -0.02)  # measured in red's map
    blue0 = doc["robots"]["blue"]["waypoints"][0]  # (0, 5) -> (1, 5): south in the world, west in blue's map
    assert [blue0["x"], blue0["y"]] == pytest.approx([-0.8, -4.0], abs=1e-9) and blue0["yaw_deg"] == 180.0
    green0 = doc["robots"]["green"]["waypoints"][0]  # (2, 1) -> (1, 1): north, nominal
    assert (green0["x"], green0["y"], green0["yaw_deg"]) == (0.8, -0.8, 90.0)


def test_namespaces_name_topics_and_files(tmp_path: Path) -> None:
    out = tmp_path / "plan"
    doc = _export(out, "--namespace", "red=robot1", "--namespace", "yellow=/tb4_4")
    assert doc["robots"]["red"]["namespace"] == "robot1" and doc["robots"]["yellow"]["plan_topic"] == "/tb4_4/plan"
    assert {"robot1.csv", "tb4_4.csv", "blue.csv", "green.csv"} <= {p.name for p in out.iterdir()}
    assert set(read_bag(out / "bag").types) == {"/robot1/plan", "/blue/plan", "/green/plan", "/tb4_4/plan",
                                                "/schedule"}


def _tree(folder: Path) -> dict[str, bytes | str]:
    """Every entry under ``folder``: a file's bytes, a link's target, a folder as ``/``."""
    out: dict[str, bytes | str] = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        out[rel] = f"-> {os.readlink(p)}" if p.is_symlink() else "/" if p.is_dir() else p.read_bytes()
    return out


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_force_replaces_an_old_plan_as_a_whole(tmp_path: Path, exported: tuple[Path, dict[str, Any]],
                                               monkeypatch: pytest.MonkeyPatch, exchange: bool) -> None:
    if not exchange:  # a system without renameat2: the fallback swap
        monkeypatch.setattr("sim2real.schedule._exchange", lambda a, b: False)
    out = tmp_path / "plan"
    _export(out, "--namespace", "red=robot1")  # an old plan, with another CSV name
    doc = _export(out, "--force")
    assert {p.name for p in out.iterdir()} == FILES  # robot1.csv was the old plan's: gone with it
    assert read_bag(out / "bag").schedule == doc and _portable(doc) == _portable(exported[1])
    assert {p.name for p in tmp_path.iterdir()} == {"plan"}  # no staging folder or old plan left
    empty = tmp_path / "empty"
    empty.mkdir()
    _export(empty)  # an empty folder needs no --force
    assert {p.name for p in empty.iterdir()} == FILES


@pytest.mark.parametrize("case", ["notes", "lab recording in bag", "bag is a link", "schedule.json is a link",
                                  "an edited copy of a CSV", "an edited CSV", "a pose recording as bag"])
def test_force_refuses_what_export_schedule_did_not_write(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                          case: str) -> None:
    """--force replaces a plan as a whole: a folder holding anything else is refused, naming it, and
    nothing in it (or where its links point) is changed or deleted."""
    out, victim = tmp_path / "plan", tmp_path / "victim"
    _export(out)
    victim.mkdir()
    (victim / "keep.txt").write_text("keep me", encoding="utf-8")
    if case == "notes":
        (out / "NOTES.txt").write_text("lab notes", encoding="utf-8")
        named = "NOTES.txt"
    elif case == "lab recording in bag":
        (out / "bag" / "bag_0.db3").write_bytes(b"a real run")
        (out / "bag" / "NOTES.txt").write_text("run 3: red slipped", encoding="utf-8")
        named = "bag/NOTES.txt, bag/bag_0.db3"
    elif case == "bag is a link":
        shutil.rmtree(out / "bag")
        (out / "bag").symlink_to(victim, target_is_directory=True)
        named = "bag (a symbolic link)"
    elif case == "an edited copy of a CSV":
        (out / "red-edited.csv").write_bytes((out / "red.csv").read_bytes() + b"# my note\n")
        named = "red-edited.csv"
    elif case == "an edited CSV":
        (out / "red.csv").write_bytes((out / "red.csv").read_bytes() + b"# my note\n")
        named = "red.csv (edited)"
    elif case == "a pose recording as bag":
        shutil.rmtree(out / "bag")
        poses = {r: np.zeros((3, 3)) for r in ("red", "blue", "green", "yellow")}
        write_pose_bag(out / "bag", json.loads((out / "schedule.json").read_text()), times=[0.0, 0.1, 0.2],
                       map_poses=poses, start_ns=10**18)
        assert sorted(p.name for p in (out / "bag").iterdir()) == ["bag.db3", "metadata.yaml"]  # as a plan's bag
        named = "bag/ (not this plan's bag"
    else:
        (out / "schedule.json").unlink()
        (out / "schedule.json").symlink_to(victim / "keep.txt")
        named = "schedule.json (a symbolic link)"
    before, kept = _tree(out), _tree(victim)
    assert _main(["--graph", "fig2i", "--out", str(out), "--force"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and named in err and "did not write" in err, err
    assert _tree(out) == before and _tree(victim) == kept
    assert {p.name for p in tmp_path.iterdir()} == {"plan", "victim"}


def test_a_failure_while_replacing_a_plan_keeps_the_old_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "plan"
    _export(out, "--namespace", "red=robot1")
    before = _tree(out)

    def broken(*_: object, **__: object) -> None:  # after the new schedule.json and CSVs were written
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("sim2real.schedule.write_bag", broken)
    assert _main(["--graph", "fig2i", "--out", str(out), "--force"]) == 2
    assert capsys.readouterr().err == f"error: cannot write {out}: No space left on device\n"
    assert _tree(out) == before  # the old plan, whole: never a mix of two
    assert {p.name for p in tmp_path.iterdir()} == {"plan"}


def _bad_layout(tmp_path: Path, text: str | None) -> str:
    path = tmp_path / "lab.toml"
    if text is not None:
        path.write_text(text, encoding="utf-8")
    return str(path)


@pytest.mark.parametrize(("case", "message"), [
    ("unknown graph", "fig2z"),
    ("missing layout", "cannot read layout file"),
    ("invalid TOML", "is not valid TOML"),
    ("unknown layout key", "unknown key(s) ['cell']"),
    ("layout too small", "too small"),
    ("non-empty out", "is not empty (old.txt); pass --force"),
    ("out is a file", "is a file, not a folder"),
    ("unwritable out", "cannot write"),
    ("bad namespace", "is not a single ROS name"),
    ("shared namespace", "share the namespace(s) ['tb']"),
    ("missing --out", "--out"),
])
def test_bad_input_is_one_error_line_and_leaves_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, message: str
) -> None:
    out = tmp_path / "plan"
    argv = ["--graph", "fig2i", "--out", str(out)]
    if case == "unknown graph":
        argv[1] = "fig2z"
    elif case == "missing layout":
        argv += ["--layout", _bad_layout(tmp_path, None)]
    elif case == "invalid TOML":
        argv += ["--layout", _bad_layout(tmp_path, "cell_size = = 1\n")]
    elif case == "unknown layout key":
        argv += ["--layout", _bad_layout(tmp_path, "cell = 0.8\n")]
    elif case == "layout too small":
        argv += ["--layout", _bad_layout(tmp_path, "cell_size = 0.42\n")]
    elif case == "non-empty out":
        out.mkdir()
        (out / "old.txt").write_text("x", encoding="utf-8")
    elif case == "out is a file":
        out.write_text("x", encoding="utf-8")
    elif case == "unwritable out":
        (tmp_path / "file").write_text("x", encoding="utf-8")
        argv[3] = str(tmp_path / "file" / "deeper" / "plan")  # a file where a folder should be
    elif case == "bad namespace":
        argv += ["--namespace", "red=robot-1"]
    elif case == "shared namespace":
        argv += ["--namespace", "red=tb", "--namespace", "blue=tb"]
    elif case == "missing --out":
        argv = ["--graph", "fig2i"]
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    assert _main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ") and captured.err.count("\n") == 1, captured.err
    assert message in captured.err
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before  # nothing written or left


def test_a_failure_while_writing_leaves_nothing_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    def broken(*_: object, **__: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("sim2real.schedule.write_bag", broken)
    assert _main(["--graph", "fig2i", "--out", str(tmp_path / "new" / "plan")]) == 2
    err = capsys.readouterr().err
    assert err == f"error: cannot write {tmp_path / 'new' / 'plan'}: No space left on device\n"
    assert list(tmp_path.iterdir()) == []  # the staging folder and the parent it made are gone


def test_waypoints_are_plain_numbers(exported: tuple[Path, dict[str, Any]]) -> None:
    for robot in exported[1]["robots"].values():
        xy = np.array([[w["x"], w["y"]] for w in robot["waypoints"]])
        assert np.isfinite(xy).all()
        steps = [w["step"] for w in robot["waypoints"]]
        assert steps == sorted(steps) and len(set(steps)) == len(steps)


def test_cell_size_scales_the_default_layout(tmp_path: Path) -> None:
    doc = _export(tmp_path / "plan", "--cell-size", "1.0")
    blue3 = doc["robots"]["blue"]["waypoints"][3]
    assert doc["layout"]["cell_size"] == 1.0 and (blue3["x"], blue3["y"]) == (2.0, -1.0)


@pytest.mark.parametrize("case", ["bad yaml", "fifo metadata", "not a folder", "missing"])
def test_a_broken_bag_is_one_error_line(tmp_path: Path, exported: tuple[Path, dict[str, Any]], case: str) -> None:
    from test_reliability import fifo

    from gvdn.errors import GvdnError

    bag = tmp_path / "bag"
    if case in ("bad yaml", "fifo metadata"):
        shutil.copytree(exported[0] / "bag", bag)
        (bag / "metadata.yaml").unlink()
    context = fifo(bag / "metadata.yaml") if case == "fifo metadata" else contextlib.nullcontext()
    with context:
        if case == "bad yaml":
            (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [\n  x: : :\n")
        elif case == "not a folder":
            bag.write_text("x")
        with pytest.raises(GvdnError) as excinfo:
            read_bag(bag)
    message = str(excinfo.value)
    assert message.startswith(f"cannot read the bag {bag}: ") and "\n" not in message, message
    assert {"bad yaml": "YAML", "fifo metadata": "FIFO", "not a folder": "not a folder",
            "missing": "no such folder"}[case] in message


def test_a_killed_exports_staging_folder_is_removed_next_time(tmp_path: Path) -> None:
    """A plan (whole or half written) left in ``.plan.XXXXXXXX.tmp`` by a killed export goes at the next
    export once it is old; a recent one (an export running now), one holding anything else, and a hidden
    folder of another name stay."""
    _export(tmp_path / "made")
    stale, half, recent, kept, backup = (tmp_path / name for name in (
        ".plan.abcd1234.tmp", ".plan.k_9zz000.tmp", ".plan.new12345.tmp", ".plan.own12345.tmp", ".plan.bak.old"))
    for folder in (stale, half, recent, kept, backup):
        shutil.copytree(tmp_path / "made", folder)
    (half / "red.csv").rename(half / ".red.csv.x1y2z3.tmp")  # killed while writing a CSV
    (half / "bag" / "bag.db3-journal").write_bytes(b"journal")  # or while the bag was written
    (kept / "NOTES.txt").write_text("mine", encoding="utf-8")
    for folder in (stale, half, kept, backup):
        os.utime(folder, (time.time() - 3600, time.time() - 3600))
    _export(tmp_path / "plan")
    assert not stale.exists() and not half.exists()
    assert recent.is_dir() and (kept / "NOTES.txt").is_file() and backup.is_dir()


def test_force_keeps_a_hand_edited_schedule(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A schedule.json that is not export-schedule's own rendering of a valid plan is the user's."""
    out = tmp_path / "plan"
    _export(out)
    doc = json.loads((out / "schedule.json").read_text())
    doc["robots"]["red"]["map_frame"]["translation"] = [1.5, 2.0]
    (out / "schedule.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    before = _tree(out)
    assert _main(["--graph", "fig2i", "--out", str(out), "--force"]) == 2
    err = capsys.readouterr().err
    assert "schedule.json" in err and "did not write" in err and _tree(out) == before
    assert "(schedule.json (edited))" in err and ".csv" not in err and "bag/" not in err  # the edit is named, alone
