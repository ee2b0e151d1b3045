"""The Switch grid's geometry: 3 x 7 cells, two 3 x 2 rooms joined by a one-cell-wide corridor (the bridge),
the four agents' colours, starts and goals, and the five actions. Plain Python: the grid env
(``gvdn.switch``) and the lab side share these definitions."""

from __future__ import annotations

import math

ROWS, COLS = 3, 7
N_CELLS = ROWS * COLS
AGENT_NAMES = ("red", "blue", "green", "yellow")
STARTS = ((0, 1), (0, 5), (2, 1), (2, 5))
GOALS = ((0, 6), (0, 0), (2, 6), (2, 0))
ACTION_NAMES = ("DOWN", "LEFT", "UP", "RIGHT", "NOOP")
ACTION_DELTAS = ((1, 0), (0, -1), (-1, 0), (0, 1), (0, 0))
DOWN, LEFT, UP, RIGHT, NOOP = range(5)
N_ACTIONS = 5
BRIDGE = ((1, 2), (1, 3), (1, 4))


def is_open(row: int, col: int) -> bool:
    """Whether a cell is walkable: the middle row, and the two outer columns on each side."""
    return 0 <= row < ROWS and 0 <= col < COLS and (row == ROWS // 2 or col in (0, 1, COLS - 2, COLS - 1))


def cell_index(row: int, col: int) -> int:
    return row * COLS + col


def cell_rc(index: int) -> tuple[int, int]:
    return divmod(int(index), COLS)


def start_yaw(agent: int) -> float:
    """Initial heading (rad, world frame): each robot faces the side of the grid where its goal is."""
    return 0.0 if GOALS[agent][1] > STARTS[agent][1] else math.pi
