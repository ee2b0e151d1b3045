"""One definition of the game: ``SwitchOptions`` is checked once, and the env, the trainer's config,
policy files, the planner, the plan policy and the reproduction's optimum all use the game it names."""

from __future__ import annotations

import functools
import itertools
import json
import math

import gymnasium as gym
import numpy as np
import pytest
from magym_reference import ReferenceSwitch

from gvdn import GvdnError, RelationalNetwork, Switch, SwitchOptions, load_policy
from gvdn.checkpoint import load_npz, save_npz
from gvdn.cli.train_grid import main as train_grid
from gvdn.config import TrainConfig
from gvdn.planner import best_plans_by_order, optimal_plan
from gvdn.policy import GridPolicy, save_policy, shipped_policy_path
from gvdn.relational import PRESETS
from gvdn.reproduce import COLUMNS, score_column
from sim2real.plan import PlanPolicy, play_grid

# Other games than the paper's: a dearer step, a limit too short for the follower, and a step
# worth more than arriving early (agents linger and arrive on the last step).
GAMES = [SwitchOptions(step_cost=-0.2, max_steps=20), SwitchOptions(max_steps=9),
         SwitchOptions(step_cost=0.5, max_steps=20)]


def _one_line(excinfo: pytest.ExceptionInfo, *fragments: str) -> None:
    message = str(excinfo.value)
    assert "\n" not in message and all(f in message for f in fragments), message


def replay(plan, options: SwitchOptions) -> tuple[np.ndarray, float]:
    """``plan.actions`` played in ``Switch(**options.to_dict())``: each agent's reward sum, discounted team value."""
    env = Switch(n_agents=plan.n_agents, **options.to_dict())
    env.reset()
    total, value = np.zeros(plan.n_agents), 0.0
    for t, action in enumerate(plan.actions):
        _, rewards, _, _, _ = env.step(list(action))
        total += rewards
        value += plan.gamma**t * float(rewards @ np.array(plan.team_weights))
    assert env.agent_done.all(), "the plan must end the episode"
    return total, value


def brute_force_value(team_weights: tuple[float, ...], gamma: float, options: SwitchOptions) -> float:
    """The optimum by exhaustive search over every joint action, on the plain port of ma-gym's rules."""
    n = len(team_weights)
    ref = ReferenceSwitch(n, step_cost=options.step_cost, max_steps=options.max_steps)
    ref.reset()

    @functools.cache
    def value(cells: tuple[tuple[int, int], ...], steps: int) -> float:
        done = [list(cells[i]) == ref.goals[i] for i in range(n)]
        if all(done) or steps == options.max_steps:
            return 0.0
        outcomes = set()
        for joint in itertools.product(range(5), repeat=n):
            ref.reset()
            ref.grid = ref._grid()
            ref.pos = {i: list(c) for i, c in enumerate(cells)}
            for i, (r, c) in enumerate(cells):
                ref.grid[r][c] = i + 1
            ref.steps, ref.dones = steps, list(done)
            _, rewards, _ = ref.step(list(joint))
            outcomes.add((tuple(tuple(ref.pos[i]) for i in range(n)), tuple(rewards)))
        return max(float(np.dot(team_weights, r)) + gamma * value(after, steps + 1) for after, r in outcomes)

    return value(tuple(tuple(ref.starts[i]) for i in range(n)), 0)


@pytest.mark.parametrize("options", GAMES)
@pytest.mark.parametrize("preset", ["fig2b", "fig2d"])
def test_the_planner_solves_the_game_it_is_given(preset, options):
    net = RelationalNetwork.preset(preset)
    plan = optimal_plan(net, options=options)
    assert abs(plan.value - optimal_plan(net).value) > 0.1  # another game, another optimum
    total, value = replay(plan, options)
    assert tuple(float(x) for x in np.round(total, 9)) == plan.rewards  # the env pays what the plan says
    assert value == pytest.approx(plan.value, abs=1e-9)
    for order, best in best_plans_by_order(net, options=options).items():
        total, value = replay(best, options)
        assert best.order == order and tuple(float(x) for x in np.round(total, 9)) == best.rewards
        assert value == pytest.approx(best.value, abs=1e-9) and best.value <= plan.value + 1e-9


def test_the_planners_optimum_is_the_brute_force_one_in_other_games():
    for weights, options in [((1.0, 1.0), SwitchOptions(step_cost=-0.2, max_steps=12)),
                             ((1.0, 2.0), SwitchOptions(max_steps=9)),
                             ((2.0, 1.0), SwitchOptions(step_cost=0.5, max_steps=10))]:
        plan = optimal_plan(np.array(weights), options=options)
        assert plan.value == pytest.approx(brute_force_value(weights, 0.99, options), abs=1e-9), (weights, options)


def test_what_agents_observe_does_not_change_the_plan():
    net = RelationalNetwork.preset("fig2b")
    assert optimal_plan(net, options=SwitchOptions(clock=False, full_observable=True)) is optimal_plan(net)
    with pytest.raises(GvdnError) as excinfo:
        optimal_plan(net, options={"step_cost": -0.2})
    _one_line(excinfo, "SwitchOptions")


def test_the_plan_policy_plays_the_game_it_was_solved_for():
    options = SwitchOptions(step_cost=0.5, max_steps=20)
    policy = PlanPolicy.optimal(RelationalNetwork.preset("fig2b"), options=options)
    assert policy.env_kwargs == options.to_dict()
    grid = play_grid(policy)
    assert grid.n_steps == 20 and set(grid.arrival_step.values()) == {20}  # lingering pays: both arrive last


@pytest.mark.parametrize(("options", "fragment"), [
    ({"max_steps": 0}, "max_steps"), ({"max_steps": 2.5}, "max_steps"), ({"max_steps": True}, "max_steps"),
    ({"max_steps": 10_001}, "max_steps"), ({"step_cost": math.nan}, "step_cost"), ({"step_cost": "-0.1"}, "step_cost"),
    ({"clock": "yes"}, "clock"), ({"full_observable": 1}, "full_observable"),
])
def test_bad_options_are_one_error_line_wherever_they_are_given(options, fragment):
    for build in (lambda: SwitchOptions(**options), lambda: Switch(**options),
                  lambda: gym.make("gvdn/Switch2-v0", **options), lambda: TrainConfig(**options)):
        with pytest.raises(GvdnError) as excinfo:
            build()
        _one_line(excinfo, fragment)


def test_options_round_trip_through_dicts_envs_and_the_config():
    options = SwitchOptions(clock=False, full_observable=True, step_cost=-0.2, max_steps=20)
    assert SwitchOptions.from_dict(options.to_dict()) == options
    assert SwitchOptions.from_dict(json.loads(json.dumps(options.to_dict()))) == options
    assert SwitchOptions(max_steps=50.0).max_steps == 50 and type(SwitchOptions(step_cost=-1).step_cost) is float
    assert Switch(n_agents=3, **options.to_dict()).options == options
    assert gym.make("gvdn/Switch4-v0", **options.to_dict()).unwrapped.options == options
    assert TrainConfig(clock=False, step_cost=-0.2, max_steps=20).options == options  # the config observes all
    for bad, fragment in (({**options.to_dict(), "speed": 3}, "speed"), ({"clock": True}, "max_steps"),
                          ([1, 2], "list")):
        with pytest.raises(GvdnError) as excinfo:
            SwitchOptions.from_dict(bad)
        _one_line(excinfo, "exactly", fragment)


def test_a_policy_file_keeps_its_game(tmp_path):
    network = RelationalNetwork.preset("fig2a")
    rng = np.random.default_rng(0)
    shapes = {"w1": (2, 3, 4), "b1": (2, 1, 4), "w2": (2, 4, 4), "b2": (2, 1, 4), "w3": (2, 4, 5), "b3": (2, 1, 5)}
    params = {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()}
    options = SwitchOptions(step_cost=-0.2, max_steps=20)
    save_policy(tmp_path / "p.npz", GridPolicy(params=params, network=network, options=options))
    loaded = load_policy(tmp_path / "p.npz")
    assert loaded.options == options and loaded.env_kwargs == options.to_dict()
    arrays, meta = load_npz(tmp_path / "p.npz", kind="policy")
    save_npz(tmp_path / "bad.npz", arrays, {**meta, "env": {**meta["env"], "step_cost": None}}, kind="policy")
    with pytest.raises(GvdnError) as excinfo:
        load_policy(tmp_path / "bad.npz")
    _one_line(excinfo, "bad.npz", "bad env options", "step_cost")


@pytest.mark.parametrize("preset", list(PRESETS))
def test_shipped_policies_load_with_the_game_they_were_trained_in(preset):
    path = shipped_policy_path(preset)
    if path is None:
        pytest.skip(f"no shipped policy for {preset}")
    _, meta = load_npz(path, kind="policy")
    policy = load_policy(preset)
    assert policy.options == SwitchOptions.from_dict(meta["env"]) == TrainConfig.from_dict(meta["config"]).options
    assert policy.options == SwitchOptions(full_observable=True)  # every shipped policy: the paper's game


def test_a_reproduction_column_is_compared_with_the_optimum_of_its_own_game(tmp_path):
    """``reproduce-paper --step-cost -0.2 --max-steps 20``: the optimum and the gap are that game's."""
    flags = ["--episodes", "20", "--test-every", "10", "--buffer-size", "500", "--step-cost", "-0.2",
             "--max-steps", "20"]
    assert train_grid(["--graph", "fig2b", "--seeds", "1", "--out", str(tmp_path / "agents-2"), "--quiet",
                       *flags]) == 0
    config = TrainConfig(episodes=20, test_every=10, buffer_size=500, step_cost=-0.2, max_steps=20)
    column = next(c for c in COLUMNS if c.preset == "fig2b")
    score = score_column(tmp_path, column, config)
    net = RelationalNetwork.preset("fig2b")
    plan = optimal_plan(net, gamma=config.gamma, options=config.options)
    assert plan.value != pytest.approx(optimal_plan(net).value)
    assert score["optimum"] == {"order": list(plan.order), "rewards": list(plan.rewards), "value": plan.value}
    team_return = score["per_seed"][0]["team_return"]
    assert score["optimality_gap_mean"] == pytest.approx(plan.value - team_return, abs=1e-4)
    with pytest.raises(GvdnError) as excinfo:  # the default game is not what these runs trained in
        score_column(tmp_path, column, TrainConfig(episodes=20, test_every=10, buffer_size=500))
    _one_line(excinfo, "another game")
