"""The plan folder runs on the lab's machine as it is: ``python3 plan/run_lab.py``, with its byte-for-byte copy
of ``gvdn_lab``, against a stand-in of the ROS 2 API with Humble's signatures (``tests/ros_standin``) and robots
behind it that move; under the project's Python always, and under Python 3.10 with only numpy where one is
found (``GVDN_LAB_PYTHON``, or a pyenv 3.10 that has numpy)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import viewer
from test_lab_side import python310

from gvdn import load_policy
from gvdn.policy import shipped_policy_path
from gvdn_lab.facts import ROBOT_RADIUS
from gvdn_lab.kinematic import KinematicFleet
from gvdn_lab.layout import GridLayout
from gvdn_lab.runner import LabRun, RunnerConfig
from sim2real.compare import main as compare_main
from sim2real.controller import PROFILES
from sim2real.lab_bundle import lab_files
from sim2real.plan import play_grid
from sim2real.rollout import RolloutConfig, run_schedule
from sim2real.rollout_config import verify_plan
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


def _calls(tmp: Path) -> list[dict]:
    """What the runner asked of the stand-in's robots, and each goal's end, in order."""
    path = tmp / "calls.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _goals_sent(tmp: Path) -> int:
    return sum(c["call"] == "send_goal" for c in _calls(tmp))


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
        goals = [(c["x"], c["y"]) for c in sent if c["robot"] == f"/{doc['namespace']}" and c["call"] == "send_goal"]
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
    assert done.returncode == 1 and _goals_sent(tmp_path) == 0  # nothing was sent
    problems = {c["robot"]: c["problems"] for c in report["preflight"]}
    assert problems["red"] == ["0.50 m from its start cell (0, 1) (at most 0.15 m): place it there (if it stands "
                               "there, its AMCL is wrong: set its pose in RViz or pass --set-initial-pose)"]
    assert problems["green"] == ["no navigate_to_pose action server in /green (is nav2 running there?)"]
    assert not problems["blue"] and not problems["yellow"]
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("error: refused by the preflight: red: 0.50 m")
    assert report["outcome"].startswith("refused by the preflight")


def test_the_preflight_checks_the_lab_against_the_budget_the_plan_was_verified_with(plan: Path,
                                                                                    tmp_path: Path) -> None:
    recorded = json.loads((plan / "schedule.json").read_text())["error_budget"]
    assert (recorded["controller"], recorded["disturbances"]) == ("tb4-nav2", "harsh")
    assert recorded["errors"]["goal_tolerance"] == PROFILES["tb4-nav2"].waypoint.position_tolerance
    done, report = _run_lab(sys.executable, plan, tmp_path, "--preflight-only", "--goal-tolerance", "0.25")
    assert done.returncode == 1 and _goals_sent(tmp_path) == 0
    assert all("nav2's xy_goal_tolerance 0.25 m is looser than the 0.05 m the plan was verified with (tb4-nav2, "
               "harsh): set 0.05 m in its nav2 parameters" in c["problems"] for c in report["preflight"])
    worse = tmp_path / "worse"
    worse.mkdir()
    done, report = _run_lab(sys.executable, plan, worse, "--preflight-only", green={"sigma": 0.08})
    assert done.returncode == 1
    (problem,) = next(c["problems"] for c in report["preflight"] if c["robot"] == "green")
    assert problem.startswith("localization sigma 0.080 m, worse than the 0.051 m verified: error budget fails: ")


def test_retuning_the_profile_changes_what_the_lab_preflight_checks(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    tuned = PROFILES["tb4-nav2"]
    tuned = replace(tuned, waypoint=replace(tuned.waypoint, position_tolerance=0.03))
    monkeypatch.setitem(PROFILES, "tb4-nav2", tuned)
    policy = load_policy("fig2i")
    schedule = build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2i",
                              policy_label="shipped policy fig2i", policy_file=shipped_policy_path("fig2i"))
    assert schedule["error_budget"]["errors"]["goal_tolerance"] == 0.03
    write_schedule(schedule, tmp_path / "plan")
    done, report = _run_lab(sys.executable, tmp_path / "plan", tmp_path, "--preflight-only", "--goal-tolerance", "0.05")
    assert done.returncode == 1  # 0.05 m passed with the shipped profile; the plan now says 0.03 m
    assert any("0.05 m is looser than the 0.03 m" in p for c in report["preflight"] for p in c["problems"])


def test_preflight_only_moves_nothing(plan: Path, tmp_path: Path) -> None:
    done, report = _run_lab(sys.executable, plan, tmp_path, "--preflight-only")
    assert done.returncode == 0 and report["outcome"] == "preflight only: every robot ready"
    assert _goals_sent(tmp_path) == 0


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
    lines = [line.strip() for line in page.splitlines()]
    first = next(k for k, line in enumerate(lines) if line.startswith("robot   namespace"))
    table = lines[first:first + 5]
    assert len(table) == 5 and all(line in done.stdout for line in table)
    helptext = subprocess.run([sys.executable, str(plan / "run_lab.py"), "--help"], capture_output=True, text=True,
                              check=True, timeout=60).stdout
    for flag in set(re.findall(r"(--[a-z][a-z0-9-]+)", page)) - {"--bag", "--lab-run", "--schedule", "--out"}:
        assert flag in helptext, flag
    # the failures' lines the page quotes are the ones the contract tests below hold the runner to
    for line in ("its navigate_to_pose server is gone (its nav2 is dead or hung)", "NOT CONFIRMED STOPPED: green",
                 "WARN  blue: no fresh pose for 2.0 s (the run aborts at 6 s)",
                 "blue: no fresh pose for 6.0 s (its localization stopped publishing)",
                 "red: no progress toward red#1 for", "RCLError", "cannot be written",
                 "0.50 m from its start cell (0, 1) (at most 0.15 m): place it there`"):
        assert line in page, line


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
    assert done.returncode == 2 and done.stderr.count("\n") == 1  # the manifest first
    assert done.stderr.startswith(f"error: {copy} is not the plan export-schedule wrote: 'schedule.json' was changed")
    done = subprocess.run([sys.executable, str(copy / "run_lab.py"), "--dry-run", "--allow-modified-plan"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1  # then the schedule's own check, all the same
    assert done.stderr.startswith("error: schedule: red's waypoint red#2 is at (0.390, ")
    assert not (copy / "lab_runs").exists()


def test_a_rejected_goal_is_a_failure_retried_then_the_run_aborts(plan: Path, tmp_path: Path) -> None:
    """A goal nav2 rejects is a failure, retried, never taken for success."""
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
        asked = [k for k, c in enumerate(calls) if c["call"] == "request_nomotion_update" and c["robot"] == f"/{name}"]
        ends = [k for k, c in enumerate(calls) if c["call"] == "goal_end" and c["robot"] == f"/{name}"]
        assert len(ends) == len(logs) and all(any(j > k for j in asked) for k in ends), name  # one after each stop


# -- when things go wrong: one contract test per failure a lab meets, on fig2h's plan ---------------------------

@pytest.fixture(scope="module")
def plan_h(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """fig2h's plan folder, as export-schedule writes it."""
    policy = load_policy("fig2h")
    schedule = build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2h",
                              policy_label="shipped policy fig2h", policy_file=shipped_policy_path("fig2h"))
    out = tmp_path_factory.mktemp("export-h") / "plan"
    write_schedule(schedule, out)
    return out


def _interpreter() -> str:
    """The lab's Python 3.10 with numpy 1.21 where there is one, else the project's."""
    return lab_python() or sys.executable


def _every_goal_ended(tmp: Path, but: tuple[str, ...] = ()) -> None:
    """Every goal nav2 accepted, for every robot not in ``but``, ended (succeeded, cancelled or preempted): none is
    left driving."""
    calls = _calls(tmp)
    for ns in {c["robot"] for c in calls} - {f"/{r}" for r in but}:
        accepted = sum(c["call"] == "send_goal" and c["accepted"] and c["robot"] == ns for c in calls)
        ended = sum(c["call"] == "goal_end" and c["robot"] == ns for c in calls)
        assert accepted == ended, ns


def _one_error_line(done: subprocess.CompletedProcess, *parts: str) -> None:
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and all(p in lines[0] for p in parts), done.stderr


def _signal_when(proc: subprocess.Popen, tmp: Path, goals: int, signals: list[signal.Signals],
                 delay: float = 0.0) -> float:
    """Send ``signals`` (0.2 s apart) once ``goals`` goals were sent and ``delay`` s more; the time of the first."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _goals_sent(tmp) < goals:
        time.sleep(0.02)
    time.sleep(delay)
    first = time.monotonic()
    for k, sig in enumerate(signals):
        if k:
            time.sleep(0.2)
        proc.send_signal(sig)
    return first


@pytest.mark.slow
def test_a_nav2_that_dies_mid_goal_is_named_within_seconds_and_the_run_aborts(plan_h: Path, tmp_path: Path) -> None:
    """green's action server dies while it drives (a Create 3 stops without cmd_vel; nothing answers): named by
    its silence within the feedback timeout, every other goal cancelled, the report written, exit 1."""
    start = time.monotonic()
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, "--goal-timeout", "20",
                            green={"nav2_dies": 0.5, "speed": 0.5})  # 1.6 s a cell: mid-goal
    assert done.returncode == 1 and time.monotonic() - start < 30
    # its silence: no feedback while it drives (or, had it died between goals, no answer to the next goal)
    assert report["aborted"].startswith("green: no ") and report["aborted"].endswith(
        "its navigate_to_pose server is gone (its nav2 is dead or hung)"), report["aborted"]
    _one_error_line(done, "aborted at", "green: no ", "NOT CONFIRMED STOPPED: green")
    assert {r: v for r, v in report["halted"].items() if r != "green"} == dict.fromkeys(("red", "blue", "yellow"),
                                                                                         "stopped")
    assert report["halted"]["green"] in ("its cancel was not answered", "its goal was never answered")
    _every_goal_ended(tmp_path, but=("green",))


@pytest.mark.slow
def test_a_hung_nav2_and_two_ctrl_c_end_the_run_within_seconds(plan_h: Path, tmp_path: Path) -> None:
    """blue's nav2 stops answering (still listed, driving on) and the operator presses Ctrl-C twice: the runner
    stops within the halt bound, cancels every goal it can, names blue as not confirmed stopped, exit 130."""
    proc = subprocess.Popen([_interpreter(), str(plan_h / "run_lab.py"), "--out", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(_world(plan_h, tmp_path, blue={"nav2_hangs": 0.5}), tmp_path / "calls.jsonl"))
    first = _signal_when(proc, tmp_path, 3, [signal.SIGINT, signal.SIGINT], delay=0.6)
    proc.communicate(timeout=60)
    assert proc.returncode == 130 and time.monotonic() - first < 3.0 + 2.0  # the halt's bound and a margin
    report = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    assert report["signal"] == "SIGINT" and report["outcome"].startswith("interrupted (SIGINT) at ")
    assert "before the run started" not in report["outcome"] and "running" not in report["outcome"]
    assert report["halted"]["blue"] != "stopped" and "blue (its" in report["outcome"]
    assert {r: v for r, v in report["halted"].items() if r != "blue"} == dict.fromkeys(("red", "green", "yellow"),
                                                                                        "stopped")
    _every_goal_ended(tmp_path, but=("blue",))


@pytest.mark.parametrize("sig", [signal.SIGTERM, pytest.param(signal.SIGHUP, marks=pytest.mark.slow),
                                 pytest.param(signal.SIGTSTP, marks=pytest.mark.slow)])
def test_sigterm_and_sighup_cancel_every_goal_and_write_the_report(plan_h: Path, tmp_path: Path,
                                                                 sig: signal.Signals) -> None:
    """A closed terminal, a kill or Ctrl-Z (a suspended runner would leave the robots driving unwatched) is handled
    as Ctrl-C is: every goal cancelled and confirmed, the report says which signal and whose goals were out, exit
    128 + the signal's number."""
    proc = subprocess.Popen([_interpreter(), str(plan_h / "run_lab.py"), "--out", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(_world(plan_h, tmp_path, **{ns: {"speed": 0.5} for ns in
                                                                  ("red", "blue", "green", "yellow")}),
                                     tmp_path / "calls.jsonl"))
    first = _signal_when(proc, tmp_path, 3, [sig])
    proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig and time.monotonic() - first < 2.0
    report = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    assert report["outcome"].startswith(f"interrupted ({sig.name}) at ") and "(goals out: " in report["outcome"]
    assert report["outcome"].endswith("every goal cancelled") and set(report["halted"].values()) == {"stopped"}
    _every_goal_ended(tmp_path)
    calls = _calls(tmp_path)
    assert any(c["call"] == "cancel_goal" for c in calls)
    assert f"aborted: {sig.name}; every robot cancelled" in (tmp_path / "run" / "lab_run.log").read_text()


def test_set_initial_pose_refuses_a_robot_truly_off_its_cell(plan_h: Path, tmp_path: Path) -> None:
    """red stands 0.5 m off its start cell: it is sent its start pose as RViz sends one (0.5 m sigma), AMCL settles
    where red truly is, and the preflight refuses red, naming its offset, before anything moves."""
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, "--set-initial-pose", red={"x": 1.3})
    assert done.returncode == 1 and _goals_sent(tmp_path) == 0
    problems = {c["robot"]: c["problems"] for c in report["preflight"]}
    assert problems == {"red": ["0.50 m from its start cell (0, 1) (at most 0.15 m): place it there"], "blue": [],
                        "green": [], "yellow": []}
    sent = [c for c in _calls(tmp_path) if c["call"] == "initialpose"]
    assert {c["robot"] for c in sent} == {"/red", "/blue", "/green", "/yellow"} and {c["sigma"] for c in sent} == {0.5}
    _one_error_line(done, "refused by the preflight: red: 0.50 m from its start cell")


@pytest.mark.slow  # a whole run
def test_set_initial_pose_with_every_robot_on_its_cell_runs_the_plan_to_the_end(plan_h: Path, tmp_path: Path) -> None:
    """AMCL not yet localized (red) or 0.3 m wrong (blue): the initial pose and the no-motion updates settle it
    on the truth, and the plan runs to the end in the schedule's crossing order."""
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, "--set-initial-pose", red={"localized": False},
                            blue={"bias": [0.3, 0.0]})
    assert done.returncode == 0, done.stderr
    assert report["finished"] and all(c["off"] < 0.02 for c in report["preflight"])
    assert report["crossing_order"] == json.loads((plan_h / "schedule.json").read_text())["plan"]["crossing_order"]


@pytest.mark.slow
def test_a_localization_that_stops_publishing_is_named_then_the_run_aborts(plan_h: Path, tmp_path: Path) -> None:
    """blue's AMCL stops (no pose, no answer to a no-motion update) while blue drives on: a warning line names
    blue and the pose's age, then the run aborts at the pose timeout."""
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, blue={"amcl_dies": 1.0})
    assert done.returncode == 1
    # 6 s while it drives (18 s if it was standing when its pose went stale)
    # 6 s from its goal while it drives, 18 s while it stands
    assert re.fullmatch(r"blue: no fresh pose for \d+\.\d s \(its localization stopped publishing\)",
                        report["aborted"]), report["aborted"]
    assert re.search(r"WARN  blue: no fresh pose for \d+\.\d s \(the run aborts at (6|18) s\)", done.stdout)
    _every_goal_ended(tmp_path)


@pytest.mark.slow
def test_poses_that_keep_arriving_with_one_old_stamp_are_stale(plan_h: Path, tmp_path: Path) -> None:
    """A pose's age is read by its header stamp as well as by its arrival: poses that keep arriving with one
    frozen stamp are no fresher than none."""
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, yellow={"stamps_freeze": 1.0, "speed": 0.5},
                            **{ns: {"speed": 0.5} for ns in ("red", "blue", "green")})  # a run longer than 18 s
    assert done.returncode == 1
    assert re.match(r"yellow: no fresh pose for \d+\.\d s \(its localization stopped publishing\)$",
                    report["aborted"]), report["aborted"]
    _every_goal_ended(tmp_path)


@pytest.mark.slow
def test_a_robot_that_stalls_short_of_its_goal_is_named_then_the_run_aborts(plan_h: Path, tmp_path: Path) -> None:
    """red stops 0.3 m short of its goal with nav2 keeping the goal active: named at a third of the progress
    timeout, aborted at it."""
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, "--progress-timeout", "6",
                            red={"stall": 0.3, "stall_goal": 1})
    assert done.returncode == 1
    assert re.fullmatch(r"red: no progress toward red#1 for [67] s, 0\.30 m from it", report["aborted"])
    assert re.search(r"WARN  red: no progress toward red#1 for [23] s, 0\.30 m from it \(the run aborts at 6 s\)",
                     done.stdout)
    _every_goal_ended(tmp_path)


@pytest.mark.slow
def test_an_rclpy_error_mid_run_halts_every_robot_and_says_so(plan_h: Path, tmp_path: Path) -> None:
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, green={"raise_after": 1.0})
    assert done.returncode == 1
    assert report["outcome"].startswith("aborted at ") and "RCLError: failed to take response" in report["outcome"]
    assert report["outcome"].endswith("every goal cancelled") and "RCLError" in report["error"]
    _every_goal_ended(tmp_path)
    _one_error_line(done, "RCLError")


def test_a_signal_during_the_preflight_says_nothing_moved(plan_h: Path, tmp_path: Path) -> None:
    """Ctrl-C twice while the preflight waits for a nav2 that is not active: out within a poll, honest report."""
    proc = subprocess.Popen([_interpreter(), str(plan_h / "run_lab.py"), "--out", str(tmp_path / "run"),
                             "--nav2-timeout", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(_world(plan_h, tmp_path, green={"active": False}), tmp_path / "calls.jsonl"))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(c["call"] == "request_nomotion_update" for c in _calls(tmp_path)):
        time.sleep(0.02)
    first = _signal_when(proc, tmp_path, 0, [signal.SIGINT, signal.SIGINT])
    proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.monotonic() - first < 2.0
    report = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    assert report["outcome"] == "interrupted (SIGINT) during the preflight: nothing moved"
    assert _goals_sent(tmp_path) == 0


@pytest.mark.slow
def test_a_full_disk_mid_run_halts_every_robot_and_says_so_in_one_line(plan: Path, tmp_path: Path) -> None:
    """The run log cannot be written (here: a file-size limit, EFBIG, as ENOSPC would): the run aborts, every robot
    is halted, and the one line says what happened and that the report could not be written."""
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (6000, 6000))

    done = subprocess.run([_interpreter(), str(plan / "run_lab.py"), "--dry-run", "--speed", "2", "--out",
                           str(tmp_path / "run")], capture_output=True, text=True, timeout=120, preexec_fn=limit)
    assert done.returncode == 1
    _one_error_line(done, "the report could not be written", "aborted at", "cannot be written (File too large)",
                    "every goal cancelled")


@pytest.mark.slow  # two whole runs
@pytest.mark.parametrize("graph", ["fig2h", "fig2i"])
def test_a_nominal_plan_runs_to_the_end_polling_every_robot_ten_times_a_second(
        plan: Path, plan_h: Path, tmp_path: Path, graph: str) -> None:
    folder = plan_h if graph == "fig2h" else plan
    done, report = _run_lab(_interpreter(), folder, tmp_path)
    assert done.returncode == 0, done.stderr
    schedule = json.loads((folder / "schedule.json").read_text())
    assert report["finished"] and report["crossing_order"] == schedule["plan"]["crossing_order"]
    assert report["loop"]["rate_hz"] >= 10 and report["loop"]["max_gap_s"] <= 0.25
    _every_goal_ended(tmp_path)


class _SimulatedTimeFleet(KinematicFleet):
    """The dry run's kinematic robots on a simulated clock: ``sleep`` advances it instead of waiting."""

    def __init__(self, schedule: dict, speed: float) -> None:
        self.now = 0.0
        super().__init__(schedule, speed=speed, clock=lambda: self.now)

    def sleep(self, seconds: float) -> None:
        self.now += seconds


@pytest.mark.slow
def test_a_waiting_robots_line_says_for_how_long_every_ten_seconds(plan: Path, tmp_path: Path) -> None:
    """Slow robots (5 cm/s, 16 s a cell) keep others waiting: each waiting line is repeated with its duration."""
    schedule = json.loads((plan / "schedule.json").read_text())
    fleet, lines = _SimulatedTimeFleet(schedule, speed=0.05), []
    run = LabRun(schedule, fleet, out=tmp_path / "run", config=RunnerConfig(timeout=40.0), say=lines.append,
                 clock=lambda: fleet.now)
    assert not run.run() and run.outcome.startswith("aborted at 40.0 s: the schedule did not finish within 40 s")
    repeats = [line for line in lines if line.endswith(" s)") and " waits until " in line]
    assert repeats and all(re.search(r"\(for (1\d|2\d|3\d) s\)$", line) for line in repeats)
    assert any(line.startswith(("red", "blue", "green", "yellow")) and "(for 10 s)" in line for line in repeats)


@pytest.mark.slow
def test_robots_placed_on_each_others_cells_are_refused_even_with_set_initial_pose(plan_h: Path,
                                                                                  tmp_path: Path) -> None:
    """red and blue swapped: AMCL had each 3.2 m from its start cell, farther than AMCL would find it from the pose
    it is told, so sending the start poses would hide the swap; the preflight refuses both, nothing moves."""
    start = {r: d["start"] for r, d in json.loads((plan_h / "schedule.json").read_text())["robots"].items()}
    done, report = _run_lab(_interpreter(), plan_h, tmp_path, "--set-initial-pose",
                            red={"x": start["blue"]["x"], "yaw": start["blue"]["yaw"]},
                            blue={"x": start["red"]["x"], "yaw": start["red"]["yaw"]})
    assert done.returncode == 1 and _goals_sent(tmp_path) == 0
    problems = {c["robot"]: c["problems"] for c in report["preflight"]}
    for robot, cell in (("red", "(0, 1)"), ("blue", "(0, 5)")):
        assert problems[robot] == [f"its AMCL had it 3.20 m from its start cell {cell} before the initial pose, "
                                   f"farther than AMCL finds a robot from the pose it is told (about 1 m): check it "
                                   f"stands on {cell}, then set its pose in RViz"], problems[robot]


@pytest.mark.slow
def test_a_terminal_nobody_reads_never_holds_the_robots_up(plan_h: Path, tmp_path: Path) -> None:
    """stdout a pipe with 4 KiB of room that nobody reads (run_lab.py | less, Ctrl-S): the run goes on, and a
    SIGTERM still halts every robot within seconds."""
    import fcntl

    read_end, write_end = os.pipe()
    fcntl.fcntl(write_end, 1031, 4096)  # F_SETPIPE_SZ
    proc = subprocess.Popen([_interpreter(), str(plan_h / "run_lab.py"), "--out", str(tmp_path / "run")],
                            stdout=write_end, stderr=subprocess.PIPE, text=True,
                            env=_env(_world(plan_h, tmp_path, **{ns: {"speed": 0.5} for ns in
                                                                  ("red", "blue", "green", "yellow")}),
                                     tmp_path / "calls.jsonl"))
    os.close(write_end)
    try:
        time.sleep(8)  # the status lines fill the pipe within seconds
        first = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        assert proc.returncode == 143 and time.monotonic() - first < 3.0
    finally:
        os.close(read_end)
        proc.kill()
    report = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    assert report["outcome"].startswith("interrupted (SIGTERM) at ") and report["loop"]["max_gap_s"] < 0.5
    _every_goal_ended(tmp_path)


def test_ros2_that_cannot_start_is_one_line(plan_h: Path, tmp_path: Path) -> None:
    env = {**_env(tmp_path / "no-world.json", tmp_path / "calls.jsonl")}
    done = subprocess.run([_interpreter(), str(plan_h / "run_lab.py"), "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 1 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith("error: ROS 2 could not be set up (FileNotFoundError: ") and "nothing moved" in \
        done.stderr and not (tmp_path / "run" / "lab_run.json").exists()


def test_a_flag_error_is_one_line(plan_h: Path) -> None:
    for bad in (["--retries", "1e3"], ["--bogus"]):
        done = subprocess.run([_interpreter(), str(plan_h / "run_lab.py"), "--dry-run", *bad], capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and done.stderr.startswith("error: run_lab.py: ")


@pytest.mark.slow
def test_a_full_disk_before_the_first_goal_sends_nothing(plan: Path, tmp_path: Path) -> None:
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (1, 1))

    done = subprocess.run([_interpreter(), str(plan / "run_lab.py"), "--dry-run", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=60, preexec_fn=limit)
    assert done.returncode == 1 and "driving to" not in done.stdout
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: refused before the run: the run log ") and \
        "nothing moved" in lines[0] and "the report could not be written" in lines[0]


@pytest.mark.slow
def test_a_fleet_where_nothing_moves_any_more_is_named_then_aborted(tmp_path: Path) -> None:
    """red stalls short of a goal it never reaches while the others wait on it: before any per-robot bound,
    the fleet's idle bound names who waits for whom. A plan verified for harsh localization is refused with
    a 5 s idle bound (its confirmations may take longer); one verified for nominal runs."""
    policy = load_policy("fig2h")
    plan = play_grid(policy)
    for level in ("harsh", "nominal"):
        folder = tmp_path / level
        folder.mkdir()
        schedule = build_schedule(plan, GridLayout(), network=policy.network, graph_name="fig2h",
                                  policy_label="shipped policy fig2h", policy_file=shipped_policy_path("fig2h"),
                                  error_budget=verify_plan(plan.trace, GridLayout(), radius=ROBOT_RADIUS,
                                                           disturb=level))
        write_schedule(schedule, folder / "plan")
        done, report = _run_lab(_interpreter(), folder / "plan", folder, "--idle-timeout", "5",
                                red={"stall": 0.3, "stall_goal": 1})
        assert done.returncode == 1
        if level == "harsh":
            assert _goals_sent(folder) == 0 and "liveness: " in done.stderr
            assert "a longer --idle-timeout than 5 s" in done.stderr
    assert re.match(r"no goal was sent or done for [56] s: ", report["aborted"]) and "waits until red" in \
        report["aborted"]
    _every_goal_ended(folder)


@pytest.mark.slow
def test_a_cancel_nav2_refuses_is_named_not_taken_for_a_stop(plan_h: Path, tmp_path: Path) -> None:
    proc = subprocess.Popen([_interpreter(), str(plan_h / "run_lab.py"), "--out", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(_world(plan_h, tmp_path, **{ns: {"speed": 0.2, "cancel_refused": ns == "green"}
                                                                  for ns in ("red", "blue", "green", "yellow")}),
                                     tmp_path / "calls.jsonl"))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(c["call"] == "send_goal" and c["robot"] == "/green"
                                                  for c in _calls(tmp_path)):
        time.sleep(0.02)
    time.sleep(0.3)  # green drives (4 s a cell: longer than the halt's 3 s)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=60)
    report = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    assert report["halted"]["green"] == "nav2 refused to cancel its goal (code 1)"
    assert "NOT CONFIRMED STOPPED: green (nav2 refused to cancel its goal (code 1))" in report["outcome"]


@pytest.mark.slow
def test_a_runner_stopped_for_seconds_does_not_blame_nav2_for_its_own_silence(plan_h: Path, tmp_path: Path) -> None:
    """The runner process is stopped for 4 s (SIGSTOP, as a starved machine would): nav2's feedback waits in the
    queue meanwhile, so its silence counts from when the runner resumed; the plan still finishes."""
    proc = subprocess.Popen([_interpreter(), str(plan_h / "run_lab.py"), "--out", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(_world(plan_h, tmp_path), tmp_path / "calls.jsonl"))
    _signal_when(proc, tmp_path, 3, [signal.SIGSTOP])
    time.sleep(4)
    proc.send_signal(signal.SIGCONT)
    _, err = proc.communicate(timeout=120)
    report = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    assert proc.returncode == 0, err
    assert report["finished"] and report["loop"]["max_gap_s"] > 3.5


def test_the_live_view_to_nowhere_is_refused_before_the_run(plan: Path, tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(plan / "run_lab.py"), "--dry-run", "--out", str(tmp_path / "run"),
                           "--connect", f"rerun+http://127.0.0.1:{viewer.free_port()}/proxy"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "no Rerun viewer answers at" in done.stderr
    assert not (tmp_path / "run" / "lab_run.json").exists()


@pytest.mark.slow  # a whole dry run
def test_a_live_viewer_that_never_answers_never_holds_the_run_up(plan: Path, tmp_path: Path) -> None:
    """The viewer takes the connection and never answers: the run finishes as without a view, and ends by itself."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted: list = []
    threading.Thread(target=lambda: accepted.extend(server.accept() for _ in range(4)), daemon=True).start()
    started = time.monotonic()
    done = subprocess.run([sys.executable, str(plan / "run_lab.py"), "--dry-run", "--speed", "3", "--out",
                           str(tmp_path / "run"), "--connect", f"rerun+http://127.0.0.1:{server.getsockname()[1]}/proxy"],
                          capture_output=True, text=True, timeout=120)
    server.close()
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "run" / "lab_run.json").read_text())
    assert report["finished"] and report["loop"]["rate_hz"] >= 10 and time.monotonic() - started < 60


def test_the_live_view_on_a_taken_port_is_refused_before_the_run(plan: Path, tmp_path: Path) -> None:
    import socket

    from gvdn_lab.live import GRPC_PORT

    with socket.socket() as held:
        try:
            held.bind(("0.0.0.0", GRPC_PORT))
        except OSError:
            pytest.skip(f"port {GRPC_PORT} is taken on this machine already")
        held.listen(1)
        done = subprocess.run([sys.executable, str(plan / "run_lab.py"), "--dry-run", "--out", str(tmp_path / "run"),
                               "--serve"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and f"--serve needs port {GRPC_PORT}" in done.stderr
