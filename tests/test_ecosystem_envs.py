"""Switch in the ecosystem: the PettingZoo parallel env and the single-agent Gymnasium team view."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gvdn import GvdnError, RelationalNetwork, Switch
from gvdn.team_env import SwitchTeam

D, L, U, R, N = 0, 1, 2, 3, 4
RED_CROSSES = [D, R, R, R, R, R, U]  # (0,1) -> (0,6) in 7 steps
BLUE_CROSSES = [D, L, L, L, L, L, U]  # (0,5) -> (0,0) in 7 steps


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def _assert_one_line_error(excinfo, *fragments: str) -> None:
    message = str(excinfo.value)
    assert "\n" not in message and message
    for fragment in fragments:
        assert fragment in message, message


# ---- PettingZoo ------------------------------------------------------------------------


@pytest.fixture
def pz():
    pytest.importorskip("pettingzoo")
    import gvdn.pettingzoo

    return gvdn.pettingzoo


@pytest.mark.parametrize("options", [{"n_agents": 2}, {"n_agents": 3, "clock": False},
                                     {"n_agents": 4}, {"n_agents": 4, "full_observable": True, "max_steps": 20}])
def test_pettingzoo_parallel_api(pz, options):
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test reports most problems as warnings
        parallel_api_test(pz.parallel_env(**options), num_cycles=1000)


@pytest.mark.parametrize("n_agents", [2, 4])
def test_pettingzoo_seed(pz, n_agents):
    from pettingzoo.test import parallel_seed_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: pz.parallel_env(n_agents=n_agents))


def test_pettingzoo_aec_api(pz):
    from pettingzoo.test import api_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Agents are named by colour, as the issue asks, not "player_0".
        warnings.filterwarnings("ignore", message="We recommend agents to be named")
        api_test(pz.env(n_agents=3), num_cycles=200)


def test_pettingzoo_metadata_and_spaces(pz):
    from pettingzoo import ParallelEnv

    env = pz.parallel_env(n_agents=3)
    assert isinstance(env, ParallelEnv)
    assert env.metadata == {"render_modes": ["ansi"], "name": "gvdn_switch_v0", "is_parallelizable": True}
    assert env.possible_agents == ["red", "blue", "green"]
    assert env.action_space("red") == gym.spaces.Discrete(5)
    assert env.observation_space("blue") == gym.spaces.Box(0.0, 1.0, (3,), np.float32)
    assert pz.parallel_env(n_agents=2, full_observable=True).observation_space("red").shape == (6,)
    assert env.state_space.shape == (9,)


@pytest.mark.parametrize("n_agents", [2, 3, 4])
def test_pettingzoo_random_rollout_matches_switch(pz, n_agents):
    env = pz.parallel_env(n_agents=n_agents, max_steps=60)
    ref = Switch(n_agents=n_agents, max_steps=60)
    rng = np.random.default_rng(n_agents)
    for episode in range(3):
        obs, infos = env.reset(seed=episode)
        ref_obs, ref_info = ref.reset(seed=episode)
        names = env.possible_agents
        for i, a in enumerate(names):
            np.testing.assert_array_equal(obs[a], ref_obs[i])
            assert infos[a]["position"] == ref_info["positions"][i]
        while env.agents:
            joint = rng.integers(0, 5, size=n_agents)
            before = list(env.agents)
            obs, rewards, terms, truncs, infos = env.step({a: int(joint[names.index(a)]) for a in before})
            ref_obs, ref_rewards, ref_terms, ref_truncs, ref_info = ref.step(joint)
            assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos) == set(before)
            for a in before:
                i = names.index(a)
                np.testing.assert_array_equal(obs[a], ref_obs[i])
                assert rewards[a] == ref_rewards[i]
                assert terms[a] == ref_terms[i] and truncs[a] == ref_truncs[i]
                assert infos[a]["position"] == ref_info["positions"][i]
            assert env.agents == [a for a in before if not (terms[a] or truncs[a])]
            np.testing.assert_array_equal(env.state(), ref_obs.reshape(-1))  # the joint observation
        assert ref.agent_done.all()


def test_pettingzoo_agents_leave_on_goal_and_time_limit(pz):
    env = pz.parallel_env(n_agents=2, max_steps=10)
    env.reset()
    for step, action in enumerate(RED_CROSSES, start=1):
        _, rewards, terms, truncs, _ = env.step({"red": action, "blue": N})
        assert not any(truncs.values())
        if step < len(RED_CROSSES):
            assert env.agents == ["red", "blue"] and rewards == {"red": -0.1, "blue": -0.1}
    assert terms == {"red": True, "blue": False} and rewards["red"] == 5.0
    assert env.agents == ["blue"]
    with pytest.raises(KeyError, match="no action"):
        env.step({"red": N})
    for _ in range(2):
        _, rewards, terms, truncs, _ = env.step({"blue": N, "red": N})  # a finished agent's action is ignored
        assert set(rewards) == {"blue"} and env.agents == ["blue"]
    _, rewards, terms, truncs, _ = env.step({"blue": N})  # step 10: the time is up
    assert truncs == {"blue": True} and terms == {"blue": False} and env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset()
    with pytest.raises(KeyError, match="unknown agents"):
        env.step({"red": N, "blue": N, "green": N})


def test_pettingzoo_takes_any_integer_dtype_and_refuses_other_actions_in_one_line(pz):
    env, ref = pz.parallel_env(n_agents=2), Switch(n_agents=2)
    env.reset()
    ref.reset()
    mixes = [(np.int8(3), np.uint64(4)), (np.uint8(3), 4), (np.array(3, dtype=np.int16), np.int64(4)),
             (3, np.uint32(4))]
    for red, blue in mixes:  # every dtype mix moves as plain ints do
        _, rewards, _, _, infos = env.step({"red": red, "blue": blue})
        _, ref_rewards, _, _, ref_info = ref.step([int(red), int(blue)])
        assert [rewards["red"], rewards["blue"]] == list(ref_rewards)
        assert [infos["red"]["position"], infos["blue"]["position"]] == list(ref_info["positions"])
    for bad in (np.array([1, 2]), [1], 1.0, np.float32(1), True, np.bool_(True), 5, -1, "1", None):
        with pytest.raises(GvdnError) as excinfo:
            env.step({"red": bad, "blue": 4})
        message = str(excinfo.value)
        assert "\n" not in message and message.startswith("the action for red must be one integer in 0..4")


def test_pettingzoo_render(pz):
    env = pz.parallel_env(n_agents=2, render_mode="ansi")
    env.reset()
    ref = Switch(n_agents=2)
    ref.reset()
    assert env.render() == ref.render() and env.render().splitlines()[0] == "bR###Br"
    quiet = pz.parallel_env(n_agents=2)
    quiet.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert quiet.render() is None


def test_pettingzoo_bad_options(pz):
    with pytest.raises(GvdnError) as excinfo:
        pz.parallel_env(n_agents=5)
    _assert_one_line_error(excinfo, "n_agents")
    with pytest.raises(GvdnError) as excinfo:
        pz.parallel_env(render_mode="human")
    _assert_one_line_error(excinfo, "render_mode")
    with pytest.raises(GvdnError) as excinfo:
        pz.parallel_env(colour=True)
    _assert_one_line_error(excinfo, "colour")


def test_pettingzoo_is_optional():
    """``import gvdn`` does not import PettingZoo; without it, parallel_env says how to install it."""
    check = _run("import sys, gvdn, gvdn.team_env; assert 'pettingzoo' not in sys.modules, 'imported'")
    assert check.returncode == 0, check.stderr
    without = _run(
        "import sys; sys.modules['pettingzoo'] = None\n"
        "import gvdn.pettingzoo\n"
        "try:\n"
        "    gvdn.pettingzoo.parallel_env(2)\n"
        "except gvdn.GvdnError as exc:\n"
        "    print(exc)\n"
    )
    assert without.returncode == 0, without.stderr
    lines = without.stdout.splitlines()
    assert len(lines) == 1 and "pip install gvdn[pettingzoo]" in lines[0]


# ---- the Gymnasium team view ----------------------------------------------------------


@pytest.mark.parametrize("n_agents", [2, 3, 4])
def test_team_env_checker(n_agents):
    env = gym.make(f"gvdn/SwitchTeam{n_agents}-v0")
    assert isinstance(env.unwrapped, SwitchTeam)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    assert env.action_space == gym.spaces.MultiDiscrete([5] * n_agents)
    assert env.observation_space == gym.spaces.Box(0.0, 1.0, (3 * n_agents,), np.float32)


def test_team_env_registration_keeps_the_checker():
    for n in (2, 3, 4):
        spec = gym.spec(f"gvdn/SwitchTeam{n}-v0")
        assert not spec.disable_env_checker and spec.kwargs == {"n_agents": n}
    env = gym.make("gvdn/SwitchTeam4-v0", network="fig2i", max_steps=30)
    assert env.unwrapped.network == RelationalNetwork.preset("fig2i") and env.unwrapped.max_steps == 30


def test_team_env_random_rollout_with_episode_statistics():
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("gvdn/SwitchTeam3-v0", network="fig2e"))
    env.action_space.seed(0)
    for episode in range(3):
        obs, info = env.reset(seed=episode)
        total, length, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
            assert obs in env.observation_space
            total += reward
            length += 1
            done = terminated or truncated
        assert info["episode"]["l"] == length <= 50
        assert info["episode"]["r"] == pytest.approx(total)


@pytest.mark.parametrize(("n_agents", "network"), [(4, "fig2i"), (3, None), (2, "R->R, R->B:0.5, B->B"),
                                                   (2, RelationalNetwork.preset("fig2c"))])
def test_team_reward_is_the_relational_sum(n_agents, network):
    net = RelationalNetwork.vdn(n_agents) if network is None else RelationalNetwork.parse(network)
    c = net.team_weights
    env = SwitchTeam(n_agents, network=network, max_steps=80)
    ref = Switch(n_agents=n_agents, full_observable=True, max_steps=80)
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=1)
    ref_obs, ref_info = ref.reset(seed=1)
    np.testing.assert_array_equal(obs, ref_obs[0])
    assert info["positions"] == ref_info["positions"]
    done = False
    while not done:
        action = rng.integers(0, 5, size=n_agents)
        obs, reward, terminated, truncated, info = env.step(action)
        ref_obs, ref_rewards, ref_terms, ref_truncs, ref_info = ref.step(action)
        np.testing.assert_array_equal(obs, ref_obs[0])
        assert reward == pytest.approx(float(np.sum(c * ref_rewards)))
        np.testing.assert_array_equal(info["rewards"], ref_rewards)
        np.testing.assert_array_equal(info["terminated"], ref_terms)
        np.testing.assert_array_equal(info["truncated"], ref_truncs)
        assert info["positions"] == ref_info["positions"]
        assert terminated == bool(ref_terms.all()) and truncated == bool(ref_truncs.any())
        done = terminated or truncated
    assert ref.agent_done.all()


def test_team_env_terminates_when_all_cross_and_truncates_at_the_limit():
    env = SwitchTeam(2)  # VDN: c = (1, 1)
    env.reset()
    plan = [(a, N) for a in RED_CROSSES] + [(N, b) for b in BLUE_CROSSES]
    rewards = []
    for step, action in enumerate(plan, start=1):
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        assert not truncated and terminated == (step == len(plan))
    assert rewards[6] == pytest.approx(5.0 - 0.1) and rewards[-1] == 5.0
    assert info["positions"] == [(0, 6), (0, 0)]

    env = SwitchTeam(2, network="fig2b", max_steps=7)
    env.reset()
    for action in RED_CROSSES:
        _, reward, terminated, truncated, info = env.step((action, N))
    assert truncated and not terminated  # red made it on the last step, blue did not
    assert reward == pytest.approx(1 * 5.0 + 2 * -0.1)  # fig2b: c = (1, 2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step((N, N))


def test_team_env_render():
    env = gym.make("gvdn/SwitchTeam2-v0", render_mode="ansi")
    env.reset()
    assert env.render().splitlines() == ["bR###Br", ".......", "..###.."]


@pytest.mark.parametrize(("kwargs", "fragment"), [
    ({"n_agents": 5}, "n_agents"),
    ({"n_agents": "4"}, "n_agents"),
    ({"n_agents": 2, "network": "fig2i"}, "expected 2"),
    ({"n_agents": 4, "network": "no-such-network"}, "neither a preset"),
    ({"n_agents": 3, "network": RelationalNetwork.preset("fig2a")}, "expected 3"),
    ({"n_agents": 2, "network": [[1, 0], [0, 1]]}, "network must be"),
    ({"n_agents": 2, "network": "R->B:2"}, "[0, 1]"),
    ({"n_agents": 2, "full_observable": False}, "full_observable"),
    ({"n_agents": 2, "render_mode": "human"}, "render_mode"),
    ({"n_agents": 2, "max_steps": 0}, "max_steps"),
    ({"n_agents": 2, "colour": 1}, "colour"),
])
def test_team_env_bad_options_give_one_line_errors(kwargs, fragment):
    with pytest.raises(GvdnError) as excinfo:
        SwitchTeam(**kwargs)
    _assert_one_line_error(excinfo, fragment)


def test_team_env_bad_options_through_gym_make():
    with pytest.raises(GvdnError) as excinfo:
        gym.make("gvdn/SwitchTeam2-v0", network="fig2h")
    _assert_one_line_error(excinfo, "expected 2")


def test_gym_make_without_importing_gvdn():
    """Gymnasium (this version) has no entry-point plugin loading; the "module:id" form imports gvdn itself."""
    plain = _run("import gymnasium as gym\ngym.make('gvdn/SwitchTeam4-v0')")
    assert plain.returncode != 0 and "NamespaceNotFound" in plain.stderr
    qualified = _run(
        "import sys, gymnasium as gym\n"
        "env = gym.make('gvdn:gvdn/SwitchTeam4-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape, 'pettingzoo' in sys.modules)"
    )
    assert qualified.returncode == 0, qualified.stderr
    assert qualified.stdout.split() == ["SwitchTeam", "(12,)", "False"]

