"""Disturbances in the loop: what makes real robots differ from the plan, drawn per trial from a seed.

``Disturbances`` holds the *ranges* (a named level or a TOML file); ``draw`` turns them into one
trial's ``TrialDisturbance`` (per-robot values) from a seed, so a trial depends on its seed alone.
Localization error is what the controller and the executor see; clearances and contacts are
always judged on the true pose. With every value at zero nothing is drawn and nothing changes.

TOML file (any subset of the fields; the rest keep the defaults of ``base``, default nominal)::

    base = "moderate"
    slowdown = 0.2          # each robot up to 20 % slower (linear and angular)
    latency = 1.0           # each command takes effect 0-1 s after it is sent
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.checkpoint import MAX_INPUT_BYTES, parse_toml, read_text_file
from gvdn.errors import GvdnError

# Plausible bounds (beyond them a run says nothing about a lab): fractions below 1, times in s, metres, rad.
_CAPS = {"slowdown": 1, "drop_rate": 1, "friction_loss": 1, "start_delay": 600.0, "latency": 60.0,
         "retry_timeout": 60.0, "loc_bias": 0.5, "loc_bias_tau": 3600.0, "loc_noise": 0.5, "yaw_noise": 1.0,
         "calibration_error": 0.2}
_FRACTIONS = {"slowdown", "drop_rate", "friction_loss"}


@dataclass(frozen=True)
class Disturbances:
    """Ranges of what can go wrong; each trial draws its values uniformly in them (``draw``)."""

    slowdown: float = 0.0
    """Each robot's top speeds (linear and angular) are scaled by 1 - U(0, slowdown)."""
    start_delay: float = 0.0
    """s: each robot's executor starts U(0, start_delay) late (skewed clocks, late bring-up)."""
    latency: float = 0.0
    """s: each goal takes effect U(0, latency) after it is sent (network, nav2 planning)."""
    drop_rate: float = 0.0
    """Probability that a goal is lost; the executor sends it again after ``retry_timeout``."""
    retry_timeout: float = 1.0
    """s: a goal not acknowledged within this is sent again."""
    loc_bias: float = 0.0
    """m: stationary std of the localization bias, an Ornstein-Uhlenbeck process per robot and axis."""
    loc_bias_tau: float = 5.0
    """s: correlation time of the localization bias."""
    loc_noise: float = 0.0
    """m: std of white noise on the reported position, every control tick."""
    yaw_noise: float = 0.0
    """rad: std of the reported heading's error (bias of the same time constant, plus equal white noise)."""
    friction_loss: float = 0.0
    """The floor's sliding friction under each robot's wheels is scaled by 1 - U(0, friction_loss)."""
    calibration_error: float = 0.0
    """m: std of the error of each robot's measured cell centres (per cell, per axis)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise GvdnError(f"disturbance {f.name} must be a finite number >= 0, got {value!r}")
        for name, cap in _CAPS.items():
            fraction = name in _FRACTIONS
            if getattr(self, name) > cap or (fraction and getattr(self, name) >= 1):
                raise GvdnError(f"disturbance {name} must be {'below' if fraction else 'at most'} {cap:g}, "
                                f"got {getattr(self, name)}")
        if self.retry_timeout <= 0 or self.loc_bias_tau <= 0:
            raise GvdnError("disturbance retry_timeout and loc_bias_tau must be > 0")

    @property
    def is_zero(self) -> bool:
        """Nothing disturbed: the rollout is exactly the ideal one."""
        return all(getattr(self, f.name) == 0 for f in fields(self) if f.name not in ("retry_timeout", "loc_bias_tau"))

    def to_dict(self) -> dict[str, float]:
        """The fields as plain data (reports, sweep records)."""
        return asdict(self)

    def draw(self, *, n_robots: int, n_cells: int, seed: int | Sequence[int]) -> TrialDisturbance:
        """One trial's values, from ``seed`` alone (an int or a sequence of ints for ``default_rng``)."""
        rng = np.random.default_rng(seed)
        n = n_robots
        return TrialDisturbance(
            ranges=self,
            speed_factor=1 - rng.uniform(0, self.slowdown, n),
            start_delay=rng.uniform(0, self.start_delay, n),
            friction_factor=1 - rng.uniform(0, self.friction_loss, n),
            calibration_offset=rng.normal(0, self.calibration_error, (n, n_cells, 2)) if self.calibration_error
            else np.zeros((n, n_cells, 2)),
            rng=rng,
        )


LEVELS: dict[str, Disturbances] = {
    "nominal": Disturbances(),
    # The lab on a good day: robots a little slower than spec, bring-up skew of a couple of seconds,
    # a responsive network, AMCL/SLAM localization within a few cm, a decent floor and tape-measure calibration.
    "moderate": Disturbances(slowdown=0.15, start_delay=2.0, latency=0.5, drop_rate=0.02, retry_timeout=1.0,
                             loc_bias=0.03, loc_noise=0.005, yaw_noise=0.01, friction_loss=0.2,
                             calibration_error=0.01),
    # A bad day: worn batteries, 5 s of skew, a congested Wi-Fi, poor localization, a dusty floor.
    "harsh": Disturbances(slowdown=0.30, start_delay=5.0, latency=2.0, drop_rate=0.05, retry_timeout=2.0,
                          loc_bias=0.05, loc_noise=0.01, yaw_noise=0.02, friction_loss=0.4,
                          calibration_error=0.02),
}


def load_disturbances(spec: str) -> Disturbances:
    """A named level (``nominal``, ``moderate``, ``harsh``) or a TOML file of fields (with an optional ``base``)."""
    if spec in LEVELS:
        return LEVELS[spec]
    path = Path(spec)
    if not path.suffix == ".toml" and not path.is_file():
        raise GvdnError(f"unknown disturbance level {spec!r}: use one of {sorted(LEVELS)} or a .toml file")
    text = read_text_file(path, what="disturbance file", max_bytes=MAX_INPUT_BYTES)  # a FIFO: one line, no wait
    doc: dict[str, Any] = parse_toml(text, what=f"disturbance file {path}")
    base = doc.pop("base", "nominal")
    if not isinstance(base, str) or base not in LEVELS:
        raise GvdnError(f"{path}: base must be one of {sorted(LEVELS)}, got {base!r}")
    known = {f.name for f in fields(Disturbances)}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise GvdnError(f"{path}: unknown disturbance field(s) {unknown}; expected some of {sorted(known)}")
    try:
        return replace(LEVELS[base], **doc)
    except GvdnError as exc:
        raise GvdnError(f"{path}: {exc}") from None


@dataclass
class TrialDisturbance:
    """One trial's drawn values (arrays per robot) and the generator for what is drawn as it runs
    (latencies, drops, localization error), so the trial depends only on its seed."""

    ranges: Disturbances
    speed_factor: np.ndarray
    """(n,) scale of each robot's top speeds."""
    start_delay: np.ndarray
    """(n,) s before each robot's executor starts."""
    friction_factor: np.ndarray
    """(n,) scale of the floor friction under each robot's wheels."""
    calibration_offset: np.ndarray
    """(n, C, 2) m added to each robot's measured centre of each open cell (``GridLayout.cell_centres`` order)."""
    rng: np.random.Generator

    def __post_init__(self) -> None:
        n, r = len(self.speed_factor), self.ranges
        # the localization bias starts in its stationary distribution
        self.bias = np.array([r.loc_bias, r.loc_bias, r.yaw_noise]) * self.rng.standard_normal((n, 3))

    def command(self) -> tuple[float, bool]:
        """A goal is sent: (its latency in s, whether it is lost)."""
        r = self.ranges
        latency = float(self.rng.uniform(0, r.latency)) if r.latency else 0.0
        lost = bool(self.rng.random() < r.drop_rate) if r.drop_rate else False
        return latency, lost

    def observe(self, poses: np.ndarray, dt: float) -> np.ndarray:
        """The poses (n, 3) the robots report after ``dt`` s: true poses plus bias and noise."""
        r = self.ranges
        if not (r.loc_bias or r.loc_noise or r.yaw_noise):
            return poses
        n = len(poses)
        sigma = np.array([r.loc_bias, r.loc_bias, r.yaw_noise])
        decay = math.exp(-dt / r.loc_bias_tau)
        self.bias = self.bias * decay + sigma * math.sqrt(1 - decay * decay) * self.rng.standard_normal((n, 3))
        noise = np.array([r.loc_noise, r.loc_noise, r.yaw_noise]) * self.rng.standard_normal((n, 3))
        return poses + self.bias + noise

    def summary(self) -> dict[str, Any]:
        """The drawn per-robot values, for the report."""
        return {"speed_factor": self.speed_factor.round(4).tolist(), "start_delay": self.start_delay.round(3).tolist(),
                "friction_factor": self.friction_factor.round(4).tolist(),
                "calibration_error_max": float(np.abs(self.calibration_offset).max(initial=0.0))}
