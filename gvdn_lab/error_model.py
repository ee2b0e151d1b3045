"""One model of how far a robot's true path may lie from its plan, shared by the error budget
(``gvdn_lab.budget``), the release rule (``gvdn_lab.executor``) and the simulation's disturbances.

Every term is a 1-sigma figure or a bound, in metres (radians for heading):

- **position**: what a robot's reported position is off from its true one. A localization bias that
  drifts (``loc_bias``, an Ornstein-Uhlenbeck process of correlation time ``loc_bias_tau``), white noise
  on every report (``loc_noise``), and the error of the robot's measured cell centres (``calibration``,
  fixed per robot and cell). The part of the bias that changes between two reports acts as white noise.
- **heading**: the slow error of the reported heading (``heading``). A robot that steers its reported
  heading onto the bearing to its goal drives a pursuit curve: with a constant heading error ``d`` it
  keeps the angle ``d`` to its line of sight (a logarithmic spiral into the goal), so over a move of
  length ``L`` it strays at most ``L sin(d) exp(-d / tan(d))`` off the straight line (about ``L d / e``
  for a small ``d``), and it never closes on its goal once ``d`` reaches 90 degrees.
- **controller**: ``tracking`` (a bound: how far off the straight line it drives with an exact heading,
  measured by ``scripts/tracking_error.py``) and ``goal_tolerance`` (how far short of a cell's centre it
  may stop).

Bounds are taken at ``confidence`` sigmas (``gvdn_lab.facts.CONFIDENCE``). Plain numpy: the lab side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gvdn_lab.errors import GvdnError
from gvdn_lab.facts import CONFIDENCE, CONFIRM_DWELL


@dataclass(frozen=True)
class ErrorModel:
    """What makes a robot's true path differ from its plan (metres, radians, seconds)."""

    goal_tolerance: float
    """How far from a cell's centre a navigator may stop (nav2: the goal checker's ``xy_goal_tolerance``)."""
    tracking: float
    """A bound (``confidence`` sigmas): how far off the straight line between cell centres a robot drives and
    stops with an exact heading."""
    loc_bias: float = 0.0
    """1-sigma per axis of the drifting localization bias."""
    loc_bias_tau: float = 5.0
    """s: the bias's correlation time."""
    loc_noise: float = 0.0
    """1-sigma per axis of the white noise on every reported position."""
    calibration: float = 0.0
    """1-sigma per axis of the error of each robot's measured cell centres."""
    heading: float = 0.0
    """rad: 1-sigma of the slow error of the reported heading."""
    approach_speed: float = 0.2
    """m/s: how fast a navigator closes on its goal when it crosses its tolerance (how many noisy reports
    it tests on the way in)."""
    control_dt: float = 0.05
    """s between two reported poses."""
    confidence: float = CONFIDENCE
    tolerance_name: str = "goal tolerance"
    """How the goal tolerance is called where it is set (``nav2's xy_goal_tolerance``)."""

    def __post_init__(self) -> None:
        bounds = {"goal_tolerance": (0.0, 0.5), "tracking": (0.0, 0.5), "loc_bias": (0.0, 1.0),
                  "loc_noise": (0.0, 1.0), "calibration": (0.0, 1.0), "heading": (0.0, math.pi),
                  "confidence": (0.0, 10.0), "loc_bias_tau": (1e-3, 86400.0), "approach_speed": (0.01, 10.0),
                  "control_dt": (1e-3, 10.0)}
        for name, (low, high) in bounds.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
                raise GvdnError(f"error model {name} must be a number in [{low:g}, {high:g}], got {value!r:.40}")
        if not isinstance(self.tolerance_name, str):
            raise GvdnError(f"error model tolerance_name must be text, got {self.tolerance_name!r:.40}")

    @property
    def reported_sigma(self) -> float:
        """m per axis: the localization's own error (what its covariance should cover)."""
        return math.hypot(self.loc_bias, self.loc_noise)

    @property
    def sigma(self) -> float:
        """m per axis: a robot's true position about where it reports itself, calibration included (the
        release rule's ``leaver_sigma``)."""
        return math.hypot(self.loc_bias, self.loc_noise, self.calibration)

    @property
    def _bias_kept(self) -> float:
        """The bias's correlation from one report to the next."""
        return math.exp(-self.control_dt / self.loc_bias_tau)

    @property
    def white(self) -> float:
        """m per axis: the part of the position error that is new at every report (the white noise, and the
        bias's innovation between two reports)."""
        return math.hypot(self.loc_noise, self.loc_bias * math.sqrt(1 - self._bias_kept ** 2))

    @property
    def slow(self) -> float:
        """m per axis: the part of the position error carried from one report to the next (the bias)."""
        return self.loc_bias * self._bias_kept

    def mean_sigma(self, seconds: float = CONFIRM_DWELL) -> float:
        """m per axis: 1-sigma of the reported position averaged over ``seconds`` (the release rule's mean) about
        the truth less the calibration: the white noise averaged out, the bias by its exact OU window factor."""
        n = max(1.0, seconds / self.control_dt)
        x = seconds / self.loc_bias_tau
        window = 1.0 if x < 1e-9 else 2 * (x - 1 + math.exp(-x)) / (x * x)
        return math.sqrt(self.loc_noise ** 2 / n + self.loc_bias ** 2 * window)

    @property
    def heading_bound(self) -> float:
        """rad: the heading error at ``confidence`` sigmas."""
        return self.confidence * self.heading

    def drift(self, length: float, heading: float | None = None) -> float:
        """m: how far a move of ``length`` m strays off its straight line from a heading error of ``heading`` rad
        (default: ``confidence`` sigmas; inf: from 90 degrees on the robot circles its goal)."""
        d = self.heading_bound if heading is None else heading
        if d == 0 or length == 0:
            return 0.0
        if d >= math.pi / 2:
            return math.inf
        return length * math.sin(d) * math.exp(-d / math.tan(d))

    def stop_offset(self, length: float, heading: float | None = None) -> float:
        """m: how far off the line of its approach a robot stops after a move of ``length`` m: the spiral
        crosses the tolerance circle ``tan(d) ln(L / tol)`` round from where it aimed."""
        d = self.heading_bound if heading is None else heading
        tol = self.goal_tolerance
        if d == 0 or tol == 0 or length <= tol:
            return 0.0
        if d >= math.pi / 2:
            return tol
        return min(tol * math.sin(min(math.tan(d) * math.log(length / tol), math.pi / 2)), self.drift(length, d))

    def swell(self, length: float) -> float:
        """m off its straight line a robot driving ``length`` m may be (tracking and heading drift, root-sum-square)."""
        return math.hypot(self.tracking, self.drift(length))

    def stop_swell(self, length: float) -> float:
        """m off the line of its approach a robot standing after a move of ``length`` m may be (0: the start)."""
        return math.hypot(self.tracking, self.stop_offset(length))

    def path_sigma(self, length: float, *, standing: bool) -> float:
        """m: 1-sigma of how far a robot's true shell is off its planned path while it drives a move of
        ``length`` m, or stands after it: the position error, the tracking as a ``confidence``-sigma bound and
        the heading's drift (or stop offset) at 1 sigma."""
        off = self.stop_offset(length, self.heading) if standing else self.drift(length, self.heading)
        tracking = self.tracking / self.confidence if self.confidence > 0 else math.inf
        return math.sqrt(self.sigma ** 2 + tracking ** 2 + off ** 2)

    def to_dict(self) -> dict[str, float | str]:
        """The model as plain JSON data (reports, schedules)."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], *, where: str = "error model") -> ErrorModel:
        """``to_dict``'s inverse; anything else (a missing or unknown field, a value out of range) is one
        ``GvdnError`` line naming ``where``."""
        if not isinstance(doc, Mapping):
            raise GvdnError(f"{where}: not a table of error figures")
        fields = set(cls.__dataclass_fields__)
        if set(doc) != fields:
            raise GvdnError(f"{where}: expected the fields {sorted(fields)}, got {sorted(map(str, doc))}"[:300])
        try:
            return cls(**doc)
        except GvdnError as exc:
            raise GvdnError(f"{where}: {exc}") from None
