"""One model of how far a robot's true path may lie from its plan, shared by the error budget
(``gvdn_lab.budget``), the release rule (``gvdn_lab.executor``) and the simulation's disturbances.

Every term is a 1-sigma figure or a bound, in metres (radians for heading):

- **position**: what a robot's reported position is off from its true one. A slow localization bias
  (``loc_bias``, correlation time ``loc_bias_tau``), white noise on every report (``loc_noise``), and the
  error of the robot's measured cell centres (``calibration``, fixed per robot and cell). A bias that
  decorrelates within the confirmation dwell behaves as white noise.
- **heading**: the slow error of the reported heading (``heading``). A robot that steers its reported
  heading onto the bearing to its goal drives a pursuit curve: with a constant heading error ``d`` it
  stays at the angle ``d`` to its line of sight, so over a move of length ``L`` it strays at most
  ``L sin(d) exp(-d / tan(d))`` off the straight line (about ``L d / e`` for a small ``d``), and it
  never closes on its goal once ``d`` reaches 90 degrees.
- **controller**: ``tracking`` (how far off the straight line it drives with an exact heading, measured
  by ``scripts/tracking_error.py``) and ``goal_tolerance`` (how far short of a cell's centre it stops).

Bounds are taken at ``confidence`` sigmas (``gvdn_lab.facts.CONFIDENCE``). Plain numpy: the lab side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gvdn_lab.facts import CONFIDENCE, CONFIRM_DWELL


@dataclass(frozen=True)
class ErrorModel:
    """What makes a robot's true path differ from its plan (metres, radians, seconds)."""

    goal_tolerance: float
    """How far from a cell's centre a navigator may stop (nav2: the goal checker's ``xy_goal_tolerance``)."""
    tracking: float
    """How far off the straight line between cell centres a robot drives and stops with an exact heading."""
    loc_bias: float = 0.0
    """1-sigma per axis of the slowly drifting localization bias."""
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
    reengage_distance: float = math.inf
    """m a standing robot's reported position may drift from its goal before it drives back to it: one well
    inside the slow bias makes a standing robot follow its bias for as long as it stands."""
    confidence: float = CONFIDENCE
    tolerance_name: str = "goal tolerance"
    """How the goal tolerance is called where it is set (``nav2's xy_goal_tolerance``)."""

    def __post_init__(self) -> None:
        for name in ("goal_tolerance", "tracking", "loc_bias", "loc_noise", "calibration", "heading", "confidence"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"error model {name} must be a finite number >= 0, got {value!r}")
        for name in ("loc_bias_tau", "approach_speed", "control_dt"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"error model {name} must be a finite number > 0, got {value!r}")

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
    def white(self) -> float:
        """m per axis: the part of the position error that changes from one report to the next (white noise,
        and a bias that decorrelates within the confirmation dwell)."""
        fast = self.loc_bias if self.loc_bias_tau <= CONFIRM_DWELL else 0.0
        return math.hypot(self.loc_noise, fast)

    @property
    def slow(self) -> float:
        """m per axis: the part of the position error that drifts slowly (a long-lived bias)."""
        return self.loc_bias if self.loc_bias_tau > CONFIRM_DWELL else 0.0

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

    def swell(self, length: float) -> float:
        """m off its straight line a robot driving ``length`` m may be (tracking and heading drift, root-sum-square)."""
        return math.hypot(self.tracking, self.drift(length))

    @property
    def stop_swell(self) -> float:
        """m off the line of its approach a standing robot may be: tracking, and a stop on its tolerance
        circle at the heading error's angle."""
        return math.hypot(self.tracking, self.goal_tolerance * math.sin(min(self.heading_bound, math.pi / 2)))

    def path_sigma(self, length: float | None) -> float:
        """m: 1-sigma of how far a robot's true shell is off its planned path, driving ``length`` m (None:
        standing): the position error, the tracking as a ``confidence``-sigma bound and the heading's drift
        at 1 sigma."""
        off = self.drift(length, self.heading) if length is not None else \
            self.goal_tolerance * math.sin(min(self.heading, math.pi / 2))
        tracking = self.tracking / self.confidence if self.confidence > 0 else math.inf
        return math.sqrt(self.sigma ** 2 + tracking ** 2 + off ** 2)

    @property
    def follows_bias(self) -> bool:
        """Whether a standing robot drives back to its goal as its slow bias drifts (``reengage_distance`` well
        inside the bias): its true position then follows the bias for as long as it stands."""
        return self.slow > 0 and self.reengage_distance < self.confidence * self.slow

    def to_dict(self) -> dict[str, float | str | None]:
        """The model as plain JSON data (reports, schedules; an infinite distance is None)."""
        return {name: None if getattr(self, name) == math.inf else getattr(self, name)
                for name in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> ErrorModel:
        """``to_dict``'s inverse (a schedule's, checked against its schema first)."""
        values = dict(doc)
        if values.get("reengage_distance") is None:
            values["reengage_distance"] = math.inf
        return cls(**values)

