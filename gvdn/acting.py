"""Acting: epsilon-greedy agents play one training episode of every run into its replay memory.

Each run draws its exploration from its own ``explore`` stream, a whole episode's worth at once
(whether to explore and the random action, per step and agent), so the draws depend only on the
run's seed, the episode's index and its epsilon, never on how long the other runs' episodes last.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from gvdn.buffer import ReplayBuffer
from gvdn.switch import N_ACTIONS, VecSwitch


def exploration_draws(rngs: Sequence[np.random.Generator], *, epsilon: float, max_steps: int, n_agents: int,
                      joint: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per run, step and agent: whether to explore and the random action, (R, T, N) each.

    ``joint`` draws one explore-or-not per step for the whole team (every agent explores together).
    """
    shape = (max_steps, 1 if joint else n_agents)
    explore, actions = [], []
    for rng in rngs:
        explore.append(np.broadcast_to(rng.random(shape) < epsilon, (max_steps, n_agents)))
        actions.append(rng.integers(0, N_ACTIONS, size=(max_steps, n_agents)))
    return np.stack(explore), np.stack(actions)


def play_episode(env: VecSwitch, buffer: ReplayBuffer, greedy: Callable[[np.ndarray], np.ndarray], *,
                 explore: np.ndarray, random_actions: np.ndarray) -> np.ndarray:
    """Play one episode in each of the env's R games, storing every live game's transitions.

    ``greedy`` maps observations (R, N, d) to actions (R, N); ``explore`` and ``random_actions``
    (R, T, N) come from ``exploration_draws``. Returns each agent's episode reward (R, N);
    ``env.steps`` then holds each game's length.
    """
    runs = np.arange(env.n_envs)
    obs = env.reset()
    total = np.zeros((env.n_envs, env.n_agents))
    t = 0
    while not env.finished.all():
        live = runs[~env.finished]
        actions = np.where(explore[:, t], random_actions[:, t], greedy(obs))
        cells, steps = env.cells.copy(), env.steps.copy()
        obs, rewards, _, _ = env.step(actions)
        total += rewards
        buffer.add(live, cells=cells[live], steps=steps[live], actions=actions[live], rewards=rewards[live],
                   next_cells=env.cells[live], next_steps=env.steps[live], terminal=env.finished[live])
        t += 1
    return total
