"""Switch as one single-agent Gymnasium env over the joint problem, with the G-VDN team reward.

``SwitchTeam(n_agents, network=None, **switch_options)`` wraps ``gvdn.Switch``:

- ``action_space = MultiDiscrete([5] * n_agents)``: one action per agent, in agent order;
- observation: the full-observable joint observation, flat ``Box(0, 1, (n_agents * d,), float32)``
  (each agent's ``[row/2, col/6]`` plus ``step/max_steps`` when ``clock``, agent after agent;
  the row every agent sees in ``Switch(full_observable=True)``);
- reward: the scalar G-VDN team reward ``sum_j c_j r_j`` with ``c_j = network.team_weights``
  (``network`` a ``RelationalNetwork``, a preset / edge string / network file, or None for
  plain VDN, ``c_j = 1``);
- ``terminated``: every agent is on its goal; ``truncated``: the step limit ended the episode
  first (so never both);
- ``info``: ``rewards`` (per-agent, (n,)), ``positions``, ``terminated`` / ``truncated``
  (per-agent), ``done``, ``step``.

Registered as ``gvdn/SwitchTeam{2,3,4}-v0`` (``import gvdn`` first, or
``gym.make("gvdn:gvdn/SwitchTeam4-v0")``), with Gymnasium's env checker on.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from gvdn.errors import GvdnError
from gvdn.relational import RelationalNetwork
from gvdn.switch import N_ACTIONS, Switch

__all__ = ["SwitchTeam", "team_network"]


def team_network(network: RelationalNetwork | str | None, n_agents: int) -> RelationalNetwork:
    """The relational network ``network`` means for ``n_agents`` agents (None: VDN)."""
    if network is None:
        return RelationalNetwork.vdn(n_agents)
    if not isinstance(network, RelationalNetwork | str):
        raise GvdnError(f"network must be a RelationalNetwork, a preset name (fig2a..fig2i), edges like 'R->B' "
                        f"or a network file, got {type(network).__name__}")
    return RelationalNetwork.parse(network, n_agents=n_agents)


class SwitchTeam(gym.Env):
    """The joint Switch problem as one agent (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, n_agents: int = 4, network: RelationalNetwork | str | None = None,
                 render_mode: str | None = None, **switch_options: Any) -> None:
        if "full_observable" in switch_options:
            raise GvdnError("SwitchTeam always observes every agent; drop the full_observable option")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise GvdnError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        try:
            self._switch = Switch(n_agents=n_agents, full_observable=True, render_mode=render_mode, **switch_options)
        except TypeError as exc:  # an unknown option
            raise GvdnError(f"bad Switch option: {exc}") from None
        self.network = team_network(network, n_agents)
        self.team_weights = self.network.team_weights.copy()
        self.n_agents = n_agents
        self.render_mode = render_mode
        dim = self._switch.observation_space.shape[1]
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(dim,), dtype=np.float32)
        self.action_space = gym.spaces.MultiDiscrete([N_ACTIONS] * n_agents)

    @property
    def switch(self) -> Switch:
        """The wrapped multi-agent ``Switch``."""
        return self._switch

    @property
    def max_steps(self) -> int:
        return self._switch.max_steps

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode. The game is deterministic; ``seed`` only seeds ``np_random``."""
        super().reset(seed=seed)
        obs, info = self._switch.reset(seed=seed, options=options)
        return obs[0].copy(), self._info(info, np.zeros(self.n_agents), None, None)

    def step(self, action):
        """One joint action (n_agents ints); returns obs, team reward, terminated, truncated, info."""
        obs, rewards, terminated, truncated, info = self._switch.step(action)
        team = float(rewards @ self.team_weights)
        return (obs[0].copy(), team, bool(terminated.all()), bool(truncated.any()),
                self._info(info, rewards, terminated, truncated))

    def _info(self, info: dict[str, Any], rewards: np.ndarray, terminated: np.ndarray | None,
              truncated: np.ndarray | None) -> dict[str, Any]:
        zeros = np.zeros(self.n_agents, dtype=bool)
        return {
            "rewards": np.array(rewards, dtype=np.float64),
            "positions": list(info["positions"]),
            "terminated": zeros.copy() if terminated is None else np.array(terminated, dtype=bool),
            "truncated": zeros.copy() if truncated is None else np.array(truncated, dtype=bool),
            "done": list(info["done"]),
            "step": info["step"],
        }

    def render(self) -> str | None:
        """The grid as text when ``render_mode="ansi"``; None otherwise."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the env with render_mode='ansi'")
            return None
        return self._switch.render()
