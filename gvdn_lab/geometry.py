"""Clearances of round robots from cells, paths and walls: plain geometry, no MuJoCo, so that the lab side
(the executor's release rule) and the judge measure with the same functions."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def wall_clearance(xy: np.ndarray, rects: np.ndarray, radius: float) -> np.ndarray:
    """(n,) distance from each robot's shell (circle at xy (n, 2)) to the nearest wall."""
    d = np.abs(xy[:, None, :] - rects[None, :, :2]) - rects[None, :, 2:]
    return np.hypot(*np.maximum(d, 0.0).transpose(2, 0, 1)).min(axis=1) - radius


def square_clearance(xy: np.ndarray, centre: np.ndarray, half: float, radius: float) -> float:
    """Distance from a shell of ``radius`` at ``xy`` (2,) to the square of half-side ``half`` at ``centre``."""
    d = np.maximum(np.abs(xy - centre) - half, 0.0)
    return float(math.hypot(d[0], d[1])) - radius


def capsule_clearance(xy: np.ndarray, start: np.ndarray, end: np.ndarray, radius: float) -> float:
    """Distance between a shell at ``xy`` (2,) and the region a shell sweeps from ``start`` to ``end`` (2,)."""
    seg = end - start
    length2 = float(seg @ seg)
    u = 0.0 if length2 == 0 else min(1.0, max(0.0, float((xy - start) @ seg) / length2))
    nearest = start + u * seg
    return float(math.hypot(*(xy - nearest))) - 2 * radius


def position_sigma(covariance: Sequence[float]) -> float:
    """m: the 1-sigma position uncertainty along the worst direction of a ROS pose covariance (36 values,
    row-major x y z roll pitch yaw, as ``PoseWithCovarianceStamped`` carries it): the square root of the
    larger eigenvalue of its x-y block. Inf when the block is not a finite covariance (trust nothing)."""
    xx, xy, yy = float(covariance[0]), float(covariance[1]), float(covariance[7])
    if not all(map(math.isfinite, (xx, xy, yy))) or xx < 0 or yy < 0:
        return math.inf
    mean, half = (xx + yy) / 2, math.hypot((xx - yy) / 2, xy)
    return math.sqrt(max(mean + half, 0.0))
