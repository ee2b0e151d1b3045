"""The plan folder runs on the lab's machine as it is: ``python3 plan/run_lab.py``, with its byte-for-byte copy
of ``gvdn_lab``, against a stand-in of the ROS 2 API with Humble's signatures (``tests/ros_standin``) and robots
behind it that move; under the project's Python always, and under Python 3.10 with only numpy where one is
found (``GVDN_LAB_PYTHON``, or a pyenv 3.10 that has numpy)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import viewer
from test_lab_side import python310

from gvdn import load_policy
from gvdn.policy import shipped_policy_path
from gvdn_lab.layout import GridLayout
from sim2real.compare import main as compare_main
from sim2real.lab_bundle import lab_files
from sim2real.plan import play_grid
from sim2real.rollout import RolloutConfig, run_schedule
from sim2real.schedule import build_schedule, write_schedule

ROOT = Path(__file__).resolve().parents[1]
STANDIN = ROOT / "tests" / "ros_standin"


def lab_python() -> str | None:
    """Python 3.10 with numpy and nothing else of the project's: ROS 2 Humble's interpreter, as the lab has it."""
    exe = os.environ.get("GVDN_LAB_PYTHON") or python310()
    if exe is None:
        return None
    done = subprocess.run([exe, "-c", "import numpy"], capture_output=True, check=False)
    return exe if done.returncode == 0 else None


@pytest.fixture(scope="module")
def plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """fig2i's plan folder, as export-schedule writes it."""
    policy = load_policy("fig2i")
    schedule = build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2i",
                              policy_label="shipped policy fig2i", policy_file=shipped_policy_path("fig2i"))
    out = tmp_path_factory.mktemp("export") / "plan"
    write_schedule(schedule, out)
    return out


def _world(plan: Path, tmp: Path, **changes: dict) -> Path:
    """A stand-in world with every robot at its start waypoint (fast: 2 m/s), changed per namespace."""
    doc = json.loads((plan / "schedule.json").read_text())
    robots = {r["namespace"]: {"x": r["start"]["x"], "y": r["start"]["y"], "yaw": r["start"]["yaw"], "speed": 2.0}
              for r in doc["robots"].values()}
    for ns, change in changes.items():
        robots[ns].update(change)
    path = tmp / "world.json"
    path.write_text(json.dumps({"robots": robots}))
    return path


def _env(world: Path, log: Path) -> dict[str, str]:
    return {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "PYTHONPATH": str(STANDIN),
            "GVDN_STANDIN_WORLD": str(world), "GVDN_STANDIN_LOG": str(log)}


def _run_lab(exe: str, plan: Path, tmp: Path, *args: str, **world: dict) -> tuple[subprocess.CompletedProcess, dict]:
    out = tmp / "run"
    done = subprocess.run([exe, str(plan / "run_lab.py"), "--out", str(out), *args], capture_output=True, text=True,
                          timeout=240, env=_env(_world(plan, tmp, **world), tmp / "calls.jsonl"), cwd=tmp)
    report = json.loads((out / "lab_run.json").read_text()) if (out / "lab_run.json").exists() else {}
    return done, report


def test_the_plan_folder_carries_the_lab_side_byte_for_byte(plan: Path) -> None:
    copied = {str(p.relative_to(plan)): p.read_bytes() for p in (plan / "gvdn_lab").iterdir()}
    package = {name: data for name, data in lab_files().items() if name.startswith("gvdn_lab/")}
    assert copied == package and set(package) == {f"gvdn_lab/{p.name}" for p in (ROOT / "gvdn_lab").glob("*.py")}
    assert (plan / "run_lab.py").read_bytes() == lab_files()["run_lab.py"] and os.access(plan / "run_lab.py", os.X_OK)


def test_help_lists_the_operators_options(plan: Path) -> None:
    done = subprocess.run([sys.executable, str(plan / "run_lab.py"), "--help"], capture_output=True, text=True,
                          check=True, timeout=60)
    for flag in ("--goal-timeout", "--retries", "--dry-run", "--preflight-only", "--set-initial-pose"):
        assert flag in done.stdout


def _check_against_the_simulation(plan: Path, report: dict, calls: Path) -> None:
    """The lab's report gives the schedule's crossing order, and the crossing order and arrival steps of
    ``rollout-physics --schedule plan/``; every waypoint was sent once, to its own namespace's navigator."""
    schedule = json.loads((plan / "schedule.json").read_text())
    sim = run_schedule(schedule=schedule, config=RolloutConfig(execution="adg"))
    assert report["finished"] and report["outcome"] == "finished"
    assert report["crossing_order"] == schedule["plan"]["crossing_order"] == sim.physics_crossing_order
    assert {r: a["step"] for r, a in report["arrivals"].items()} == sim.physics_arrival_step
    sent = [json.loads(line) for line in calls.read_text().splitlines()]
    for doc in schedule["robots"].values():
        goals = [(c["x"], c["y"]) for c in sent if c["robot"] == f"/{doc['namespace']}" and c["call"] == "goToPose"]
        assert goals == [(w["x"], w["y"]) for w in doc["waypoints"]]


@pytest.mark.slow  # with two simulations of the plan: the full tier runs it
def test_run_lab_drives_the_plan_through_ros2_to_the_end(plan: Path, tmp_path: Path) -> None:
    done, report = _run_lab(sys.executable, plan, tmp_path)
    assert done.returncode == 0, done.stderr
    _check_against_the_simulation(plan, report, tmp_path / "calls.jsonl")
    assert "error budget holds" in done.stdout and "every waypoint reached" in done.stdout
    # without a bag, compare-run reads the poses the robots reported from the run's report
    compared = tmp_path / "compare.json"
    assert compare_main(["--lab-run", str(tmp_path / "run" / "lab_run.json"), "--schedule", str(plan),
                         "--no-record", "--report", str(compared)]) == 0
    result = json.loads(compared.read_text())
    summary = next(v for v in result.values() if isinstance(v, dict) and "order_agrees" in v)
    assert summary["order_agrees"] and result["topic"] == "the lab run's report"
    other = tmp_path / "other.json"
    doc = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    doc["schedule"]["sha256"] = "0" * 64
    other.write_text(json.dumps(doc))
    assert compare_main(["--lab-run", str(other), "--schedule", str(plan), "--no-record"]) == 2


@pytest.mark.slow
def test_run_lab_runs_under_python_3_10_with_only_numpy(plan: Path, tmp_path: Path) -> None:
    exe = lab_python()
    if exe is None:
        pytest.skip("no Python 3.10 with numpy here (set GVDN_LAB_PYTHON): run_lab.py was not run under 3.10")
    done, report = _run_lab(exe, plan, tmp_path)
    assert done.returncode == 0, done.stderr
    assert report["provenance"]["python"].startswith("3.10")
    _check_against_the_simulation(plan, report, tmp_path / "calls.jsonl")


def test_the_preflight_refuses_a_robot_off_its_start_and_a_namespace_without_nav2(plan: Path, tmp_path: Path) -> None:
    done, report = _run_lab(sys.executable, plan, tmp_path, "--nav2-timeout", "1", red={"x": 1.3},
                            green={"nav2": False})
    assert done.returncode == 1 and not (tmp_path / "calls.jsonl").exists()  # nothing was sent
    problems = {c["robot"]: c["problems"] for c in report["preflight"]}
    assert problems["red"] == ["0.50 m from its start cell (0, 1) (at most 0.15 m): place it there, or set its "
                               "initial pose"]
    assert problems["green"] == ["no navigate_to_pose action server in /green (is nav2 running there?)"]
    assert not problems["blue"] and not problems["yellow"]
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("error: refused by the preflight: red: 0.50 m")
    assert report["outcome"].startswith("refused by the preflight")


def test_preflight_only_moves_nothing(plan: Path, tmp_path: Path) -> None:
    done, report = _run_lab(sys.executable, plan, tmp_path, "--preflight-only")
    assert done.returncode == 0 and report["outcome"] == "preflight only: every robot ready"
    assert not (tmp_path / "calls.jsonl").exists()


def test_set_initial_pose_gives_each_amcl_its_start(plan: Path, tmp_path: Path) -> None:
    done, report = _run_lab(sys.executable, plan, tmp_path, "--set-initial-pose", "--preflight-only",
                            red={"x": 1.3})  # off its start until its initial pose is set
    assert done.returncode == 0, done.stderr
    assert [c["off"] for c in report["preflight"]] == [0.0] * 4
    calls = [json.loads(line) for line in (tmp_path / "calls.jsonl").read_text().splitlines()]
    assert sorted(c["robot"] for c in calls if c["call"] == "setInitialPose") == ["/blue", "/green", "/red", "/yellow"]


def test_ctrl_c_mid_run_cancels_every_goal_and_still_writes_the_report(plan: Path, tmp_path: Path) -> None:
    out, calls = tmp_path / "run", tmp_path / "calls.jsonl"
    world = _world(plan, tmp_path, **{ns: {"speed": 0.3} for ns in ("red", "blue", "green", "yellow")})
    proc = subprocess.Popen([sys.executable, str(plan / "run_lab.py"), "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env(world, calls))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (calls.exists() and calls.read_text().count("goToPose") >= 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == 130
    report = json.loads((out / "lab_run.json").read_text())
    assert report["outcome"] == "interrupted (Ctrl-C): every goal cancelled" and not report["finished"]
    events = [json.loads(line) for line in calls.read_text().splitlines()]
    for name, logs in report["waypoints"].items():
        mine = [e["call"] for e in events if e["robot"] == f"/{name}"]
        driving = any(w["sent"] is not None and w["done"] is None for w in logs)
        assert not driving or mine[-1] == "cancelTask", name  # each goal still active was cancelled
    assert "aborted: Ctrl-C; every robot cancelled" in (out / "lab_run.log").read_text()


@pytest.mark.slow  # a whole dry run: the full tier runs it
def test_the_live_view_streams_the_run_as_a_simulated_runs_layout(plan: Path, tmp_path: Path) -> None:
    """``--connect`` sends the robots (where they report themselves), the grid and the event log to a viewer."""
    from rerun.chunk import RrdReader

    with viewer.receiver(tmp_path / "live.rrd") as url:
        done = subprocess.run([sys.executable, str(plan / "run_lab.py"), "--dry-run", "--speed", "3", "--out",
                               str(tmp_path / "run"), "--connect", url], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
    entities = {chunk.entity_path for chunk in RrdReader(tmp_path / "live.rrd").stream().collect().stream()}
    assert {"/world/robots/red", "/world/robots/yellow/body", "/grid/agents", "/events",
            "/plots/clearance/robots/red-blue"} <= entities


def test_the_lab_day_page_shows_what_the_runner_prints_and_only_its_flags(plan: Path, tmp_path: Path) -> None:
    page = (ROOT / "sim2real" / "README.md").read_text(encoding="utf-8").split("## Lab day", 1)[1].split("\n## ", 1)[0]
    done, _ = _run_lab(sys.executable, plan, tmp_path, "--nav2-timeout", "1", red={"x": 1.3}, green={"nav2": False})
    table = [line.strip() for line in page.splitlines() if line.strip().startswith(("robot ", "red ", "blue ",
                                                                                      "green ", "yellow "))]
    assert len(table) == 5 and all(line in done.stdout for line in table)
    helptext = subprocess.run([sys.executable, str(plan / "run_lab.py"), "--help"], capture_output=True, text=True,
                              check=True, timeout=60).stdout
    import re

    for flag in set(re.findall(r"(--[a-z][a-z0-9-]+)", page)) - {"--bag", "--lab-run", "--schedule", "--out"}:
        assert flag in helptext, flag


def test_run_lab_refuses_a_tampered_schedule_in_one_line(plan: Path, tmp_path: Path) -> None:
    """The lab verifies the schedule as rollout-physics --schedule does (gvdn_lab.schedule_check), before anything."""
    import shutil

    copy = tmp_path / "plan"
    shutil.copytree(plan, copy)
    doc = json.loads((copy / "schedule.json").read_text())
    doc["robots"]["red"]["waypoints"][2]["x"] = 0.39
    (copy / "schedule.json").write_text(json.dumps(doc))
    done = subprocess.run([sys.executable, str(copy / "run_lab.py"), "--dry-run"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert done.stderr.startswith("error: schedule: red's waypoint red#2 is at (0.390, ")
    assert not (copy / "lab_runs").exists()


def test_a_rejected_goal_is_a_failure_retried_then_the_run_aborts(plan: Path, tmp_path: Path) -> None:
    """nav2's goToPose returns False for a rejected goal (keeping the last result): never taken for success."""
    done, report = _run_lab(sys.executable, plan, tmp_path, "--retries", "1", yellow={"reject": True})
    assert done.returncode == 1
    assert report["aborted"] == "yellow's goal yellow#0 failed 2 times" and not report["finished"]
    assert report["waypoints"]["yellow"][0]["done"] is None


def test_the_preflight_names_a_robot_whose_nav2_is_not_active(plan: Path, tmp_path: Path) -> None:
    done, report = _run_lab(sys.executable, plan, tmp_path, "--nav2-timeout", "1", "--preflight-only",
                            yellow={"active": False})
    assert done.returncode == 1
    problems = {c["robot"]: c["problems"] for c in report["preflight"]}
    assert problems["yellow"] == ["bt_navigator in /yellow is inactive, not active"]


@pytest.mark.slow  # a whole run
def test_amcl_is_asked_for_a_fresh_pose_at_every_stop(plan: Path, tmp_path: Path) -> None:
    """AMCL publishes on filter updates only (0.25 m of motion): the runner asks for a no-motion update once each
    goal succeeds, so that a stopped leaver's pose is where it stopped and the waiter can confirm it."""
    done, report = _run_lab(sys.executable, plan, tmp_path)
    assert done.returncode == 0, done.stderr
    calls = [json.loads(line) for line in (tmp_path / "calls.jsonl").read_text().splitlines()]
    for name, logs in report["waypoints"].items():
        asked = sum(c["call"] == "request_nomotion_update" and c["robot"] == f"/{name}" for c in calls)
        assert asked == len(logs), name
