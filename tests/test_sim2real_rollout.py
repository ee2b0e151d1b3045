"""Real rollouts: grid plan -> execution (barrier, period, adg) -> MuJoCo, judged, and a real .rrd read back."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from gvdn import RelationalNetwork, load_policy, optimal_plan
from gvdn.errors import GvdnError
from gvdn.policy import GridPolicy
from gvdn.relational import PRESETS
from gvdn.switch import AGENT_NAMES, NOOP, Switch, SwitchOptions
from gvdn_lab.crossing import crossing_order
from gvdn_lab.layout import GridLayout, parse_layout
from sim2real.controller import PROFILES, WaypointConfig
from sim2real.disturbances import LEVELS, Disturbances
from sim2real.lab import Lab, LabConfig
from sim2real.plan import PlanPolicy
from sim2real.recording import Recorder
from sim2real.rollout import RolloutConfig, run_rollout

RERUN = Path(sys.executable).with_name("rerun")


def _grid_arrivals(policy) -> dict[str, int]:
    """Arrival steps from the grid env alone (the source of truth)."""
    env = Switch(n_agents=policy.n_agents, **policy.env_kwargs)
    obs, _ = env.reset()
    arrivals: dict[str, int] = {}
    while not env.agent_done.all():
        obs, _, terminated, _, _ = env.step(policy.act(obs))
        for i in np.flatnonzero(terminated):
            arrivals.setdefault(AGENT_NAMES[i], env.step_count)
    return arrivals


def _plan(graph: str) -> PlanPolicy:
    """The exact planner's optimal open-loop plan for a preset (not a trained policy)."""
    return PlanPolicy.optimal(RelationalNetwork.preset(graph))


@pytest.mark.parametrize("graph", ["fig2b", "fig2i"])
def test_plan_policy_replays_the_optimal_plan_on_the_grid(graph: str) -> None:
    network = RelationalNetwork.preset(graph)
    plan, policy = optimal_plan(network), PlanPolicy.optimal(network)
    env = Switch(n_agents=policy.n_agents, **policy.env_kwargs)
    obs, info = env.reset()
    trace = [info["positions"]]
    while not env.agent_done.all():
        obs, _, _, _, info = env.step(policy.act(obs))
        trace.append(info["positions"])
    assert [list(map(tuple, t)) for t in trace] == [list(p) for p in plan.positions]
    assert crossing_order(np.array(trace)) == plan.order
    later = obs.copy()
    later[:, -1] = (len(plan.actions) + 2) / policy.env_kwargs["max_steps"]
    assert (policy.act(later) == NOOP).all()  # NOOPs once the plan has ended


@pytest.fixture(scope="module")
def fig2i_run(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("rrd") / "fig2i.rrd"
    policy = _plan("fig2i")
    recorder = Recorder(path, layout=GridLayout(), n_agents=4, name="fig2i", network=policy.network)
    try:
        report = run_rollout(policy=policy, hooks=recorder, graph="fig2i")
    finally:
        recorder.close()
    return policy, report, path


def _same(a, b) -> bool:
    """Two reports equal in everything but the wall-clock figures."""
    da, db = a.to_dict(), b.to_dict()
    for d in (da, db):
        d.pop("wall_time")
        d["summary"].pop("real_time_factor")
    return da == db


def test_fig2i_executes_the_dependency_graph_and_reproduces_the_grid(fig2i_run) -> None:
    policy, report, _ = fig2i_run
    assert report.mode == "adg" and report.controller == "create3"  # the defaults
    assert not report.contacts and not report.violations and report.stall is None and not report.divergence
    assert report.physics_arrival_step == report.grid_arrival_step == _grid_arrivals(policy)
    assert report.grid_crossing_order == report.physics_crossing_order == ["yellow", "blue", "green", "red"]
    assert report.agrees and report.completed and not report.warnings
    assert all(m.in_cell and m.done is not None and m.released <= m.started <= m.reached <= m.done
               for m in report.moves)
    # the grid lets green follow blue into the cell blue leaves; green waited for that edge of the graph
    follow_step = next(s for s in report.steps if ["green", "blue"] in s.followers)
    green = next(m for m in report.moves if m.robot == "green" and m.step == follow_step.step)
    assert any(w.startswith("green waits until blue has left") for w in green.waited_for) and green.wait > 0.5
    assert report.min_robot_clearance > 0.3 and report.min_wall > 0.15
    assert report.makespan == pytest.approx(max(m.done for m in report.moves))
    assert {"robot": "green", "step": follow_step.step, "move": green.index, "waits_for": "blue",
            "leaving": green.dst} in [{k: e[k] for k in ("robot", "step", "move", "waits_for", "leaving")}
                                     for e in report.dependencies]
    doc = json.loads(json.dumps(report.to_dict()))
    assert doc["summary"]["agrees_with_grid"] is True and doc["summary"]["unsafe"] is False
    assert len(doc["steps"]) == len(report.steps) == max(report.grid_arrival_step.values())


def test_recording_has_layers_timelines_safety_and_the_network(fig2i_run) -> None:
    _, report, path = fig2i_run
    reader = RrdReader(path)
    assert reader.recordings() and reader.blueprints()  # data and the default blueprint
    schema = str(reader.store().schema())
    for timeline in ("grid_step", "sim_time"):
        assert f"timeline:{timeline}" in schema
    rows: dict[str, int] = {}
    quats = None
    boxes: dict[str, np.ndarray] = {}
    for chunk in reader.store().stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        if chunk.entity_path == "/world/robots/blue" and quats is None:
            quats = chunk.to_record_batch().column("Transform3D:quaternion")
        if chunk.entity_path in ("/world/walls", "/world/goals"):
            batch = chunk.to_record_batch()
            boxes[chunk.entity_path] = np.hstack([np.array(batch.column(f"Boxes3D:{c}").to_pylist()[0])
                                                  for c in ("centers", "half_sizes")])
    expected = ["/grid/walls", "/grid/cells", "/grid/goals", "/grid/agents", "/grid/moves", "/grid/blocked",
                "/world/floor", "/world/walls", "/world/goals", "/world/targets", "/world/trails", "/events",
                "/plots/min_distance", "/plots/step_duration", "/network", "/network_table", "/safety",
                "/plots/clearance/robots/threshold", "/plots/clearance/walls/threshold",
                "/plots/clearance/robots/green-yellow"]
    for name in AGENT_NAMES:
        expected += [f"/world/robots/{name}", f"/world/robots/{name}/body", f"/plots/clearance/walls/{name}",
                     f"/plots/linear_velocity/{name}", f"/plots/angular_velocity/{name}",
                     f"/plots/wheel_speed/{name}/left", f"/plots/wheel_speed/{name}/right"]
    missing = [e for e in expected if e not in rows]
    assert not missing, missing
    # ~30 samples per simulated second, sent as columns
    assert rows["/world/robots/red"] == pytest.approx(report.sim_time * 30, rel=0.05)
    assert abs(rows["/plots/clearance/walls/red"] - rows["/world/robots/red"]) <= 1
    assert rows["/plots/step_duration"] == len(report.steps)
    assert rows["/safety"] >= 2 * sum(1 for m in report.moves if m.waited_for)  # each wait begins and ends
    # blue starts facing west: yaw pi, so Rerun's x, y, z, w quaternion is about (0, 0, +-1, 0)
    _, _, z, w = quats[0].as_py()[0]
    assert abs(z) > 0.99 and abs(w) < 0.1
    # the 3D lab is drawn where the compiled model has its boxes: every wall block, the fence and the goal pads
    model = Lab(LabConfig()).model
    for entity, prefix in (("/world/walls", "wall_"), ("/world/goals", "goal_")):
        geoms = [model.geom(g) for g in range(model.ngeom) if model.geom(g).name.startswith(prefix)]
        assert np.allclose(boxes[entity], [[*g.pos, *g.size] for g in geoms], atol=1e-6), entity
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, check=False)
    assert verify.returncode == 0, verify.stderr


def test_the_grid_shows_where_the_executed_run_has_each_agent_never_ahead(fig2i_run) -> None:
    """``grid/agents`` starts at step 0 with the start cells and moves an agent only once the executed run has
    finished its move: at every time the grid agrees with the moves done by then."""
    _, report, path = fig2i_run
    times, cells = [], []
    for chunk in RrdReader(path).store().stream():
        if chunk.entity_path == "/grid/agents":
            batch = chunk.to_record_batch()
            times += [t.total_seconds() for t in batch.column("sim_time").to_pylist()]
            steps = batch.column("grid_step").to_pylist()
            cells += [[(round(y), round(x)) for x, y in p] for p in batch.column("Points2D:positions").to_pylist()]
    assert times[0] == 0.0 and steps[0] == 0 and len(times) == len(report.moves) + 1
    first = {m.robot: tuple(m.src) for m in sorted(report.moves, key=lambda m: -m.step)}  # each one's first src
    last = dict(zip(times, cells, strict=True))  # at one time, what a viewer shows is the last row logged there
    for t, drawn in last.items():
        for i, name in enumerate(AGENT_NAMES):
            done = [m for m in report.moves if m.robot == name and m.done is not None and m.done <= t + 1e-9]
            assert drawn[i] == (tuple(max(done, key=lambda m: m.done).dst) if done else first[name]), (t, name)


def test_a_move_never_done_never_moves_its_agent_on_the_grid() -> None:
    from types import SimpleNamespace

    from sim2real.rerun_layers import executed_cells

    moves = [SimpleNamespace(robot="red", step=1, dst=[1, 1], done=2.0),
             SimpleNamespace(robot="blue", step=1, dst=[1, 5], done=None),  # a stalled move
             SimpleNamespace(robot="red", step=2, dst=[1, 2], done=5.0)]
    times, steps, states = executed_cells([(0, 1), (0, 5)], moves, ["red", "blue"])
    assert times == [0.0, 2.0, 5.0] and steps == [0, 1, 2]
    assert states == [[(0, 1), (0, 5)], [(1, 1), (0, 5)], [(1, 2), (0, 5)]]


def test_recorder_takes_plain_arrays(tmp_path: Path) -> None:
    """No lab needed: robots heading north (+y) at 0.3 m/s have that forward speed, and clearances use ``radius``."""
    recorder = Recorder(tmp_path / "plain.rrd", layout=GridLayout(), n_agents=2, radius=0.1)
    north = np.tile([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)], (2, 1))  # x, y, z, w: yaw pi/2
    for k in range(5):
        y = 0.03 * k
        recorder.sample(t=0.1 * k, step=1, position=np.array([[0.0, y, 0.0], [1.0, y, 0.0]]), quat=north,
                        velocity=np.array([[0.0, 0.3], [0.0, 0.3]]), yaw_rate=np.zeros(2), wheels=np.ones((2, 2)))
    recorder.close()
    series = {}
    for chunk in RrdReader(tmp_path / "plain.rrd").store().stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:  # the time series, not their static line styles
            series[chunk.entity_path] = np.concatenate(batch.column("Scalars:scalars").to_pylist())
    assert np.allclose(series["/plots/linear_velocity/red"], 0.3)
    assert np.allclose(series["/plots/clearance/robots/red-blue"], 1.0 - 2 * 0.1)


@pytest.mark.parametrize("graph", [g if g in ("fig2a", "fig2i") else pytest.param(g, marks=pytest.mark.slow)
                                   for g in sorted(PRESETS)])  # two in the fast tier, all nine in the full one
def test_every_preset_agrees_without_collisions_and_adg_is_not_slower(graph: str) -> None:
    policy = _plan(graph)
    plan = optimal_plan(policy.network)
    makespans = {}
    for execution in ("barrier", "adg"):
        report = run_rollout(policy=policy, graph=graph, config=RolloutConfig(execution=execution))
        assert not report.unsafe, [c.describe("contact") for c in report.contacts + report.violations]
        assert report.divergences == 0 and report.completed
        assert report.agrees, (report.grid_crossing_order, report.physics_crossing_order)
        assert report.grid_crossing_order == list(plan.order)
        assert list(report.grid_arrival_step.values()) == list(plan.arrival_steps)
        makespans[execution] = report.makespan
    # adg never waits for a barrier. A plan with nothing to overlap (fig2a, c: blue waits until red is through)
    # can end a tick or two later: adg starts each move in the tick the last one ended, the barrier a tick
    # later, on a robot that has settled one tick longer, so its next move may end a tick sooner.
    assert makespans["adg"] <= makespans["barrier"] + 2 * RolloutConfig().control_dt + 1e-9, makespans


def test_period_runs_until_everyone_arrives_and_counts_late_moves_apart_from_danger() -> None:
    policy = _plan("fig2b")
    slow = run_rollout(policy=policy, config=RolloutConfig(step_period=6.0))
    assert slow.mode == "period:6" and slow.late_moves == 0 and slow.agrees
    for s in slow.steps:
        assert s.start == pytest.approx(6.0 * (s.step - 1))
    for m in slow.moves:  # each move starts on its slot, on time
        assert m.released == pytest.approx(6.0 * (m.step - 1), abs=0.051) and m.done <= 6.0 * m.step
    late = run_rollout(policy=policy, config=RolloutConfig(execution="period", step_period=3.0))
    assert late.late_moves > 0 and late.completed and not late.unsafe  # late, and it goes on until all arrive
    assert late.makespan > 3.0 * len(late.steps)  # the real finish time, not N x period
    assert not late.divergence  # a late robot is late, not off its cell
    for m in late.moves:
        assert (m.late_by is None) == (m.done <= 3.0 * m.step + 1e-9)
        assert m.late_by is None or m.late_by == pytest.approx(m.done - 3.0 * m.step)
    assert late.physics_arrival_step != late.grid_arrival_step and not late.agrees


def test_time_triggered_dispatch_too_fast_collides_head_on_and_stalls() -> None:
    report = run_rollout(policy=_plan("fig2b"), config=RolloutConfig(step_period=2.0))
    (contact,) = [c for c in report.contacts if c.kind == "robot-robot"]
    assert contact.who == ["red", "blue"] and contact.end - contact.start > 5.0  # one interval, however long
    assert report.stall is not None and {r["robot"] for r in report.stall.robots} == {"red", "blue"}
    assert all(r["state"].startswith("has not reached (1, 1)") for r in report.stall.robots)
    assert report.unsafe and not report.completed and report.makespan is None


def _blue_corridor_north(shift: float) -> GridLayout:
    """Blue's calibrated corridor cells (1, 2)-(1, 4) moved ``shift`` m north, towards the wall."""
    return parse_layout({"robots": {"blue": {f"1,{c}": [0.8 * c, -0.8 + shift] for c in (2, 3, 4)}}}, strict=False)


def test_a_layout_that_brings_a_robot_to_a_wall_is_refused_by_the_budget_naming_it() -> None:
    with pytest.raises(GvdnError, match=r"budget fails: walls: blue .* of runs touch a wall, at most 0.5 % accepted"):
        run_rollout(policy=load_policy("fig2i"), layout=_blue_corridor_north(0.22))


def test_a_near_miss_with_a_wall_is_unsafe_and_names_the_robot() -> None:
    report = run_rollout(policy=load_policy("fig2i"), layout=_blue_corridor_north(0.22),
                         config=RolloutConfig(ignore_error_budget=True))
    assert not report.contacts  # no contact ...
    (iv,) = report.violations  # ... but one clearance violation: blue, in the corridor steps, by the wall
    assert iv.kind == "robot-wall" and iv.who == ["blue"] and iv.value < 0.02
    assert len(iv.steps) >= 2 and iv.end - iv.start > 2.0
    assert report.unsafe and not report.agrees


@pytest.mark.slow  # a few rollouts: the full tier runs it
def test_one_wall_scrape_is_one_contact_interval() -> None:
    report = run_rollout(policy=load_policy("fig2i"), layout=_blue_corridor_north(0.25),
                         config=RolloutConfig(ignore_error_budget=True))
    walls = [c for c in report.contacts if c.kind == "robot-wall"]
    assert len(walls) == 1 and walls[0].who == ["blue"] and walls[0].end - walls[0].start > 5.0
    assert "blue/hull" in walls[0].geoms and any(g.startswith("wall_") for g in walls[0].geoms)
    assert report.stall is not None  # pressed against the wall, blue never reaches its cell ...
    stuck = {r["robot"]: r["state"] for r in report.stall.robots}
    assert stuck["blue"].startswith("has not reached")  # ... and the others wait for it
    assert any("waits until blue" in state or "blue" in state for name, state in stuck.items() if name != "blue")
    assert report.makespan is None and not report.completed


def test_contacts_are_classified_by_geom_pair() -> None:
    lab = Lab(LabConfig(n_robots=2))
    lab.reset(np.array([[1.6, -0.8, 0.0], [1.9, -0.8, 0.0]]))  # 0.3 m apart: the 0.342 m shells overlap
    lab.step(1)
    kinds = {(k, a, b, g1.split("/")[-1], g2.split("/")[-1]) for k, a, b, _, _, g1, g2 in lab.contacts()}
    assert kinds == {("robot-robot", 0, 1, "hull", "hull")}
    lab.reset(np.array([[1.6, -0.8 + 0.25, 0.0], [4.0, -0.8, 0.0]]))  # red's shell inside the wall north of (1, 2)
    lab.step(1)
    found = lab.contacts()
    assert found and {f[0] for f in found} == {"robot-wall"} and all(f[3] > 0.01 for f in found)
    lab.reset(np.array([[0.0, 0.0, 0.0], [4.0, -0.8, 0.0]]))  # apart and clear: only wheels on the floor
    lab.step(20)
    assert lab.data.ncon > 0 and lab.contacts() == []


def test_a_robot_that_cannot_reach_its_cell_is_a_stall_naming_who_waits_for_whom() -> None:
    # red's calibrated bridge cell is inside the wall north of it
    layout = parse_layout({"robots": {"red": {"1,2": [1.6, -0.45]}}}, strict=False)  # a calibration no lab passes
    report = run_rollout(policy=_plan("fig2a"), layout=layout,
                         config=RolloutConfig(step_timeout=10.0, ignore_error_budget=True))
    assert report.stall is not None and report.stall.time - report.stall.since == pytest.approx(10.0, abs=0.06)
    states = {r["robot"]: r["state"] for r in report.stall.robots}
    assert states["red"].startswith("has not reached (1, 2)")
    assert states["blue"] == "waits: blue waits until red has left (1, 5)"
    assert {c.kind for c in report.contacts} == {"robot-wall"} and report.unsafe


def test_cells_too_small_to_pass_are_refused_and_half_metre_cells_run() -> None:
    with pytest.raises(GvdnError, match="too small"):
        run_rollout(policy=_plan("fig2a"), layout=GridLayout(cell_size=0.43))
    report = run_rollout(policy=load_policy("fig2i"), layout=GridLayout(cell_size=0.5))
    assert report.completed and report.agrees and not report.unsafe


def test_divergence_is_judged_against_the_calibrated_targets() -> None:
    # red's (1, 5) measured half a cell east of nominal: red stops on the nominal border with (1, 6)
    layout = parse_layout({"cell_size": 1.2, "robots": {"red": {"1,5": [6.6, -1.2]}}}, strict=False)
    report = run_rollout(policy=_plan("fig2a"), layout=layout)
    assert report.divergences == 0 and report.collisions == 0 and report.agrees
    assert report.config["layout"]["calibration"] == {"red": {"1,5": [6.6, -1.2]}}
    move = next(m for m in report.moves if m.robot == "red" and m.dst == [1, 5])
    assert math.dist(move.end_xy, (6.6, -1.2)) < 0.03
    assert layout.locate(*move.end_xy, robot="red") == (1, 5)
    assert layout.world_to_cell(*move.end_xy) == (1, 6)  # the nominal squares alone would have called it a divergence


def test_a_real_gvdn_policy_object_drives_the_robots() -> None:
    """Any policy with act/n_agents/env_kwargs works; here gvdn's greedy MLP policy with random weights."""
    rng = np.random.default_rng(5)
    n, d, h = 2, 3, 16
    shapes = {"w1": (n, d, h), "b1": (n, 1, h), "w2": (n, h, h), "b2": (n, 1, h), "w3": (n, h, 5), "b3": (n, 1, 5)}
    params = {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()}
    policy = GridPolicy(params=params, network=RelationalNetwork.preset("fig2a"), options=SwitchOptions(max_steps=12))
    report = run_rollout(policy=policy)
    assert report.moves, "these weights move the robots"
    assert not report.unsafe and report.divergences == 0 and report.completed
    for m in report.moves:  # each robot ends every move in the cell the grid put it in
        assert m.in_cell and report.steps[m.step - 1].cells[m.robot] == m.dst
    assert report.physics_arrival_step == report.grid_arrival_step


def test_start_jitter_is_seeded() -> None:
    policy = _plan("fig2a")
    a = run_rollout(policy=policy, config=RolloutConfig(seed=3))
    b = run_rollout(policy=policy, config=RolloutConfig(seed=3))
    c = run_rollout(policy=policy, config=RolloutConfig(seed=4))
    assert _same(a, b) and not _same(a, c)
    assert a.agrees and c.agrees and math.isfinite(a.sim_time)


@pytest.mark.slow  # three rollouts: the full tier runs it
def test_disturbances_at_zero_change_nothing() -> None:
    policy = _plan("fig2i")
    zero = Disturbances(retry_timeout=3.0, loc_bias_tau=2.0)  # every value at zero (the time constants idle)
    for execution in ("barrier", "adg"):
        a = run_rollout(policy=policy, config=RolloutConfig(execution=execution))
        b = run_rollout(policy=policy, config=RolloutConfig(execution=execution, disturbances=zero))
        da, db = a.to_dict(), b.to_dict()
        for d in (da, db):
            d.pop("wall_time"), d["summary"].pop("real_time_factor"), d.pop("config"), d.pop("disturbance")
            d["error_budget"].pop("errors")  # the model records the idle time constant
        assert da == db


@pytest.mark.slow  # a few seconds: the full tier runs it
def test_disturbances_are_drawn_from_the_seed_and_slow_the_robots() -> None:
    policy = load_policy("fig2i")
    config = RolloutConfig(disturbances=LEVELS["moderate"], seed=11)
    a, b = run_rollout(policy=policy, config=config), run_rollout(policy=policy, config=config)
    c = run_rollout(policy=policy, config=RolloutConfig(disturbances=LEVELS["moderate"], seed=12))
    assert _same(a, b) and not _same(a, c)
    nominal = run_rollout(policy=policy)
    assert a.makespan > nominal.makespan and max(a.disturbance["start_delay"]) > 0
    assert min(a.disturbance["speed_factor"]) < 1 and a.agrees  # slower, later, and still safe and faithful


def test_the_nav2_profile_is_slower_and_judged_on_cells_not_on_its_tolerance() -> None:
    policy = load_policy("fig2i")
    create3 = run_rollout(policy=policy)
    nav2 = run_rollout(policy=policy, config=RolloutConfig(controller="tb4-nav2", goal_tolerance=0.25,
                                                           ignore_error_budget=True))
    assert nav2.completed and nav2.agrees and not nav2.unsafe
    assert nav2.makespan > 1.1 * create3.makespan
    # nav2 stops anywhere within its goal tolerance (0.25 m here); the check is the grid cell, not that tolerance
    off = [math.dist(m.end_xy, GridLayout().nominal(*m.dst)) for m in nav2.moves]
    assert max(off) > 0.1 and all(m.in_cell for m in nav2.moves)
    assert not nav2.error_budget["holds"]


class _RandomActions:
    """Uniform random joint actions: many moves, blocked moves and followings the trained agents rarely make."""

    def __init__(self, n_agents: int, seed: int) -> None:
        self.n_agents = n_agents
        self.env_kwargs = {"clock": True, "full_observable": False, "step_cost": -0.1, "max_steps": 30}
        self._rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._rng.integers(0, 5, self.n_agents)


@pytest.mark.slow  # a few rollouts: the full tier runs it
@pytest.mark.parametrize("seed", range(6))
def test_random_actions_never_collide_or_diverge(seed: int) -> None:
    n_agents = 2 + seed % 3
    execution = ("adg", "barrier")[seed % 2]
    report = run_rollout(policy=_RandomActions(n_agents, seed), config=RolloutConfig(seed=seed, execution=execution))
    assert len(report.moves) > 10
    assert any(s.blocked for s in report.steps)  # blocked robots hold their cell (no divergence below)
    assert not report.unsafe and report.divergences == 0 and report.completed
    assert report.physics_arrival_step == report.grid_arrival_step


def test_floor_friction_is_lowered_for_the_run_and_restored_for_the_next() -> None:
    lab = Lab(LabConfig(n_robots=2))
    compiled = lab.model.geom_friction.copy()
    wheels = [lab.model.geom(f"{name}/{side}_wheel").id for name in ("red", "blue") for side in ("left", "right")]
    report = run_rollout(policy=_plan("fig2a"), lab=lab,
                         config=RolloutConfig(disturbances=Disturbances(friction_loss=0.9), seed=1))
    factors = report.disturbance["friction_factor"]
    np.testing.assert_allclose(lab.model.geom_friction[wheels, 0], np.repeat(factors, 2) * compiled[wheels, 0],
                               rtol=1e-3)
    floor = lab.model.geom("floor").id
    assert lab.model.geom_friction[floor, 0] == pytest.approx(min(factors) * compiled[wheels[0], 0], rel=1e-3)
    run_rollout(policy=_plan("fig2a"), lab=lab)  # a nominal run on the same lab: the floor as compiled
    np.testing.assert_array_equal(lab.model.geom_friction, compiled)


def test_waiting_for_the_clock_is_not_a_stall_and_the_time_limit_is_its_own_reason() -> None:
    policy = _plan("fig2a")
    slow = run_rollout(policy=policy, config=RolloutConfig(step_period=11.0, step_timeout=5.0))
    assert slow.stall is None and slow.completed  # robots idle ~7 s for their slots, longer than the timeout
    with pytest.raises(GvdnError, match=r"error budget fails: pace: .* 10 s of time limit"):
        run_rollout(policy=policy, config=RolloutConfig(max_time=10.0))  # the budget sees it cannot be done
    capped = run_rollout(policy=policy, config=RolloutConfig(max_time=10.0, ignore_error_budget=True))
    assert capped.stall is not None and capped.stall.reason == "the time limit of 10 s was reached"
    assert not capped.completed and capped.makespan is None
    with pytest.raises(GvdnError, match=r"0\.1-600 s"):
        RolloutConfig(step_period=1e-310)


def test_a_move_reported_done_off_its_cell_is_a_divergence(monkeypatch: pytest.MonkeyPatch) -> None:
    # a navigator whose goal tolerance (0.45 m) exceeds half a cell reports success a cell short
    sloppy = replace(PROFILES["create3"], name="sloppy", waypoint=WaypointConfig(position_tolerance=0.45,
                                                                                 reengage_distance=0.5))
    monkeypatch.setitem(PROFILES, "sloppy", sloppy)
    report = run_rollout(policy=_plan("fig2a"), config=RolloutConfig(controller="sloppy", step_timeout=10.0,
                                                                      ignore_error_budget=True))
    assert report.divergence and not report.agrees
    first = report.divergence[0]
    assert first["robot"] in ("red", "blue") and first["reason"].startswith("ended its move off")
    assert first["distance"] > 0.4  # where it stopped, from the centre of the cell it was sent to
