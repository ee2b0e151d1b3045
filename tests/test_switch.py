"""The Switch rules, one test per rule, and parity with the plain port of ma-gym."""

import gymnasium as gym
import numpy as np
import pytest
from magym_reference import ReferenceSwitch

from gvdn import Switch, VecSwitch
from gvdn.switch import COLS, ROWS, is_open

D, L, U, R, N = 0, 1, 2, 3, 4
RED_CROSSES = [D, R, R, R, R, R, U]  # (0,1) -> (0,6) in 7 steps
BLUE_CROSSES = [D, L, L, L, L, L, U]  # (0,5) -> (0,0) in 7 steps


def play(env: Switch, joint_actions):
    out = []
    for actions in joint_actions:
        out.append(env.step(actions))
    return out


def test_grid_layout():
    opened = {(r, c) for r in range(ROWS) for c in range(COLS) if is_open(r, c)}
    expected = {(1, c) for c in range(7)} | {(r, c) for r in (0, 2) for c in (0, 1, 5, 6)}
    assert opened == expected
    assert not is_open(-1, 0) and not is_open(0, 7)


def test_reset_positions_and_observation():
    env = Switch(n_agents=4)
    obs, info = env.reset(seed=3)
    assert info["positions"] == [(0, 1), (0, 5), (2, 1), (2, 5)]
    assert obs.shape == (4, 3) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[:, :2], np.float32([[0, 0.17], [0, 0.83], [1, 0.17], [1, 0.83]]))
    assert (obs[:, 2] == 0).all()
    assert Switch(n_agents=2).reset()[0].shape == (2, 3)


def test_clock_and_full_observable_options():
    env = Switch(n_agents=3, clock=False)
    assert env.reset()[0].shape == (3, 2)
    env = Switch(n_agents=2, full_observable=True)
    obs, _ = env.reset()
    assert obs.shape == (2, 6)
    np.testing.assert_array_equal(obs[0], obs[1])
    obs, *_ = env.step([D, N])
    np.testing.assert_array_equal(obs[0], np.float32([0.5, 0.17, 0.02, 0, 0.83, 0.02]))


def test_move_into_wall_or_off_grid_fails():
    env = Switch(n_agents=2)
    env.reset()
    env.step([R, U])  # red (0,1) -> (0,2) is a wall; blue (0,5) -> off the grid
    assert env.positions == [(0, 1), (0, 5)]
    env.step([L, R])
    assert env.positions == [(0, 0), (0, 6)]


def _face_to_face(env):
    """Red at (1,3), blue at (1,4): adjacent on the bridge."""
    env.reset()
    play(env, [[D, D], [R, L], [R, N]])
    assert env.positions == [(1, 3), (1, 4)]


def test_higher_index_can_follow_lower_index_into_vacated_cell():
    env = Switch(n_agents=2)
    _face_to_face(env)
    env.step([L, L])  # red leaves (1,3) first, blue enters it in the same step
    assert env.positions == [(1, 2), (1, 3)]


def test_lower_index_cannot_enter_cell_higher_index_is_leaving():
    env = Switch(n_agents=2)
    _face_to_face(env)
    env.step([R, R])  # red moves first: (1,4) still holds blue, so red stays
    assert env.positions == [(1, 3), (1, 5)]


def test_agents_never_swap():
    env = Switch(n_agents=2)
    _face_to_face(env)
    env.step([R, L])
    assert env.positions == [(1, 3), (1, 4)]


def test_lower_index_wins_a_contested_cell():
    env = Switch(n_agents=2)
    env.reset()
    play(env, [[D, D], [R, L], [N, L]])
    assert env.positions == [(1, 2), (1, 3)]
    env.reset()
    play(env, [[D, D], [R, L]])
    assert env.positions == [(1, 2), (1, 4)]
    env.step([R, L])  # both aim at (1,3)
    assert env.positions == [(1, 3), (1, 4)]


def test_rewards_step_cost_goal_bonus_then_zero():
    env = Switch(n_agents=2)
    env.reset()
    results = play(env, [[a, N] for a in RED_CROSSES])
    rewards = np.array([r for _, r, *_ in results])
    np.testing.assert_allclose(rewards[:6], -0.1)
    assert rewards[6, 0] == 5.0 and rewards[6, 1] == pytest.approx(-0.1)
    _, r, term, trunc, _ = env.step([D, N])
    assert r[0] == 0.0 and term[0] and not trunc[0]


def test_done_agent_stays_on_goal_and_blocks_others():
    env = Switch(n_agents=2)
    env.reset()
    play(env, [[a, N] for a in RED_CROSSES])
    assert env.positions[0] == (0, 6)
    env.step([L, R])  # red's action is ignored; blue cannot enter red's goal cell
    assert env.positions == [(0, 6), (0, 5)]
    assert env.agent_done.tolist() == [True, False]


def test_step_limit_truncates_after_normal_rewards():
    env = Switch(n_agents=2, max_steps=50)
    env.reset()
    for _ in range(49):
        _, r, term, trunc, _ = env.step([N, N])
        assert not trunc.any()
    _, r, term, trunc, _ = env.step([N, N])
    np.testing.assert_allclose(r, -0.1)
    assert trunc.all() and not term.any()
    with pytest.raises(RuntimeError):
        env.step([N, N])


def test_goal_on_last_step_is_terminated_not_truncated():
    env = Switch(n_agents=2, max_steps=7)
    env.reset()
    results = play(env, [[a, N] for a in RED_CROSSES])
    _, r, term, trunc, _ = results[-1]
    assert r[0] == 5.0 and term.tolist() == [True, False] and trunc.tolist() == [False, True]


def _episode_return(order: str) -> np.ndarray:
    env = Switch(n_agents=2)
    env.reset()
    total = np.zeros(2)
    if order == "blue":
        plan = [[N, a] for a in BLUE_CROSSES[:6]] + [[D, U]] + [[a, N] for a in RED_CROSSES[1:]]
    else:  # red first; blue follows into the cells red leaves
        plan = [[a, N] for a in RED_CROSSES[:5]] + [[R, D], [U, L]] + [[N, a] for a in BLUE_CROSSES[2:]]
    for actions in plan:
        _, r, term, _trunc, _ = env.step(actions)
        total += r
    assert term.all()
    return total


def test_paper_values_for_the_two_crossing_orders():
    red, blue = _episode_return("blue")
    assert (round(red, 2), round(blue, 2)) == (3.8, 4.4)
    red, blue = _episode_return("red")
    assert (round(red, 2), round(blue, 2)) == (4.4, 3.9)


def test_gymnasium_registration():
    for n in (2, 3, 4):
        env = gym.make(f"gvdn/Switch{n}-v0")
        obs, _ = env.reset(seed=0)
        assert obs.shape == (n, 3)
        env.close()


def test_render_text():
    env = Switch(n_agents=4)
    env.reset()
    assert env.render().splitlines() == ["bR###Br", ".......", "yG###Yg"]


def test_bad_options_and_actions_are_refused():
    with pytest.raises(ValueError, match="n_agents"):
        Switch(n_agents=5)
    for options, name in (({"n_agents": 2.0}, "n_agents"), ({"n_agents": "2"}, "n_agents"),
                          ({"max_steps": 2.5}, "max_steps"), ({"step_cost": float("nan")}, "step_cost")):
        with pytest.raises(ValueError, match=name):
            Switch(**options)
        with pytest.raises(ValueError, match=name):
            VecSwitch(3, **options)
    env = Switch(n_agents=2)
    with pytest.raises(RuntimeError):
        env.step([N, N])
    env.reset()
    with pytest.raises(ValueError):
        env.step([N, N, N])
    with pytest.raises(ValueError):
        env.step([N, 7])


@pytest.mark.parametrize("n_agents", [2, 3, 4])
@pytest.mark.parametrize("options", [{}, {"clock": False}, {"full_observable": True}, {"max_steps": 20}])
def test_switch_matches_reference_on_random_traces(n_agents, options):
    rng = np.random.default_rng(n_agents)
    ours, ref = Switch(n_agents=n_agents, **options), ReferenceSwitch(n_agents, **options)
    for _ in range(40):
        obs, _ = ours.reset()
        ref_obs = ref.reset()
        np.testing.assert_array_equal(obs, np.float32(ref_obs))
        done = False
        while not done:
            # Bias towards the bridge so agents meet and block each other often.
            actions = rng.choice(5, size=n_agents, p=[0.15, 0.3, 0.15, 0.3, 0.1]).tolist()
            obs, r, term, trunc, _ = ours.step(actions)
            ref_obs, ref_r, ref_done = ref.step(actions)
            np.testing.assert_array_equal(obs, np.float32(ref_obs))
            np.testing.assert_array_equal(r, np.array(ref_r, dtype=np.float64))
            np.testing.assert_array_equal(term | trunc, ref_done)
            assert ours.positions == [tuple(ref.pos[i]) for i in range(n_agents)]
            done = all(ref_done)


@pytest.mark.slow  # 4 s: the full tier runs it
@pytest.mark.parametrize("n_agents", [2, 4])
def test_vectorized_env_matches_reference_copies(n_agents):
    n_envs, rng = 64, np.random.default_rng(7)
    vec = VecSwitch(n_envs, n_agents=n_agents)
    refs = [ReferenceSwitch(n_agents) for _ in range(n_envs)]
    for _ in range(6):
        obs = vec.reset()
        np.testing.assert_array_equal(obs, np.float32([r.reset() for r in refs]))
        while not vec.finished.all():
            actions = rng.integers(0, 5, size=(n_envs, n_agents))
            live = ~vec.finished
            obs, rewards, _term, _trunc = vec.step(actions)
            for e in np.flatnonzero(live):
                ref_obs, ref_r, ref_done = refs[e].step(actions[e].tolist())
                np.testing.assert_array_equal(obs[e], np.float32(ref_obs))
                np.testing.assert_array_equal(rewards[e], ref_r)
                np.testing.assert_array_equal(vec.done[e], ref_done)
            assert (rewards[~live] == 0).all()


@pytest.mark.parametrize("bad", [[True, False], np.array([True, False]), np.array([[0, 4]]), [[0, 4]], ["UP", 0],
                                 "UP", None, [2**70, 0], np.array([2.0, 0.0]), [2.0, 0], [0, -1], 3, [0, 4, 4],
                                 np.uint8([0, 5])])
def test_step_refuses_anything_but_n_integer_actions(bad):
    from gvdn import GvdnError

    env = Switch(n_agents=2)
    env.reset()
    with pytest.raises(GvdnError, match=r"actions must be 2 integers in 0\.\.4"):
        env.step(bad)
    assert env.step_count == 0 and env.positions == [(0, 1), (0, 5)]
    for good in ([0, 4], (np.int64(0), 4), np.array([0, 4], dtype=np.int8), np.uint8([0, 4])):
        env.reset()
        env.step(good)


def test_vec_step_refuses_boolean_or_fractional_actions():
    from gvdn import GvdnError

    vec = VecSwitch(2, n_agents=2)
    for bad in (np.ones((2, 2), dtype=bool), np.full((2, 2), 2.7)):
        with pytest.raises(GvdnError, match=r"integers in 0\.\.4"):
            vec.step(bad)
