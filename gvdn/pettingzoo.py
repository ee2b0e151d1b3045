"""Switch as a PettingZoo ``ParallelEnv``: one dict entry per agent, named by colour.

``parallel_env(n_agents=4, render_mode=None, **switch_options)`` wraps ``gvdn.Switch``
(the same rules, step for step): agents ``"red"``, ``"blue"``, ``"green"``, ``"yellow"``
(the first ``n_agents``), each with ``Discrete(5)`` actions (0 DOWN, 1 LEFT, 2 UP,
3 RIGHT, 4 NOOP) and a ``Box(0, 1, (obs_dim,), float32)`` observation, that agent's row of
``Switch``'s observation. An agent leaves ``agents`` on the step it reaches its goal
(terminated) or the step limit is hit (truncated); that step's dicts still carry it.
``state()`` is the joint (full-observable) observation, for centralised training.

PettingZoo is an optional dependency (``pip install gvdn[pettingzoo]``): this module
imports without it, and ``parallel_env`` then raises a one-line ``GvdnError``.
``import gvdn`` never imports PettingZoo.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from gvdn.errors import GvdnError
from gvdn.switch import N_ACTIONS, NOOP, Switch, cell_index, obs_dim, observation

try:  # absolute import: this is the PettingZoo package, not this module
    from pettingzoo import ParallelEnv as _ParallelEnv

    _IMPORT_ERROR: str | None = None
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    _ParallelEnv = object  # type: ignore[assignment,misc]
    _IMPORT_ERROR = str(exc)

__all__ = ["SwitchParallelEnv", "env", "parallel_env"]


def _require_pettingzoo() -> None:
    if _IMPORT_ERROR is not None:
        raise GvdnError(f"the PettingZoo Switch needs PettingZoo: pip install gvdn[pettingzoo] ({_IMPORT_ERROR})")


def _action(agent: str, action: Any) -> int:
    """One agent's action as a Python int: a Python or numpy integer of any dtype (or a 0-d integer array)
    in 0..4; anything else (a float, a bool, an array of several) is one ``GvdnError`` naming the agent."""
    if isinstance(action, np.ndarray) and action.ndim == 0:
        action = action[()]
    if (type(action) is int or isinstance(action, np.integer)) and 0 <= action < N_ACTIONS:
        return int(action)
    raise GvdnError(f"the action for {agent} must be one integer in 0..{N_ACTIONS - 1}, got {action!r:.60}")


class SwitchParallelEnv(_ParallelEnv):  # type: ignore[misc,valid-type]
    """``gvdn.Switch`` behind PettingZoo's parallel API (see the module docstring).

    ``step(actions)`` needs an action for every agent in ``agents``: one integer in 0..4 (a Python
    int or a numpy integer of any dtype), else ``GvdnError``; actions for agents that have already
    left are ignored (Switch ignores a done agent's action), and unknown names raise ``KeyError``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"], "name": "gvdn_switch_v0",
                                          "is_parallelizable": True}

    def __init__(self, n_agents: int = 4, render_mode: str | None = None, **switch_options: Any) -> None:
        _require_pettingzoo()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise GvdnError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        try:
            self._switch = Switch(n_agents=n_agents, render_mode=render_mode, **switch_options)
        except TypeError as exc:  # an unknown option
            raise GvdnError(f"bad Switch option: {exc}") from None
        self.render_mode = render_mode
        self.n_agents = n_agents
        self.possible_agents: list[str] = list(self._switch.agent_names)
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        per_agent = self._switch.observation_space.shape[1]
        # One object per agent, so action-space seeding sticks (the API test checks identity).
        self.observation_spaces = {a: gym.spaces.Box(0.0, 1.0, shape=(per_agent,), dtype=np.float32)
                                   for a in self.possible_agents}
        self.action_spaces = {a: gym.spaces.Discrete(N_ACTIONS) for a in self.possible_agents}
        state_dim = obs_dim(clock=self._switch.clock, full_observable=True, n_agents=n_agents)
        self.state_space = gym.spaces.Box(0.0, 1.0, shape=(state_dim,), dtype=np.float32)
        self._started = False

    @property
    def switch(self) -> Switch:
        """The wrapped single-env ``Switch``."""
        return self._switch

    @property
    def max_steps(self) -> int:
        return self._switch.max_steps

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; returns ``(observations, infos)``, one entry per agent.

        The game is deterministic: ``seed`` only seeds the wrapped env's ``np_random``.
        """
        obs, info = self._switch.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._started = True
        return self._obs_dict(obs, self.agents), self._info_dict(info, self.agents)

    def step(self, actions: dict[str, Any]):
        """One joint step; returns observations, rewards, terminations, truncations, infos.

        The dicts have an entry for every agent that was live before the step, including
        those that finish on it; those then leave ``agents``.
        """
        if not self.agents:
            raise RuntimeError("no agents are left: the episode is over; call reset()")
        unknown = set(actions) - set(self.possible_agents)
        if unknown:
            raise KeyError(f"unknown agents {sorted(unknown)}; the agents are {self.possible_agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"no action for live agents {missing}")
        joint = [NOOP] * self.n_agents
        for agent in self.agents:
            joint[self._index[agent]] = _action(agent, actions[agent])
        obs, rewards, terminated, truncated, info = self._switch.step(joint)
        live = self.agents
        ids = [self._index[a] for a in live]
        result = (
            self._obs_dict(obs, live),
            {a: float(rewards[i]) for a, i in zip(live, ids, strict=True)},
            {a: bool(terminated[i]) for a, i in zip(live, ids, strict=True)},
            {a: bool(truncated[i]) for a, i in zip(live, ids, strict=True)},
            self._info_dict(info, live),
        )
        self.agents = [a for a, i in zip(live, ids, strict=True) if not (terminated[i] or truncated[i])]
        return result

    def state(self) -> np.ndarray:
        """The joint observation (every agent's position and the clock), flat float32."""
        sw = self._switch
        if not self._started:
            raise RuntimeError("call reset() before state()")
        cells = np.array([cell_index(r, c) for r, c in sw.positions])
        joint = observation(cells, np.array(sw.step_count), clock=sw.clock, full_observable=True,
                            max_steps=sw.max_steps)
        return joint[0].copy()

    def render(self) -> str | None:
        """The grid as text when ``render_mode="ansi"``; None (with a warning) otherwise."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the env with render_mode='ansi'")
            return None
        return self._switch.render()

    def close(self) -> None:
        self._switch.close()

    def _obs_dict(self, obs: np.ndarray, agents: list[str]) -> dict[str, np.ndarray]:
        return {a: obs[self._index[a]].copy() for a in agents}

    def _info_dict(self, info: dict[str, Any], agents: list[str]) -> dict[str, dict[str, Any]]:
        out = {}
        for a in agents:
            i = self._index[a]
            out[a] = {"position": info["positions"][i], "step": info["step"], "done": info["done"][i]}
        return out


def parallel_env(n_agents: int = 4, render_mode: str | None = None, **switch_options: Any) -> SwitchParallelEnv:
    """A PettingZoo ``ParallelEnv`` over Switch with ``n_agents`` (2-4) agents.

    ``switch_options`` go to ``gvdn.Switch``: ``clock``, ``full_observable``, ``step_cost``,
    ``max_steps``.
    """
    _require_pettingzoo()
    return SwitchParallelEnv(n_agents=n_agents, render_mode=render_mode, **switch_options)


def env(n_agents: int = 4, render_mode: str | None = None, **switch_options: Any):
    """The same game behind PettingZoo's AEC (turn-by-turn) API, via ``parallel_to_aec``."""
    _require_pettingzoo()
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(n_agents=n_agents, render_mode=render_mode, **switch_options))
