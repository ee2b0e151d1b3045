"""Playing agents greedily and scoring what they did: rewards, crossing order, discounted team return."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gvdn.relational import RelationalNetwork
from gvdn.switch import SwitchOptions, VecSwitch
from gvdn_lab.crossing import crossing_order


@dataclass(frozen=True)
class Rollout:
    """One episode in each of E games."""

    step_rewards: np.ndarray
    """(T, E, N) each agent's reward at each step (0 once a game is over)."""
    cells: np.ndarray
    """(T+1, E, N) each agent's cell index (row * 7 + col) before the first step and after each."""
    steps: np.ndarray
    """(E,) steps each game lasted."""

    @property
    def totals(self) -> np.ndarray:
        """(E, N) undiscounted episode reward of each agent."""
        return self.step_rewards.sum(axis=0)

    def order(self, game: int) -> tuple[str, ...]:
        """Colour names in bridge-crossing order in game ``game``."""
        return crossing_order(self.cells[:, game], self.cells.shape[2])

    def team_return(self, network: RelationalNetwork, *, gamma: float) -> np.ndarray:
        """(E,) ``sum_t gamma^t r_team``, the quantity G-VDN maximizes (and the planner's value)."""
        discount = gamma ** np.arange(self.step_rewards.shape[0])
        return np.einsum("t,ten,n->e", discount, self.step_rewards, network.team_weights)


def greedy_rollout(act: Callable[[np.ndarray], np.ndarray], *, n_envs: int, n_agents: int,
                   options: SwitchOptions) -> Rollout:
    """Play one episode in each of ``n_envs`` games with ``act`` (obs (E, N, d) -> actions (E, N))."""
    env = VecSwitch(n_envs, n_agents=n_agents, **options.to_dict())
    obs = env.reset()
    rewards, cells = [], [env.cells.copy()]
    while not env.finished.all():
        obs, r, _, _ = env.step(act(obs))
        rewards.append(r)
        cells.append(env.cells.copy())
    step_rewards = np.stack(rewards) if rewards else np.zeros((0, n_envs, n_agents))
    return Rollout(step_rewards=step_rewards, cells=np.stack(cells), steps=env.steps.copy())
