"""A schedule run on navigators that report their own poses (the lab's path, ``sim2real.lab_run``): the
report and recording have rollout-physics's layout, and the verdict on the reported poses catches a near
miss, an off-cell stop, an abort and Ctrl-C."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from gvdn import load_policy
from gvdn.policy import shipped_policy_path
from gvdn.switch import AGENT_NAMES
from gvdn_lab.executor import ACTIVE, FAILED, IDLE, SUCCEEDED, ExecutorConfig, layout_of
from gvdn_lab.layout import GridLayout, MapFrame
from sim2real.cli import summary_table, verdict_lines
from sim2real.lab_run import NOT_OBSERVED, ReportedRun
from sim2real.plan import play_grid
from sim2real.recording import Recorder
from sim2real.rollout import RolloutConfig, run_schedule
from sim2real.schedule import build_schedule

DT = 0.1
"""Seconds per poll of the simulated clock."""


def _schedule(layout: GridLayout) -> dict:
    policy = load_policy("fig2i")
    doc = build_schedule(play_grid(policy), layout, network=policy.network, graph_name="fig2i",
                         policy_label="shipped policy fig2i", policy_file=shipped_policy_path("fig2i"))
    return json.loads(json.dumps(doc))  # as a lab reads it from its file


@pytest.fixture(scope="module")
def schedule() -> dict:
    return _schedule(GridLayout())


class _Driving:
    """A robot that drives straight to each goal at ``speed`` (m/s) in its map frame, through the listed
    ``via`` points of a waypoint first (a planner's detour), stopping ``short`` of the goal (m); it
    fails the goals in ``fail`` on arrival."""

    def __init__(self, robot: dict, *, speed: float = 0.3, via: dict | None = None, fail: tuple[str, ...] = (),
                 short: float = 0.0, sigma: float = 0.0) -> None:
        self.sigma = sigma
        self.xy = np.array([robot["start"]["x"], robot["start"]["y"]], dtype=float)
        self.yaw = float(robot["start"]["yaw"])
        self.ids = [w["id"] for w in robot["waypoints"]]
        self.speed, self.via, self.fail, self.short = speed, via or {}, fail, short
        self.route: list[np.ndarray] = []
        self.state, self.k, self.cancelled = IDLE, -1, 0
        self.last: tuple[float, float] | None = None

    def go_to(self, x: float, y: float, yaw: float) -> None:
        if self.last != (x, y) or self.state == SUCCEEDED:
            self.k += 1
        self.last = (x, y)
        goal = np.array([x, y])
        stop = goal - self.short * (goal - self.xy) / max(np.linalg.norm(goal - self.xy), 1e-9)
        self.route = [np.array(p, dtype=float) for p in self.via.get(self.ids[self.k], [])] + [stop]
        self.state = ACTIVE

    def tick(self) -> None:
        if self.state != ACTIVE:
            return
        step = self.speed * DT
        while self.route and step > 0:
            gap = self.route[0] - self.xy
            dist = float(np.linalg.norm(gap))
            if dist > 1e-9:
                self.yaw = math.atan2(gap[1], gap[0])
            if dist <= step:
                self.xy, step = self.route.pop(0), step - dist
            else:
                self.xy, step = self.xy + gap / dist * step, 0.0
        if not self.route:
            self.state = FAILED if self.ids[self.k] in self.fail else SUCCEEDED

    def status(self) -> str:
        return self.state

    def cancel(self) -> None:
        self.cancelled += 1
        self.state, self.route = IDLE, []

    def pose(self) -> tuple[float, float, float]:
        return float(self.xy[0]), float(self.xy[1]), self.yaw

    def uncertainty(self) -> float:
        return self.sigma


def _lab(schedule: dict, tmp_path: Path | None = None, *, interrupt_after: int | None = None,
         config: ExecutorConfig | None = None, **robots: dict) -> tuple[ReportedRun, dict, Recorder | None]:
    fleet = {name: _Driving(r, **robots.get(name, {})) for name, r in schedule["robots"].items()}
    recorder = None
    if tmp_path is not None:
        recorder = Recorder(tmp_path / "lab.rrd", layout=layout_of(schedule), n_agents=len(fleet), name="lab")
    run = ReportedRun(schedule, fleet, config=config, hooks=recorder)
    clock = {"t": 0.0, "ticks": 0}

    def tick() -> None:
        clock["t"] += DT
        clock["ticks"] += 1
        if interrupt_after is not None and clock["ticks"] == interrupt_after:
            raise KeyboardInterrupt
        for nav in fleet.values():
            nav.tick()

    run.run(clock=lambda: clock["t"], tick=tick, timeout=600.0)
    return run, fleet, recorder


def test_a_clean_lab_run_is_judged_and_recorded_like_rollout_physics(schedule: dict, tmp_path: Path) -> None:
    run, _, recorder = _lab(schedule, tmp_path)
    report = run.report()
    recorder.close()
    assert run.executor.finished and report.completed and report.agrees
    assert report.physics_crossing_order == schedule["plan"]["crossing_order"] == report.grid_crossing_order
    assert report.min_robot_clearance > 0.05 and not report.violations and not report.divergence
    assert verdict_lines(report)[-1].startswith("verdict: SAFE on the reported poses (contacts not observed)")
    assert "lab arrival" in summary_table(report) and "contacts not observed" in summary_table(report)
    # every grid step, move and wait as rollout-physics reports them
    moves = {(m.robot, m.index): m for m in report.moves}
    assert len(moves) == sum(len(r["waypoints"]) for r in schedule["robots"].values())
    assert all(m.done is not None and m.released is not None and m.in_cell for m in report.moves)
    green_waits = [m for m in report.moves if m.robot == "green" and m.waited_for]
    assert green_waits and all(m.wait > 0 for m in green_waits)
    assert len(report.steps) == schedule["plan"]["grid_steps"]
    assert report.makespan == pytest.approx(max(m.done for m in report.moves))
    # the same JSON layout as a simulated run of the same schedule
    sim = run_schedule(schedule=schedule, config=RolloutConfig()).to_dict()
    doc = json.loads(json.dumps(report.to_dict()))
    assert set(doc) == set(sim) and set(doc["summary"]) == set(sim["summary"])
    assert set(doc["moves"][0]) == set(sim["moves"][0]) and set(doc["steps"][0]) == set(sim["steps"][0])
    assert doc["mode"] == "lab" and doc["config"]["contacts"] == NOT_OBSERVED
    assert sorted(map(json.dumps, doc["dependencies"])) == sorted(map(json.dumps, sim["dependencies"]))
    # the same Rerun layout: robots from the reported poses, the grid, the log, the safety tab
    rows: dict[str, int] = {}
    for chunk in RrdReader(tmp_path / "lab.rrd").store().stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    expected = ["/grid/agents", "/grid/moves", "/world/targets", "/world/trails", "/events", "/safety",
                "/plots/step_duration", "/plots/min_distance", "/plots/clearance/robots/threshold"]
    expected += [f"/world/robots/{name}" for name in AGENT_NAMES] + [f"/plots/clearance/walls/{n}" for n in AGENT_NAMES]
    assert not [e for e in expected if e not in rows], [e for e in expected if e not in rows]
    assert rows["/world/robots/red"] >= report.makespan / 0.1 - 2  # a pose every sample_period


def test_map_frames_are_undone_before_judging(tmp_path: Path) -> None:
    """Each robot drives in its own rotated SLAM map; the verdict is taken in the world frame."""
    frames = {"red": MapFrame(10.0, (1.0, 0.5)), "blue": MapFrame(-3.0, (0.2, 0.0)),
              "green": MapFrame(92.0, (-4.0, 7.5)), "yellow": MapFrame(-175.0, (12.0, -3.0))}
    schedule = _schedule(GridLayout(frames=frames))
    run, fleet, _ = _lab(schedule)
    report = run.report()
    assert report.agrees and report.min_robot_clearance > 0.05, verdict_lines(report)
    red = fleet["red"]
    world = run.world_poses()[0]
    assert np.allclose(world[:2], GridLayout(frames=frames).from_map(red.xy, "red"))
    assert math.isclose(world[2], red.yaw - math.radians(10.0))


def test_a_detour_past_a_standing_robot_is_a_near_miss(schedule: dict) -> None:
    """Blue's navigator swerves to within 0.3 m of where red waits (its first waypoint, from step 1 to 9):
    UNSAFE, naming both and when."""
    red_waits = schedule["robots"]["red"]["waypoints"][0]
    first = schedule["robots"]["blue"]["waypoints"][0]["id"]
    run, _, _ = _lab(schedule, blue={"via": {first: [(red_waits["x"] + 0.3, red_waits["y"])]}})
    report = run.report()
    assert report.unsafe and not report.agrees
    iv = next(iv for iv in report.violations if set(iv.who) == {"red", "blue"})  # it passes green on the way too
    assert iv.kind == "robot-robot" and iv.value < 0.05 and iv.end >= iv.start > 0
    assert any(line.startswith("UNSAFE") and "red" in line and "blue" in line for line in verdict_lines(report))
    assert any(level == "ERROR" and "clearance robot-robot" in text for _, level, text in run.events)


def test_a_stop_outside_the_cell_is_a_divergence(schedule: dict) -> None:
    """A navigator that reports success 0.4 m short of every goal (a loose goal tolerance)."""
    run, _, _ = _lab(schedule, config=ExecutorConfig(min_clearance=0.0), yellow={"short": 0.4})
    report = run.report()
    assert report.divergence and {d["robot"] for d in report.divergence} == {"yellow"}
    assert any(line.startswith("DIVERGED yellow") for line in verdict_lines(report))


def test_an_abort_and_ctrl_c_stop_every_robot_and_keep_the_report(schedule: dict, tmp_path: Path) -> None:
    run, fleet, recorder = _lab(schedule, tmp_path, blue={"fail": ("blue#2",)})
    report = run.report()
    recorder.close()
    assert report.stall is not None and report.stall.reason == "blue's goal blue#2 failed 3 times"
    assert all(nav.cancelled for nav in fleet.values()) and not report.completed
    assert any(line.startswith("STALLED") for line in verdict_lines(report)) and (tmp_path / "lab.rrd").is_file()
    assert json.loads(json.dumps(report.to_dict()))["summary"]["stalled"] is True

    run, fleet, _ = _lab(schedule, interrupt_after=50)
    report = run.report()
    assert run.executor.aborted == "interrupted (Ctrl-C)" and report.stall.reason == "interrupted (Ctrl-C)"
    assert all(nav.cancelled for nav in fleet.values())
    waiting = {r["robot"]: r["state"] for r in report.stall.robots}
    assert set(waiting) == set(AGENT_NAMES)  # nobody had finished after 5 s; each says where it was
