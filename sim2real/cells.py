"""Where each simulated robot's cells are: the layout's centres per robot (the truth a run is judged on),
and where each robot is sent to stand in them (its measured centres: the truth plus its calibration error)."""

from __future__ import annotations

from typing import Any

import numpy as np

from gvdn.switch import AGENT_NAMES, COLS
from gvdn_lab.layout import GridLayout


class CellMap:
    """The open cells of ``layout`` for ``n`` robots; ``calibration_offset`` (n, C, 2) m moves each robot's
    measured centre of each cell (``GridLayout.cell_centres`` order; None: measured exactly)."""

    def __init__(self, layout: GridLayout, n: int, calibration_offset: np.ndarray | None = None) -> None:
        self.layout, self.names = layout, AGENT_NAMES[:n]
        cells, _ = layout.cell_centres()
        self.index = {cell: k for k, cell in enumerate(cells)}
        self.ids = np.array([r * COLS + c for r, c in cells])
        self.centres = np.stack([layout.cell_centres(name)[1] for name in self.names])  # (n, C, 2) true cells
        self.believed = self.centres + (calibration_offset if calibration_offset is not None else 0.0)

    def believed_xy(self, i: int, cell: tuple[int, int]) -> np.ndarray:
        """(2,) where robot ``i`` is sent to stand in ``cell``: its measured centre (with calibration error)."""
        return self.believed[i, self.index[cell]]

    def waypoint_world(self, i: int, x: float, y: float, cell: Any) -> np.ndarray:
        """(2,) where robot ``i`` drives for a map-frame goal (x, y) into ``cell``: the world point, moved by the
        robot's calibration error of that cell (what its measured centre is off by)."""
        k = self.index[(int(cell[0]), int(cell[1]))]
        world = np.asarray(self.layout.from_map(np.array([x, y], dtype=float), self.names[i]))
        return world + (self.believed[i, k] - self.centres[i, k])

    def true_xy(self, i: int, cell: tuple[int, int]) -> np.ndarray:
        """(2,) the cell's centre for robot ``i`` as the layout declares it (where divergence is judged)."""
        return self.centres[i, self.index[cell]]

    def cells_of(self, xy: np.ndarray) -> np.ndarray:
        """(n,) cell index (row * 7 + col) each robot is in (``GridLayout.locate``, vectorised); xy (n, 2)."""
        d = ((self.centres - xy[:, None, :]) ** 2).sum(axis=-1)  # (n, C)
        return self.ids[d.argmin(axis=1)]
