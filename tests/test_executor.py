"""The schedule executor: an exported schedule driven through the navigator protocol, in MuJoCo and with
scripted navigators that fail, stall or finish."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gvdn import load_policy
from gvdn.errors import GvdnError
from gvdn.policy import shipped_policy_path
from gvdn_lab.executor import ACTIVE, FAILED, IDLE, SUCCEEDED, ExecutorConfig, ScheduleExecutor
from gvdn_lab.layout import GridLayout
from sim2real.disturbances import LEVELS
from sim2real.executor import plan_of
from sim2real.plan import play_grid
from sim2real.rollout import RolloutConfig, run_rollout, run_schedule
from sim2real.schedule import build_schedule, write_schedule

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fig2i_schedule(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """fig2i's schedule as export-schedule writes it, read back from its JSON file."""
    policy = load_policy("fig2i")
    schedule = build_schedule(play_grid(policy), GridLayout(), network=policy.network, graph_name="fig2i",
                              policy_label="shipped policy fig2i", policy_file=shipped_policy_path("fig2i"))
    out = tmp_path_factory.mktemp("plan") / "plan"
    write_schedule(schedule, out)
    return json.loads((out / "schedule.json").read_text())


def _facts(report) -> dict:
    return {"arrival_time": report.arrival_time, "arrival_step": report.physics_arrival_step,
            "order": report.physics_crossing_order, "pairs": report.min_pair_clearance,
            "walls": report.min_wall_clearance, "makespan": report.makespan,
            "released": [(m.robot, m.index, m.released) for m in report.moves]}


@pytest.mark.slow  # a few rollouts: the full tier runs it
@pytest.mark.parametrize("level", ["nominal", "moderate"])
def test_the_exported_schedule_in_mujoco_is_rollout_physics_adg(fig2i_schedule: dict, level: str) -> None:
    config = RolloutConfig(execution="adg", disturbances=LEVELS[level], seed=4)
    from_schedule = run_schedule(schedule=fig2i_schedule, config=config)
    from_policy = run_rollout(policy=load_policy("fig2i"), config=config)
    assert _facts(from_schedule) == _facts(from_policy)
    assert from_schedule.agrees and from_schedule.grid_crossing_order == fig2i_schedule["plan"]["crossing_order"]


def test_the_plan_is_read_back_from_the_schedule(fig2i_schedule: dict) -> None:
    plan, grid = plan_of(fig2i_schedule), play_grid(load_policy("fig2i"))
    assert (plan.trace == grid.trace).all() and plan.arrival_step == grid.arrival_step
    broken = json.loads(json.dumps(fig2i_schedule))
    broken["robots"]["blue"]["waypoints"][2]["from"] = [0, 0]
    with pytest.raises(GvdnError, match="blue#2 starts at"):
        plan_of(broken)
    with pytest.raises(GvdnError, match="dependency graph"):
        run_schedule(schedule=fig2i_schedule, config=RolloutConfig(execution="barrier"))


class _Scripted:
    """A navigator that reaches each goal ``ticks`` polls after it was sent (teleporting there), and fails
    the goals listed in ``fail`` (every time) or never finishes those in ``hang``."""

    def __init__(self, start: tuple[float, float], *, ticks: int = 3, fail: tuple[str, ...] = (),
                 hang: tuple[str, ...] = (), ids: list[str] | None = None, sigma: float = 0.0) -> None:
        self.xy, self.ticks, self.fail, self.hang, self.sigma = start, ticks, fail, hang, sigma
        self.ids, self.goal, self.left, self.state = ids or [], None, 0, IDLE
        self.sent: list[tuple[float, float]] = []
        self.k = 0  # the waypoint being driven to (a retry sends the same one again)
        self.cancelled = 0

    def go_to(self, x: float, y: float, yaw: float) -> None:
        if not self.sent or self.sent[-1] != (x, y) or self.state == SUCCEEDED:
            self.k += 1
        self.goal, self.left, self.state = (x, y), self.ticks, ACTIVE
        self.sent.append((x, y))

    def tick(self) -> None:
        if self.state != ACTIVE:
            return
        gid = self.ids[self.k - 1]
        self.left -= 1
        if self.left <= 0 and gid not in self.hang:
            if gid in self.fail:
                self.state = FAILED
            else:
                self.xy, self.state = self.goal, SUCCEEDED

    def status(self) -> str:
        return self.state

    def cancel(self) -> None:
        self.cancelled += 1
        self.state = IDLE

    def pose(self) -> tuple[float, float, float]:
        return (*self.xy, 0.0)

    def uncertainty(self) -> float:
        return self.sigma


def _fleet(schedule: dict, **kwargs) -> dict[str, _Scripted]:
    fleet = {}
    for name, robot in schedule["robots"].items():
        ids = [w["id"] for w in robot["waypoints"]]
        fleet[name] = _Scripted((robot["start"]["x"], robot["start"]["y"]), ids=ids, **kwargs)
    return fleet


def _run(schedule: dict, fleet: dict[str, _Scripted], *, config: ExecutorConfig | None = None,
         limit: int = 2000) -> tuple[ScheduleExecutor, list[tuple[str, str]]]:
    logs: list[tuple[str, str]] = []
    ex = ScheduleExecutor(schedule, fleet, config=config, log=lambda level, text: logs.append((level, text)))
    clock = {"t": 0.0}

    def tick() -> None:
        clock["t"] += 0.5
        for nav in fleet.values():
            nav.tick()

    ex.run(clock=lambda: clock["t"], tick=tick, timeout=limit)
    return ex, logs


def test_scripted_navigators_finish_the_schedule_in_the_graphs_order(fig2i_schedule: dict) -> None:
    fleet = _fleet(fig2i_schedule)
    ex, _ = _run(fig2i_schedule, fleet)
    assert ex.finished and ex.aborted is None
    for name, robot in fig2i_schedule["robots"].items():  # every waypoint sent once, in order, where the JSON says
        assert fleet[name].sent == [(w["x"], w["y"]) for w in robot["waypoints"]]
        for w, log in zip(robot["waypoints"], ex.logs[name], strict=True):
            for dep in w["wait_for"]:  # a waypoint goes only after the one it waits for was sent
                other, k = ex.index[dep["waypoint"]]
                assert ex.logs[other][k].sent < log.sent


def test_a_failing_goal_is_retried_then_the_run_aborts_and_stops_every_robot(fig2i_schedule: dict) -> None:
    fleet = _fleet(fig2i_schedule, fail=("blue#2",))
    ex, logs = _run(fig2i_schedule, fleet, config=ExecutorConfig(retries=2))
    assert not ex.finished and ex.aborted == "blue's goal blue#2 failed 3 times"
    assert fleet["blue"].sent.count(tuple(fleet["blue"].sent[-1])) == 3  # the first send and two retries
    assert all(nav.cancelled >= 1 for nav in fleet.values())  # every robot stopped
    assert sum("sending it again" in text for _, text in logs) == 2 and logs[-1][0] == "ERROR"
    sent = {name: len(nav.sent) for name, nav in fleet.items()}
    ex.poll(10_000.0)  # after an abort nothing more is sent
    assert {name: len(nav.sent) for name, nav in fleet.items()} == sent


def test_a_goal_that_never_finishes_times_out(fig2i_schedule: dict) -> None:
    fleet = _fleet(fig2i_schedule, hang=("yellow#0",))
    ex, logs = _run(fig2i_schedule, fleet, config=ExecutorConfig(goal_timeout=5.0, retries=1))
    assert ex.aborted == "yellow's goal yellow#0 did not finish within 5 s 2 times"
    assert any("did not finish within 5 s; sending it again" in text for _, text in logs)


def test_an_executor_needs_a_navigator_per_robot_and_a_schedule(fig2i_schedule: dict) -> None:
    fleet = _fleet(fig2i_schedule)
    del fleet["green"]
    with pytest.raises(GvdnError, match="no navigator for green"):
        ScheduleExecutor(fig2i_schedule, fleet)
    with pytest.raises(GvdnError, match="not a gvdn schedule"):
        ScheduleExecutor({"schema": "other"}, fleet)


def test_an_uncertain_leaver_holds_the_waiter_and_the_wait_says_why(fig2i_schedule: dict) -> None:
    ex, logs = _run(fig2i_schedule, _fleet(fig2i_schedule, sigma=0.2), limit=200)
    assert not ex.finished  # 3 x 0.28 m is more than two robots in cells side by side can be apart
    waits = [text for _, text in logs if "is confirmed" in text]
    assert waits and "position uncertain, sigma 0.20 m" in waits[0] and "m needed" in waits[0]
    ex, _ = _run(fig2i_schedule, _fleet(fig2i_schedule, sigma=0.02))
    assert ex.finished


class _Spiking(_Scripted):
    """A navigator that says its goals succeed but never moves from its start, except that for the polls in
    ``spikes`` it reports itself at its latest goal (a localization error excursion of that many polls)."""

    def __init__(self, *args, spikes: range = range(0), **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.start, self.spikes, self.polls = self.xy, spikes, 0

    def tick(self) -> None:
        super().tick()
        self.polls += 1
        self.xy = self.goal if self.goal is not None and self.polls in self.spikes else self.start


@pytest.mark.parametrize(("spike_polls", "released"), [(1, False), (2, False), (12, True)])
def test_a_leaver_is_confirmed_only_by_a_report_that_holds_for_the_dwell(fig2i_schedule: dict, spike_polls: int,
                                                                          released: bool) -> None:
    """Every robot reports its start but one: red, stuck in its first cell, reports its goal for a few polls of
    0.1 s. A waiter of red's first cell goes only if that report held for the 0.5 s dwell (its mean, too)."""
    fleet = _fleet(fig2i_schedule, ticks=1)
    red = fig2i_schedule["robots"]["red"]
    fleet["red"] = _Spiking((red["start"]["x"], red["start"]["y"]), ids=[w["id"] for w in red["waypoints"]],
                            ticks=1, spikes=range(20, 20 + spike_polls))
    waiters = [(name, k) for name, robot in fig2i_schedule["robots"].items()
               for k, w in enumerate(robot["waypoints"]) if any(d["waypoint"] == "red#0" for d in w["wait_for"])]
    assert waiters
    ex = ScheduleExecutor(fig2i_schedule, fleet, config=ExecutorConfig(dwell=0.5))
    for poll in range(60):
        ex.poll(poll * 0.1)
        for nav in fleet.values():
            nav.tick()
    name, k = waiters[0]
    assert (ex.logs[name][k].sent is not None) is released


@pytest.mark.slow  # two rollouts: the full tier runs it
def test_the_simulation_drives_the_schedules_own_waypoints(fig2i_schedule: dict, tmp_path: Path) -> None:
    moved = json.loads(json.dumps(fig2i_schedule))
    last = moved["robots"]["red"]["waypoints"][-1]
    last["y"] = round(last["y"] + 0.03, 6)  # 3 cm north, within the calibration tolerance the check allows
    write_schedule(moved, tmp_path / "plan")
    from sim2real.executor import load_schedule

    plain = run_schedule(schedule=fig2i_schedule)
    shifted = run_schedule(schedule=load_schedule(tmp_path / "plan"))
    end = {m.robot: m.end_xy for m in plain.moves if m.index == len(fig2i_schedule["robots"][m.robot]["waypoints"]) - 1}
    end2 = {m.robot: m.end_xy for m in shifted.moves
            if m.index == len(fig2i_schedule["robots"][m.robot]["waypoints"]) - 1}
    assert end2["red"][1] - end["red"][1] == pytest.approx(0.03, abs=0.015)  # it stands where the lab would send it
    assert end2["blue"] == pytest.approx(end["blue"], abs=0.01)
