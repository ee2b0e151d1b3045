"""Reading behaviour off a trajectory: who crossed the bridge when, and in which order.

The planner, the trainer's evaluation, the physics layer and the lab's runner all classify rollouts
with these functions, so "crossing order" means the same thing everywhere (plain numpy: the lab side).

**Crossing** (the definition used throughout ``gvdn``): agent j *crosses* at step t when,
for the first time, it enters the room on its goal side, i.e. moves from the bridge's far
end into columns 5-6 (red, green: left to right) or columns 0-1 (blue, yellow: right to
left). In Switch the only way into that room is the bridge's far-end cell, so this is the
step it steps off the bridge. A later return does not count again. The *crossing order* is
the agents sorted by that step; agents that never cross are left out, and agents crossing
on the same step (impossible under Switch's rules: the one-cell bridge lets nobody pass
anybody) would be ordered by index.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gvdn_lab.grid import AGENT_NAMES, COLS, GOALS, STARTS

# Column ranges of the two rooms; the bridge is columns 2-4 of row 1.
LEFT_ROOM_MAX_COL = 1
RIGHT_ROOM_MIN_COL = COLS - 2


def goal_side_mask(cols: np.ndarray, n_agents: int) -> np.ndarray:
    """Whether each agent is in the room on its goal side.

    ``cols`` (..., n_agents) int column of each agent -> (..., n_agents) bool.
    """
    cols = np.asarray(cols)
    rightward = np.array([GOALS[i][1] > STARTS[i][1] for i in range(n_agents)])
    return np.where(rightward, cols >= RIGHT_ROOM_MIN_COL, cols <= LEFT_ROOM_MAX_COL)


def _columns(positions_trace: Sequence | np.ndarray, n_agents: int | None) -> np.ndarray:
    trace = np.asarray(positions_trace)
    if trace.ndim == 3 and trace.shape[-1] == 2:
        cols = trace[..., 1]  # (row, col) pairs
    elif trace.ndim == 2:
        cols = trace % COLS  # cell indices row * 7 + col
    else:
        raise ValueError("positions_trace must have shape (T, n_agents, 2) of (row, col) or (T, n_agents) of cells, "
                         f"got {trace.shape}")
    if n_agents is not None and cols.shape[1] != n_agents:
        raise ValueError(f"positions_trace has {cols.shape[1]} agents, expected {n_agents}")
    if not 2 <= cols.shape[1] <= len(AGENT_NAMES):
        raise ValueError(f"Switch has 2-4 agents, got {cols.shape[1]}")
    return cols.astype(np.int64)


def crossing_steps(positions_trace: Sequence | np.ndarray, n_agents: int | None = None) -> tuple[int | None, ...]:
    """For each agent, the first index t of ``positions_trace`` at which it is in its goal-side room.

    ``positions_trace``: (T + 1, n_agents, 2) (row, col) or (T + 1, n_agents) cell indices,
    entry 0 the start (so t is also the number of steps taken). None for an agent that never
    crosses; 0 would mean it started there (never the case in Switch).
    """
    cols = _columns(positions_trace, n_agents)
    there = goal_side_mask(cols, cols.shape[1])  # (T + 1, n)
    return tuple(int(np.argmax(there[:, j])) if there[:, j].any() else None for j in range(cols.shape[1]))


def crossing_order(positions_trace: Sequence | np.ndarray, n_agents: int | None = None) -> tuple[str, ...]:
    """The agents' colour names in the order they crossed the bridge (see the module docstring).

    ``positions_trace`` as for :func:`crossing_steps`; agents that never cross are omitted.
    """
    steps = crossing_steps(positions_trace, n_agents)
    crossed = sorted((t, j) for j, t in enumerate(steps) if t is not None)
    return tuple(AGENT_NAMES[j] for _, j in crossed)
