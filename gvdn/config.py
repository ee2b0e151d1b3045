"""The trainer's one frozen config: the paper's hyper-parameters plus the choices it leaves open."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from gvdn.errors import GvdnError
from gvdn.switch import DEFAULT_OPTIONS, SwitchOptions

FLOAT32_MAX = 3.4028234663852886e38
_SWITCH_OPTIONS = {f.name for f in dataclasses.fields(SwitchOptions)}


def as_int(value: Any, what: str) -> int:
    """``value`` as an int: ints and integral floats (``800.0``, as JSON tools may write them) pass,
    anything else (``800.5``, ``true``, ``"800"``, NaN) raises ``GvdnError`` naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise GvdnError(f"{what} must be an integer, got {value!r:.60}")
    if isinstance(value, float | np.floating) and not (math.isfinite(value) and float(value).is_integer()):
        raise GvdnError(f"{what} must be an integer, got {value!r}")
    return int(value)


def as_float(value: Any, what: str) -> float:
    """``value`` as a float: ints and floats pass, booleans, strings and the like raise ``GvdnError``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise GvdnError(f"{what} must be a number, got {value!r:.60}")
    return float(value)


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters shared by every run of a batch (one run = one network and one seed)."""

    episodes: int = 6000
    """Training episodes per run (the paper does not say; docs/trainer-defaults.md)."""
    lr: float = 1e-3
    """Adam learning rate (paper: 0.001)."""
    lr_end: float | None = 1e-5
    """Learning rate reached at the last episode by linear decay from ``lr``; None = constant (the
    paper). A deviation, on by default: with a constant rate the final greedy policy still
    oscillates (fig2c: a seed's follower fails in the last test although its last ten average 3.0),
    and at 1e-4 a fig2i seed still collapsed in its last 200 episodes (docs/trainer-defaults.md)."""
    gamma: float = 0.99
    """Discount factor (paper: 0.99)."""
    batch_size: int = 32
    """Transitions per update (paper: b = 32)."""
    buffer_size: int = 50_000
    """Replay memory capacity in transitions, oldest replaced first (paper: 50k)."""
    updates_per_episode: int = 10
    """Gradient updates after each generated episode (paper: m = 10)."""
    hidden: int = 128
    """Width of both hidden layers of each agent's MLP (paper: 128)."""
    target_period: int = 20
    """Episodes between target-network copies (paper: 200; minimal-marl: 20)."""
    target_rule: Literal["every", "except"] = "every"
    """``every``: copy when the episode count is a multiple of the period (the paper's words);
    ``except``: copy after every episode *except* those multiples (minimal-marl's
    ``if episode_i % interval:``, i.e. almost every episode)."""
    eps_start: float = 1.0
    """Initial exploration rate (minimal-marl: 0.9)."""
    eps_end: float = 0.05
    """Exploration floor after the decay (minimal-marl: 0.1)."""
    eps_decay_fraction: float = 0.4
    """Fraction of the episodes over which epsilon decays linearly (minimal-marl: 0.6)."""
    joint_exploration: bool = False
    """Explore all agents of a run together (minimal-marl's mask) instead of each agent independently."""
    warmup_episodes: int = 0
    """Episodes generated before the first update (minimal-marl: 2000 transitions, about 40 episodes)."""
    loss: Literal["mse", "huber"] = "mse"
    """Squared TD error (paper) or Huber / smooth-L1 (minimal-marl)."""
    grad_clip: float | None = None
    """Clip each run's gradient norm (minimal-marl: 5); None = off (paper)."""
    double_q: bool = True
    """Double Q-learning targets: the online nets pick ``a'``, the targets value it. Not in the
    paper (a deviation, on by default): without it the followers of 3- and 4-agent teams wait too
    long or never arrive (docs/trainer-defaults.md)."""
    mask_done: bool = True
    """Leave agents already on their goal out of ``Q_tot`` and of the target. Not in the paper (a
    deviation, on by default): a done agent's future reward is exactly 0, yet plain VDN adds its
    ``max_a Q_i``, a max over five estimates of one value, biased upwards at every step."""
    test_every: int = 50
    """Episodes between greedy test episodes (paper: 50)."""
    clock: bool = DEFAULT_OPTIONS.clock
    """Observe ``step/max_steps`` (needed to time a wait). Without it the step-limit transition is
    still terminal (as in minimal-marl), although the observation cannot tell it apart."""
    full_observable: bool = True
    """Each agent observes every agent's position (ma-gym's Switch*-v1; the paper's Q_i(s, a_i)).
    With own-position observations G-VDN does not steer the crossing order (docs/trainer-defaults.md)."""
    step_cost: float = DEFAULT_OPTIONS.step_cost
    """Reward per step away from the goal."""
    max_steps: int = DEFAULT_OPTIONS.max_steps
    """Episode step limit."""
    threads: int = 1
    """torch intra-op threads, set for the whole process (reproducible for a fixed thread count)."""

    def __post_init__(self) -> None:
        hints = {"int": as_int, "float": as_float, "float | None": as_float}
        for name, value in self.options.to_dict().items():  # Switch's options: checked by SwitchOptions only
            object.__setattr__(self, name, value)
        for f in dataclasses.fields(self):
            if f.name in _SWITCH_OPTIONS:
                continue
            value = getattr(self, f.name)
            flag = f.name.replace("_", "-")
            if f.type == "bool":
                if not isinstance(value, bool | np.bool_):
                    raise GvdnError(f"{flag} must be true or false, got {value!r:.60}")
                object.__setattr__(self, f.name, bool(value))
            elif f.type in hints and not (value is None and f.type == "float | None"):
                object.__setattr__(self, f.name, hints[f.type](value, flag))
        positive = ("episodes", "batch_size", "buffer_size", "hidden", "target_period", "test_every", "threads")
        for name in positive:
            if getattr(self, name) < 1:
                raise GvdnError(f"{name.replace('_', '-')} must be a positive integer, got {getattr(self, name)}")
        if self.updates_per_episode < 0 or self.warmup_episodes < 0:
            raise GvdnError("updates-per-episode and warmup-episodes must be >= 0")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise GvdnError(f"lr must be positive, got {self.lr}")
        if self.lr_end is not None and not (self.lr_end > 0 and math.isfinite(self.lr_end)):
            raise GvdnError(f"lr-end must be positive, got {self.lr_end}")
        if not 0 <= self.gamma <= 1:
            raise GvdnError(f"gamma must lie in [0, 1], got {self.gamma}")
        for name in ("eps_start", "eps_end", "eps_decay_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise GvdnError(f"{name.replace('_', '-')} must lie in [0, 1], got {getattr(self, name)}")
        if self.target_rule not in ("every", "except"):
            raise GvdnError(f"target-rule must be 'every' or 'except', got {self.target_rule!r}")
        if self.loss not in ("mse", "huber"):
            raise GvdnError(f"loss must be 'mse' or 'huber', got {self.loss!r}")
        # training runs in float32: a team return (up to 4 agents x weight 4 x max_steps steps) must fit it
        limit = FLOAT32_MAX / (16 * self.max_steps)
        if abs(self.step_cost) > limit:
            raise GvdnError(f"step-cost must lie within +-{limit:.3g} (training is float32 and a team return of "
                            f"{self.max_steps} steps must fit it), got {self.step_cost}")
        for name in ("lr", "lr_end", "grad_clip"):
            value = getattr(self, name)
            if value is not None and value > FLOAT32_MAX:
                raise GvdnError(f"{name.replace('_', '-')} must be at most {FLOAT32_MAX:.3g} (float32), got {value}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise GvdnError(f"grad-clip must be positive, got {self.grad_clip}")

    def epsilon(self, episode: int) -> float:
        """Exploration rate of episode ``episode`` (0-based): linear decay, then the floor."""
        decay = self.eps_decay_fraction * self.episodes
        if decay <= 0:
            return self.eps_end
        frac = min(episode / decay, 1.0)
        return self.eps_start + (self.eps_end - self.eps_start) * frac

    def learning_rate(self, episode: int) -> float:
        """Adam's learning rate for the updates after episode ``episode`` (0-based)."""
        if self.lr_end is None:
            return self.lr
        return self.lr + (self.lr_end - self.lr) * episode / max(self.episodes - 1, 1)

    def copies_target_after(self, episode: int) -> bool:
        """Whether the target networks are copied after episode ``episode`` (0-based, as minimal-marl)."""
        if self.target_rule == "every":
            return (episode + 1) % self.target_period == 0
        return episode % self.target_period != 0

    @property
    def options(self) -> SwitchOptions:
        """The game these runs train in (its fields here are flat, one CLI flag each)."""
        return SwitchOptions(clock=self.clock, full_observable=self.full_observable, step_cost=self.step_cost,
                             max_steps=self.max_steps)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise GvdnError(f"unknown config keys: {', '.join(sorted(unknown))}")
        return cls(**data)
