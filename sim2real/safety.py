"""What a run is judged on: contacts as intervals per geom pair, and clearances from the true poses.

Contacts come from MuJoCo's contact list, classified by the geoms involved (a robot's hull with
another robot's hull or with a wall), never by counting contacts above the resting floor ones.
Each touching pair is one interval (who, geoms, start, end, deepest penetration) however long it
lasts; gaps shorter than ``merge_gap`` (1 s) do not split it. Clearances are measured from the robot's
real shell (``Lab.hull_radius``) to the other shells and to the walls, every control tick, on the
true pose; every stretch below the threshold is one violation interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES
from gvdn_lab.geometry import wall_clearance
from gvdn_lab.layout import GridLayout
from sim2real.lab import HULL_BIT, LabConfig, build_lab_spec


@dataclass
class Interval:
    """A stretch of time when something unsafe held: a contact, or a clearance below the threshold.

    ``kind``: robot-robot or robot-wall. ``who``: the robots. ``value``: the deepest penetration (m,
    contacts) or the smallest clearance (m, violations). ``steps``: the grid steps the robots were on.
    """

    kind: str
    who: list[str]
    start: float
    end: float
    value: float
    position: list[float]
    steps: list[int] = field(default_factory=list)
    geoms: list[str] = field(default_factory=list)
    cause: str = ""
    """Robot-robot: what brought the two together (a move released after the other left its cell, or two
    robots in adjacent cells with no dependency between their moves: the error budget's domain)."""

    def describe(self, what: str) -> str:
        """One console line, e.g. ``contact robot-wall: blue, 12.30-40.10 s, 4 mm deep, steps 5-9``."""
        steps = f", steps {self.steps[0]}-{self.steps[-1]}" if len(self.steps) > 1 else (
            f", step {self.steps[0]}" if self.steps else "")
        amount = (f"{1000 * self.value:.0f} mm deep" if what == "contact" else f"clearance {self.value:.3f} m")
        cause = f"; {self.cause}" if self.cause else ""
        return f"{what} {self.kind}: {' & '.join(self.who)}, {self.start:.2f}-{self.end:.2f} s, {amount}{steps}{cause}"


FENCE_DEPTH = 10.0
"""m by which each fence side is deepened outwards: a pose reported beyond the thin fence (a jump of
localization, a wrong map frame) is inside it, never clear of it."""


def wall_rects(model: mujoco.MjModel) -> np.ndarray:
    """(W, 4) rectangles cx, cy, half x, half y: every box of the compiled lab that a robot's hull collides
    with (wall blocks and the fence), read from ``model`` itself, so clearances are measured on the geometry
    MuJoCo simulates (tests/test_models.py checks them against ``mujoco.mj_geomDistance``). Each fence side
    keeps its inner face and is deepened outwards by ``FENCE_DEPTH``: the same distances inside the grid,
    and a negative clearance anywhere beyond it."""
    rects, fences = [], []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0 or not model.geom_contype[g] & HULL_BIT:
            continue
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX or not np.allclose(model.geom_quat[g], [1, 0, 0, 0]):
            raise GvdnError(f"lab geom {model.geom(g).name} is not an axis-aligned box: clearances cannot be measured")
        rects.append([*model.geom_pos[g][:2], *model.geom_size[g][:2]])
        fences.append(model.geom(g).name.startswith("wall_fence_"))
    rects = np.array(rects)
    centre = rects[:, :2].mean(axis=0)
    deepened = rects[fences]  # a copy, written back below
    for box in deepened:
        thin = int(np.argmin(box[2:]))  # the axis across the fence
        outwards = np.sign(box[thin] - centre[thin])
        inner_face = box[thin] - outwards * box[2 + thin]
        box[2 + thin] += FENCE_DEPTH / 2
        box[thin] = inner_face + outwards * box[2 + thin]
        box[3 - thin] += FENCE_DEPTH  # along the fence too, so the corners beyond the grid are covered
    rects[fences] = deepened
    return rects


def lab_wall_rects(layout: GridLayout) -> np.ndarray:
    """``wall_rects`` of the lab built for ``layout``'s grid (for runs that have no MuJoCo lab of their own,
    such as a lab run judged on the robots' reported poses)."""
    config = LabConfig(n_robots=1, cell_size=layout.cell_size, origin=layout.origin)
    return wall_rects(build_lab_spec(config).compile())


class _Intervals:
    """Open intervals keyed by who is involved; one closes when its key is not seen for ``merge_gap`` s."""

    def __init__(self, merge_gap: float, worst: Any) -> None:
        self.merge_gap, self.worst = merge_gap, worst
        self.open: dict[tuple, Interval] = {}
        self.closed: list[Interval] = []

    def see(self, key: tuple, *, t: float, make: Any, value: float, step_of: list[int]) -> Interval | None:
        """Note ``key`` at time t; returns the interval when it is new."""
        iv = self.open.get(key)
        if iv is None:
            iv = make()
            self.open[key] = iv
            new = iv
        else:
            new = None
            iv.end = t
            iv.value = self.worst(iv.value, value)
        for k in step_of:
            if k not in iv.steps:
                iv.steps.append(k)
        return new

    def expire(self, t: float) -> None:
        for key in [k for k, iv in self.open.items() if t - iv.end > self.merge_gap]:
            self.closed.append(self.open.pop(key))

    def all(self) -> list[Interval]:
        out = self.closed + list(self.open.values())
        for iv in out:
            iv.steps.sort()
        return sorted(out, key=lambda iv: (iv.start, iv.who))


class SafetyMonitor:
    """Contact intervals and clearance violations of one run, and the smallest clearances seen.

    ``min_pair`` maps "red-blue" to the smallest shell-to-shell clearance; ``min_wall`` each robot
    to its smallest clearance from a wall (m).
    """

    def __init__(self, *, n: int, radius: float, rects: np.ndarray, min_clearance: float,
                 merge_gap: float = 1.0) -> None:
        self.n, self.radius, self.rects, self.min_clearance = n, radius, rects, min_clearance
        self.names = AGENT_NAMES[:n]
        self.pi, self.pj = np.triu_indices(n, 1)
        self.contacts = _Intervals(merge_gap, max)
        self.violations = _Intervals(merge_gap, min)
        self.min_pair = {f"{self.names[a]}-{self.names[b]}": math.inf for a, b in zip(self.pi, self.pj, strict=True)}
        self.min_wall = dict.fromkeys(self.names, math.inf)

    def clearances(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pairs,) shell-to-shell and (n,) shell-to-wall clearances for true positions xy (n, 2)."""
        pair = (np.hypot(*(xy[self.pi] - xy[self.pj]).T) - 2 * self.radius) if self.n > 1 else np.zeros(0)
        return pair, wall_clearance(xy, self.rects, self.radius)

    def check(self, *, t: float, xy: np.ndarray, steps: list[int]) -> tuple[float, list[Interval]]:
        """Clearances at time t (true xy (n, 2)); ``steps[i]`` is robot i's grid step. Returns the
        smallest clearance of any kind and the violations that begin now."""
        pair, wall = self.clearances(xy)
        new = []
        for p, (a, b) in enumerate(zip(self.pi, self.pj, strict=True)):
            key, value = f"{self.names[a]}-{self.names[b]}", float(pair[p])
            if value < self.min_pair[key]:
                self.min_pair[key] = value
            if value < self.min_clearance:
                mid = ((xy[a] + xy[b]) / 2).round(3).tolist()
                iv = self.violations.see(("robot-robot", a, b), t=t, value=value, step_of=[steps[a], steps[b]],
                                         make=lambda a=a, b=b, value=value, mid=mid: Interval(
                                             "robot-robot", [self.names[a], self.names[b]], t, t, value, mid))
                if iv:
                    new.append(iv)
        for i, name in enumerate(self.names):
            value = float(wall[i])
            if value < self.min_wall[name]:
                self.min_wall[name] = value
            if value < self.min_clearance:
                where = xy[i].round(3).tolist()
                iv = self.violations.see(("robot-wall", i), t=t, value=value, step_of=[steps[i]],
                                         make=lambda name=name, value=value, where=where: Interval(
                                             "robot-wall", [name], t, t, value, where))
                if iv:
                    new.append(iv)
        self.violations.expire(t)
        return min(float(pair.min(initial=math.inf)), float(wall.min())), new

    def note_contacts(self, *, t: float, found: list[tuple[str, int, int, float, np.ndarray, str, str]],
                      steps: list[int]) -> list[Interval]:
        """Contacts seen at time t (``Lab.contacts``); returns the intervals that begin now."""
        new = []
        for kind, a, b, depth, pos, g1, g2 in found:
            who = [self.names[a]] + ([self.names[b]] if b >= 0 else [])
            on = [steps[a]] + ([steps[b]] if b >= 0 else [])
            where = [round(float(p), 3) for p in pos]
            iv = self.contacts.see((kind, a, b), t=t, value=depth, step_of=on,
                                   make=lambda kind=kind, who=who, depth=depth, where=where: Interval(
                                       kind, who, t, t, depth, where))
            if iv:
                new.append(iv)
            geoms = self.contacts.open[(kind, a, b)].geoms
            for g in (g1, g2):
                if g not in geoms:
                    geoms.append(g)
        return new

    def tick(self, t: float) -> None:
        """Close the contact intervals not seen for ``merge_gap`` s."""
        self.contacts.expire(t)
