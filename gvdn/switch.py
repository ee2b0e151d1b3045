"""The Switch grid world, step for step as ma-gym's ``switch_one_corridor.py``.

Two rooms joined by a one-cell-wide bridge; each agent must reach the goal on the
other side, so agents have to take turns on the bridge. ``Switch`` is the single-env
Gymnasium API; ``VecSwitch`` steps many independent copies at once for training.
Both are built on the same lookup tables, and a test proves them equal to a plain
Python port of ma-gym's rules on long random traces.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from gvdn.errors import GvdnError
from gvdn_lab.grid import (  # noqa: F401  (the game's grid, re-exported: gvdn.switch is its public home)
    ACTION_DELTAS,
    ACTION_NAMES,
    AGENT_NAMES,
    BRIDGE,
    COLS,
    DOWN,
    GOALS,
    LEFT,
    N_ACTIONS,
    N_CELLS,
    NOOP,
    RIGHT,
    ROWS,
    STARTS,
    UP,
    cell_index,
    cell_rc,
    is_open,
)

GOAL_REWARD = 5.0
MAX_STEPS_LIMIT = 10_000
"""Replay memory stores step counts as int16; no Switch episode needs more."""


def _next_cell_table() -> np.ndarray:
    """``NEXT[cell, action]``: the cell a move leads to, or -1 into a wall / off the grid."""
    table = np.full((N_CELLS, N_ACTIONS), -1, dtype=np.int64)
    for cell in range(N_CELLS):
        row, col = cell_rc(cell)
        for action, (dr, dc) in enumerate(ACTION_DELTAS):
            if is_open(row + dr, col + dc):
                table[cell, action] = cell_index(row + dr, col + dc)
    return table


NEXT_CELL = _next_cell_table()
OPEN_CELLS = tuple(c for c in range(N_CELLS) if is_open(*cell_rc(c)))
# ma-gym's observation of a position: [round(row / 2, 2), round(col / 6, 2)].
CELL_OBS = np.array(
    [[round(r / (ROWS - 1), 2), round(c / (COLS - 1), 2)] for r, c in map(cell_rc, range(N_CELLS))],
    dtype=np.float32,
)
START_CELLS = np.array([cell_index(*p) for p in STARTS])
_NEXT = tuple(tuple(int(x) for x in row) for row in NEXT_CELL)
_CELL_RC = tuple(divmod(c, COLS) for c in range(N_CELLS))
_ACTIONS = frozenset(range(N_ACTIONS))
_CELL_OBS_ROWS = tuple(tuple(float(x) for x in row) for row in CELL_OBS)
GOAL_CELLS = np.array([cell_index(*p) for p in GOALS])


def obs_dim(*, clock: bool, full_observable: bool, n_agents: int) -> int:
    """Length of one agent's observation vector."""
    own = 2 + int(clock)
    return own * n_agents if full_observable else own


def observation(cells: np.ndarray, steps: np.ndarray, *, clock: bool, full_observable: bool,
                max_steps: int) -> np.ndarray:
    """Observations from the compact state: cells (..., n_agents), steps (...) -> (..., n_agents, obs_dim).

    The state (cells and step count) determines the observation, so replay memory can
    store the compact state and rebuild observations when it samples.
    """
    own = CELL_OBS[cells]  # (..., N, 2)
    if clock:
        t = (np.asarray(steps) / max_steps).astype(np.float32)
        own = np.concatenate([own, np.broadcast_to(t[..., None, None], (*own.shape[:-1], 1))], axis=-1)
    if full_observable:
        n_agents = own.shape[-2]
        flat = own.reshape(*own.shape[:-2], 1, -1)
        return np.repeat(flat, n_agents, axis=-2)
    return own


@dataclass(frozen=True)
class SwitchOptions:
    """The game's rules besides the agent count, in one checked value.

    The env, the trainer's config, a policy file, the planner and the plan policy all take
    this one value, so a plan is always solved for the game the policy was trained in.
    """

    clock: bool = True
    """Each agent also observes ``step/max_steps`` (so it can time a wait)."""
    full_observable: bool = False
    """Each agent observes every agent's position (ma-gym's Switch*-v1), not only its own."""
    step_cost: float = -0.1
    """Reward per step for each agent not yet on its goal."""
    max_steps: int = 50
    """Step limit: the episode ends after this step."""

    def __post_init__(self) -> None:
        for name in ("clock", "full_observable"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise GvdnError(f"{name} must be True or False, got {value!r:.60}")
            object.__setattr__(self, name, bool(value))
        steps = self.max_steps
        integral = isinstance(steps, int | float | np.integer | np.floating) and not isinstance(steps, bool) \
            and float(steps).is_integer()  # 50.0, as JSON tools may write it, is 50
        if not integral or not 1 <= steps <= MAX_STEPS_LIMIT:
            raise GvdnError(f"max_steps must be an integer in 1..{MAX_STEPS_LIMIT}, got {steps!r:.60}")
        object.__setattr__(self, "max_steps", int(steps))
        cost = self.step_cost
        if isinstance(cost, bool) or not isinstance(cost, int | float | np.integer | np.floating) \
                or not math.isfinite(cost):
            raise GvdnError(f"step_cost must be a finite number, got {cost!r:.60}")
        object.__setattr__(self, "step_cost", float(cost))

    def to_dict(self) -> dict[str, Any]:
        """The options as plain JSON values (a policy file's ``env`` header; ``Switch(**options.to_dict())``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SwitchOptions:
        """Options from ``to_dict``'s form; every option must be given and no other (a file that lacks one
        was not written by this code, and a default would silently be another game)."""
        names = [f.name for f in dataclasses.fields(cls)]
        if not isinstance(data, Mapping) or set(data) != set(names):
            got = sorted(data) if isinstance(data, Mapping) else type(data).__name__
            raise GvdnError(f"Switch options must be exactly {', '.join(names)}; got {got}")
        return cls(**data)


DEFAULT_OPTIONS = SwitchOptions()
"""The paper's game: clock on, own-position observations, step cost -0.1, 50 steps."""


def _check_n_agents(n_agents: int) -> None:
    if not isinstance(n_agents, (int, np.integer)) or isinstance(n_agents, bool) or not 2 <= n_agents <= 4:
        raise GvdnError(f"n_agents must be 2, 3 or 4, got {n_agents!r}")


class VecSwitch:
    """``n_envs`` independent Switch games stepped together (numpy, no Python loop over envs).

    State arrays: ``cells`` (n_envs, n_agents) int, ``done`` (n_envs, n_agents) bool,
    ``steps`` (n_envs,) int. A game whose agents are all done is frozen: further steps
    leave it unchanged and give it zero rewards, so a batch can run in lockstep until
    every game is over. Shapes of ``step``'s outputs are those of ``Switch.step`` with a
    leading ``n_envs`` axis; the options are ``Switch``'s.
    """

    def __init__(
        self,
        n_envs: int,
        *,
        n_agents: int = 4,
        clock: bool = DEFAULT_OPTIONS.clock,
        full_observable: bool = DEFAULT_OPTIONS.full_observable,
        step_cost: float = DEFAULT_OPTIONS.step_cost,
        max_steps: int = DEFAULT_OPTIONS.max_steps,
    ) -> None:
        _check_n_agents(n_agents)
        self.options = SwitchOptions(clock=clock, full_observable=full_observable, step_cost=step_cost,
                                     max_steps=max_steps)
        self.n_envs, self.n_agents = n_envs, n_agents
        self.clock, self.full_observable = self.options.clock, self.options.full_observable
        self.step_cost, self.max_steps = self.options.step_cost, self.options.max_steps
        self.obs_dim = obs_dim(clock=self.clock, full_observable=self.full_observable, n_agents=n_agents)
        self._goals = GOAL_CELLS[:n_agents]
        self._rows = np.arange(n_envs)
        self.reset()

    def reset(self) -> np.ndarray:
        """Put every game at its start; returns obs (n_envs, n_agents, obs_dim)."""
        self.cells = np.tile(START_CELLS[: self.n_agents], (self.n_envs, 1))
        self.done = np.zeros((self.n_envs, self.n_agents), dtype=bool)
        self.steps = np.zeros(self.n_envs, dtype=np.int64)
        self._occupied = np.zeros((self.n_envs, N_CELLS), dtype=bool)
        self._occupied[self._rows[:, None], self.cells] = True
        return self.observe()

    @property
    def finished(self) -> np.ndarray:
        """(n_envs,) bool: every agent of that game is done."""
        return self.done.all(axis=1)

    def observe(self) -> np.ndarray:
        """Every agent's observation now: (n_envs, n_agents, obs_dim) float32."""
        return observation(self.cells, self.steps, clock=self.clock, full_observable=self.full_observable,
                           max_steps=self.max_steps)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance every unfinished game by one joint action, ``actions`` (n_envs, n_agents).

        Returns obs (E, N, obs_dim), rewards (E, N) float64, terminated (E, N) (at goal),
        truncated (E, N) (step limit reached before the goal).
        """
        actions = np.asarray(actions)
        if actions.dtype.kind not in "iu":
            raise GvdnError(f"actions must be integers in 0..4, got an array of {actions.dtype}")
        if actions.shape != (self.n_envs, self.n_agents):
            raise GvdnError(f"actions must have shape {(self.n_envs, self.n_agents)}, got {actions.shape}")
        if ((actions < 0) | (actions >= N_ACTIONS)).any():
            raise GvdnError("actions must be integers in 0..4")
        actions = actions.astype(np.int64, copy=False)
        live = ~self.finished
        self.steps = self.steps + live
        rewards = np.where(live[:, None], self.step_cost, 0.0).repeat(self.n_agents, axis=1)
        rows = self._rows
        for i in range(self.n_agents):  # agents move one at a time, in index order
            acting = live & ~self.done[:, i]
            here = self.cells[:, i]
            target = NEXT_CELL[here, actions[:, i]]
            moves = acting & (target >= 0) & (target != here)
            moves &= ~self._occupied[rows, np.maximum(target, 0)]
            self._occupied[rows[moves], here[moves]] = False
            self._occupied[rows[moves], target[moves]] = True
            self.cells[moves, i] = target[moves]
            arrived = acting & (self.cells[:, i] == self._goals[i])
            self.done[arrived, i] = True
            rewards[arrived, i] = GOAL_REWARD
            rewards[live & ~acting, i] = 0.0
        terminated = self.cells == self._goals
        time_up = live & (self.steps >= self.max_steps)
        truncated = time_up[:, None] & ~terminated
        self.done[time_up] = True
        return self.observe(), rewards, terminated, truncated


class Switch(gym.Env):
    """ma-gym's Switch (one corridor), re-implemented step for step.

    **Grid**: 3 rows x 7 columns. Open cells: all of row 1 and columns 0, 1, 5, 6 of
    rows 0 and 2; the bridge is row 1, columns 2-4.

    **Agents** (index: colour, start -> goal): 0 red (0,1)->(0,6); 1 blue (0,5)->(0,0);
    2 green (2,1)->(2,6); 3 yellow (2,5)->(2,0). ``n_agents`` takes the first 2, 3 or 4.

    **Actions** per agent: 0 DOWN, 1 LEFT, 2 UP, 3 RIGHT, 4 NOOP. Agents act one at a
    time in index order, each against the cells occupied after those before it moved:
    a move into a wall, off the grid or into an occupied cell fails and the agent stays.
    An agent may enter a cell a lower-index agent just left, never one a higher-index
    agent is about to leave; agents never swap. A done agent keeps its goal cell
    occupied and its action is ignored.

    **Observation** (n_agents, obs_dim) float32: per agent ``[round(row/2, 2),
    round(col/6, 2)]`` plus ``step/max_steps`` when ``clock``; with
    ``full_observable`` every agent sees all agents' vectors concatenated.

    **Rewards** (n_agents,): ``step_cost`` for each agent not yet done, exactly +5
    instead on the step it reaches its goal, 0 once done.

    **Episode end**: ``terminated[i]`` once agent i is on its goal; after step
    ``max_steps`` every other agent gets ``truncated[i]`` (that step's rewards are
    computed normally first). The episode is over when every agent is terminated or
    truncated; stepping further raises.

    **Options** ``clock``, ``full_observable``, ``step_cost``, ``max_steps``: keywords, checked
    and kept as one ``SwitchOptions`` in ``options`` (``Switch(n_agents=n, **options.to_dict())``).
    """

    metadata: ClassVar[dict] = {"render_modes": ["ansi"]}

    def __init__(
        self,
        n_agents: int = 4,
        clock: bool = DEFAULT_OPTIONS.clock,
        full_observable: bool = DEFAULT_OPTIONS.full_observable,
        step_cost: float = DEFAULT_OPTIONS.step_cost,
        max_steps: int = DEFAULT_OPTIONS.max_steps,
        render_mode: str | None = None,
    ) -> None:
        _check_n_agents(n_agents)
        self.options = SwitchOptions(clock=clock, full_observable=full_observable, step_cost=step_cost,
                                     max_steps=max_steps)
        self.n_agents, self.max_steps = n_agents, self.options.max_steps
        self.clock, self.full_observable = self.options.clock, self.options.full_observable
        self.step_cost = self.options.step_cost
        self.agent_names = AGENT_NAMES[:n_agents]
        self.render_mode = render_mode
        dim = obs_dim(clock=self.clock, full_observable=self.full_observable, n_agents=n_agents)
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(n_agents, dim), dtype=np.float32)
        self.action_space = gym.spaces.MultiDiscrete([N_ACTIONS] * n_agents)
        self._goals = tuple(int(c) for c in GOAL_CELLS[:n_agents])
        self._cells: list[int] = []
        self._started = False

    # The single env runs on plain Python ints (numpy per-call overhead would make it ~10x
    # slower than ma-gym); the parity tests hold it to VecSwitch and the reference port.

    @property
    def positions(self) -> list[tuple[int, int]]:
        """Each agent's (row, col)."""
        return [_CELL_RC[c] for c in self._cells]

    @property
    def step_count(self) -> int:
        return self._steps

    @property
    def agent_done(self) -> np.ndarray:
        """(n_agents,) bool: the agent has reached its goal or the time is up."""
        return np.array(self._done, dtype=bool)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a new episode. The game is deterministic; ``seed`` only seeds ``np_random``."""
        super().reset(seed=seed)
        self._cells = [int(c) for c in START_CELLS[: self.n_agents]]
        self._occupied = [False] * N_CELLS
        for c in self._cells:
            self._occupied[c] = True
        self._done = [False] * self.n_agents
        self._steps = 0
        self._started = True
        return self._observe(), self._info()

    def step(self, actions):
        """Apply one joint action (n_agents ints); returns obs, rewards, terminated, truncated, info."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if all(self._done):
            raise RuntimeError("the episode is over; call reset()")
        given = actions
        if type(actions) in (list, tuple):  # the common case, checked without numpy
            ok = len(actions) == self.n_agents and all(
                (type(a) is int or isinstance(a, np.integer)) and a in _ACTIONS for a in actions)
            actions = [int(a) for a in actions] if ok else actions
        else:
            arr = np.asarray(actions) if isinstance(actions, np.ndarray) or hasattr(actions, "__array__") else None
            ok = arr is not None and arr.dtype.kind in "iu" and arr.shape == (self.n_agents,)
            actions = arr.tolist() if ok else actions
            ok = ok and all(a in _ACTIONS for a in actions)
        if not ok:
            raise GvdnError(f"actions must be {self.n_agents} integers in 0..4 (an integer array of shape "
                            f"({self.n_agents},)), got {given!r:.80}")
        self._steps += 1
        rewards = [self.step_cost] * self.n_agents
        cells, occupied, done = self._cells, self._occupied, self._done
        for i, a in enumerate(actions):  # one at a time, in index order
            if done[i]:
                rewards[i] = 0.0
                continue
            target = _NEXT[cells[i]][a]
            if target >= 0 and not occupied[target]:
                occupied[cells[i]], occupied[target] = False, True
                cells[i] = target
            if cells[i] == self._goals[i]:
                done[i] = True
                rewards[i] = GOAL_REWARD
        terminated = [c == g for c, g in zip(cells, self._goals, strict=True)]
        time_up = self._steps >= self.max_steps
        truncated = [time_up and not t for t in terminated]
        if time_up:
            self._done = [True] * self.n_agents
        return (self._observe(), np.array(rewards), np.array(terminated), np.array(truncated), self._info())

    def _observe(self) -> np.ndarray:
        own = _CELL_OBS_ROWS
        if self.clock:
            t = self._steps / self.max_steps
            rows = [(*own[c], t) for c in self._cells]
        else:
            rows = [own[c] for c in self._cells]
        obs = np.array(rows, dtype=np.float32)
        if self.full_observable:
            obs = np.repeat(obs.reshape(1, -1), self.n_agents, axis=0)
        return obs

    def _info(self) -> dict[str, Any]:
        return {"positions": self.positions, "step": self._steps, "done": list(self._done)}

    def render(self) -> str:
        """Text picture: ``#`` wall, ``.`` floor, lower-case letter a goal, upper-case an agent."""
        return render_grid(self.positions, n_agents=self.n_agents)


def render_grid(positions: list[tuple[int, int]], *, n_agents: int | None = None) -> str:
    """The grid as text, one line per row, agents as R B G Y on top of goals r b g y."""
    n_agents = len(positions) if n_agents is None else n_agents
    chars = [["." if is_open(r, c) else "#" for c in range(COLS)] for r in range(ROWS)]
    for i in range(n_agents):
        r, c = GOALS[i]
        chars[r][c] = AGENT_NAMES[i][0]
    for i, (r, c) in enumerate(positions):
        chars[r][c] = AGENT_NAMES[i][0].upper()
    return "\n".join("".join(row) for row in chars)
