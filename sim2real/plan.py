"""The grid's plan: a policy played in ``Switch`` (``play_grid``), and an open-loop policy that replays a
joint plan, e.g. the exact planner's optimum (``PlanPolicy``).

``PlanPolicy`` is not a trained policy: ``rollout-physics`` never uses it. The tests and the benchmark
use it to drive every preset network along its centrally optimal plan (``gvdn.optimal_plan``), so
the physics can be checked against a known grid trajectory whether or not trained policies exist.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from gvdn.errors import GvdnError
from gvdn.planner import optimal_plan
from gvdn.relational import RelationalNetwork
from gvdn.switch import AGENT_NAMES, DEFAULT_OPTIONS, NOOP, Switch, SwitchOptions


@dataclass(frozen=True)
class PlanPolicy:
    """Replays ``actions`` (T, n): step k's joint action, read off the observation's clock; NOOPs after T."""

    network: RelationalNetwork
    actions: np.ndarray
    options: SwitchOptions = DEFAULT_OPTIONS
    """The game the plan was solved for (the clock tells ``act`` the step)."""
    label: str = "open-loop plan"

    def __post_init__(self) -> None:
        actions = np.asarray(self.actions, dtype=np.int64).reshape(-1, self.network.n_agents)
        object.__setattr__(self, "actions", actions)
        if not self.options.clock or self.options.full_observable:
            raise GvdnError("PlanPolicy reads the step off the clock: it needs clock=True, full_observable=False")

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """``options`` as ``Switch`` keywords (what ``play_grid`` and the rollout build the env from)."""
        return self.options.to_dict()

    @property
    def n_agents(self) -> int:
        """Number of agents (robots) of the plan's network."""
        return self.network.n_agents

    def act(self, obs: np.ndarray) -> np.ndarray:
        """obs (n, obs_dim) from ``Switch`` with the clock on -> the plan's joint action (n,)."""
        step = round(float(obs[0, -1]) * self.options.max_steps)
        if step >= len(self.actions):
            return np.full(self.n_agents, NOOP, dtype=np.int64)
        return self.actions[step].copy()

    @classmethod
    def optimal(cls, network: RelationalNetwork, *, options: SwitchOptions = DEFAULT_OPTIONS) -> PlanPolicy:
        """The exact planner's optimal joint plan for ``network`` in the game ``options`` (``gvdn.optimal_plan``)."""
        plan = optimal_plan(network, options=options)
        return cls(network=network, actions=np.asarray(plan.actions), options=options,
                   label=f"optimal plan ({', '.join(plan.order)})")


class PolicyLike(Protocol):
    """What a rollout needs from a policy: ``gvdn.GridPolicy`` (``gvdn.load_policy``), ``PlanPolicy``.

    ``env_kwargs`` are the ``Switch`` options the policy was trained with (the grid env is built from them).
    """

    n_agents: int

    @property
    def env_kwargs(self) -> dict:
        """The ``Switch`` options the policy was trained with, as keywords (``SwitchOptions.to_dict()``)."""
        ...

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Observations (n, obs_dim) from ``Switch`` -> each agent's action (n,) ints in 0..4."""
        ...


@dataclass(frozen=True)
class GridPlan:
    """The grid's episode: cells after each step (T + 1, n, 2), actions (T, n), blocked agents per step
    and each agent's arrival step, as ``Switch`` played it."""

    trace: np.ndarray
    actions: np.ndarray
    blocked: list[list[int]]
    arrival_step: dict[str, int | None]

    @property
    def n_steps(self) -> int:
        """Grid steps until every agent was done."""
        return len(self.actions)


def play_grid(policy: PolicyLike, *, seed: int = 0) -> GridPlan:
    """Play ``policy`` in the ``Switch`` it was trained in until every agent is done."""
    n = int(policy.n_agents)
    env = Switch(n_agents=n, **policy.env_kwargs)
    obs, info = env.reset(seed=seed)
    trace, actions, blocked = [list(info["positions"])], [], []
    arrival: dict[str, int | None] = dict.fromkeys(AGENT_NAMES[:n])
    while not env.agent_done.all():
        a = _check_actions(policy.act(obs), n)
        before, was_done = list(env.positions), env.agent_done.copy()
        obs, _, terminated, _, info = env.step(a)
        after = list(info["positions"])
        trace.append(after)
        actions.append(a)
        blocked.append([i for i in range(n) if not was_done[i] and a[i] != NOOP and after[i] == before[i]])
        for i in np.flatnonzero(terminated):
            if arrival[AGENT_NAMES[i]] is None:
                arrival[AGENT_NAMES[i]] = env.step_count
    return GridPlan(trace=np.array(trace, dtype=np.int64).reshape(len(trace), n, 2),
                    actions=np.array(actions, dtype=np.int64).reshape(-1, n), blocked=blocked, arrival_step=arrival)


def _check_actions(actions: Any, n: int) -> np.ndarray:
    try:
        a = np.asarray(actions).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise GvdnError(f"policy returned something that is not an action array: {exc}") from exc
    if a.shape != (n,) or not np.issubdtype(a.dtype, np.integer) or ((a < 0) | (a > NOOP)).any():
        raise GvdnError(f"policy must return {n} integer actions in 0..4, got {actions!r}")
    return a.astype(np.int64)


