"""VDN / G-VDN training, batched: R independent runs (seeds and networks) in one process.

One training iteration (per run, as in the paper), ``BatchTrainer.train_episode``:

1. play an episode with epsilon-greedy agents and store its transitions (``gvdn.acting``);
2. after ``warmup_episodes``, set the episode's learning rate and do ``updates_per_episode``
   G-VDN updates on ``batch_size`` sampled transitions each (``gvdn.learner``: the update,
   written as its equation);
3. copy the targets on schedule, and every ``test_every`` episodes play one greedy test episode.

Each run has its own agents' MLPs, replay memory, exploration and random streams. The runs
only share tensors so that one batched matmul serves them all; every reduction is per run,
so a run's results do not depend on the rest of the batch (a test checks it). The state that
a checkpoint holds is checked by ``gvdn.trainer_state``.

Three default deviations, each one config flag (docs/trainer-defaults.md: the evidence): the
sums run over agents not yet on their goal (``mask_done``), the target values the online nets'
choice (``double_q``), and the learning rate decays linearly to ``lr_end``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from gvdn.acting import exploration_draws, play_episode
from gvdn.buffer import ReplayBuffer
from gvdn.config import TrainConfig
from gvdn.errors import GvdnError
from gvdn.evaluate import Rollout, greedy_rollout
from gvdn.learner import Learner
from gvdn.mlp import LAYERS, init_agent_params
from gvdn.qnets import pad_last
from gvdn.relational import RelationalNetwork
from gvdn.switch import N_ACTIONS, VecSwitch, obs_dim
from gvdn.trainer_state import STREAMS, checkpoint_episode, restore_rngs, rng_states, validate_state

PER_RUN_METRICS = ("train_rewards", "train_steps", "loss", "test_rewards")
"""The ``metrics`` arrays with a leading run axis (the others, epsilon and test episodes, are shared)."""


@dataclass(frozen=True)
class Run:
    """One independent training run: a relational network and a seed."""

    network: RelationalNetwork
    seed: int


def memory_needed(config: TrainConfig, n_runs: int, n_agents: int) -> int:
    """Bytes a batch holds, roughly: five copies of every net (online, target, gradient, Adam's two
    moments), one update round's activations, replay memory and metrics."""
    d, h, nets = obs_dim(clock=config.clock, full_observable=config.full_observable, n_agents=n_agents), \
        config.hidden, n_runs * n_agents
    per_net = d * h + h + h * h + h + h * N_ACTIONS + 64
    rows = config.updates_per_episode * config.batch_size
    activations = nets * rows * (2 * d + 4 * h + 3 * N_ACTIONS)
    replay = n_runs * config.buffer_size * (7 * n_agents + 5)
    metrics = n_runs * config.episodes * (4 * n_agents + 6)
    return 4 * (5 * nets * per_net + activations) + replay + metrics


def check_memory(config: TrainConfig, n_runs: int, n_agents: int) -> None:
    """Refuse a batch that needs more memory than the machine has (before anything is built for it)."""
    needed, available = memory_needed(config, n_runs, n_agents), _physical_memory()
    if available is not None and needed > available:
        raise GvdnError(f"{n_runs} run(s) of this config need about {needed / 2**30:.1f} GiB of memory, more "
                        f"than this machine's {available / 2**30:.1f} GiB: train fewer runs at once, or lower "
                        "--hidden, --buffer-size, --batch-size or --episodes")


def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def run_rngs(seed: int) -> dict[str, np.random.Generator]:
    """A run's private random streams (init, explore, sample), derived from its seed only."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.Generator(np.random.PCG64(child)) for name, child in zip(STREAMS, children, strict=True)}


class TrainingDiverged(GvdnError):
    """A loss or weight became NaN or infinite; ``episode`` is the (1-based) episode where it happened.
    The trainer's state is then unusable: nothing of it should be saved."""

    def __init__(self, message: str, *, episode: int) -> None:
        super().__init__(message)
        self.episode = episode


class BatchTrainer:
    """Trains ``runs`` (all with the same agent count) for ``config.episodes`` episodes each.

    Its parts: ``env`` (R games), ``buffer`` (R replay memories), ``learner`` (the nets, their
    targets, Adam and the update), ``rngs`` (each run's streams) and ``metrics``.
    """

    def __init__(self, config: TrainConfig, runs: Sequence[Run]) -> None:
        if not runs:
            raise GvdnError("nothing to train: no runs")
        n_agents = runs[0].network.n_agents
        if any(r.network.n_agents != n_agents for r in runs):
            raise GvdnError("all runs of a batch must have the same number of agents")
        check_memory(config, len(runs), n_agents)
        torch.set_num_threads(config.threads)
        torch.set_flush_denormal(True)  # Adam's moments decay into denormals and halve the speed otherwise
        self.config, self.runs = config, list(runs)
        self.n_runs, self.n_agents = len(runs), n_agents
        self.obs_dim = obs_dim(clock=config.clock, full_observable=config.full_observable, n_agents=n_agents)
        self.rngs = [run_rngs(r.seed) for r in runs]
        per_agent = [
            init_agent_params(rngs["init"], obs_dim=self.obs_dim, hidden=config.hidden, n_actions=N_ACTIONS)
            for rngs in self.rngs
            for _ in range(n_agents)
        ]
        stacked = {k: np.stack([p[k] for p in per_agent]) for k in LAYERS}
        stacked["b3"] = pad_last(stacked["b3"])
        team_weights = torch.tensor(np.stack([r.network.team_weights for r in runs]), dtype=torch.float32)
        self.learner = Learner(config, {k: torch.tensor(v) for k, v in stacked.items()}, team_weights)
        self.env = VecSwitch(self.n_runs, n_agents=n_agents, **config.options.to_dict())
        self.buffer = ReplayBuffer(self.n_runs, config.buffer_size, n_agents)
        self.episode = 0
        n_tests = config.episodes // config.test_every
        self.metrics = {
            "train_rewards": np.zeros((self.n_runs, config.episodes, n_agents), dtype=np.float32),
            "train_steps": np.zeros((self.n_runs, config.episodes), dtype=np.int16),
            "epsilon": np.zeros(config.episodes, dtype=np.float32),
            "loss": np.zeros((self.n_runs, config.episodes), dtype=np.float32),
            "test_episodes": (np.arange(n_tests) + 1) * config.test_every,
            "test_rewards": np.zeros((self.n_runs, n_tests, n_agents), dtype=np.float32),
        }

    def greedy_actions(self, obs: np.ndarray) -> np.ndarray:
        """Each agent's greedy action from its own observation: obs (R, N, d) -> (R, N)."""
        return self.learner.greedy_actions(obs)

    def greedy_episode(self) -> Rollout:
        """One greedy episode of every run (a deterministic game, so one episode says it all)."""
        return greedy_rollout(self.greedy_actions, n_envs=self.n_runs, n_agents=self.n_agents,
                              options=self.config.options)

    # ---- the loop -----------------------------------------------------------------

    def train_episode(self) -> None:
        """One iteration of every run: episode, updates, target copy, maybe a test."""
        cfg, e = self.config, self.episode
        epsilon = cfg.epsilon(e)
        self.metrics["epsilon"][e] = epsilon
        explore, random_actions = exploration_draws([r["explore"] for r in self.rngs], epsilon=epsilon,
                                                    max_steps=cfg.max_steps, n_agents=self.n_agents,
                                                    joint=cfg.joint_exploration)
        totals = play_episode(self.env, self.buffer, self.greedy_actions, explore=explore,
                              random_actions=random_actions)
        self.metrics["train_rewards"][:, e] = totals
        self.metrics["train_steps"][:, e] = self.env.steps
        if e >= cfg.warmup_episodes and cfg.updates_per_episode:
            self.learner.set_learning_rate(cfg.learning_rate(e))
            batch = self.buffer.gather(self.buffer.sample_indices(
                [r["sample"] for r in self.rngs], (cfg.updates_per_episode * cfg.batch_size,)))
            losses = self.learner.update(batch)
            self.metrics["loss"][:, e] = losses
            self._check_finite(e, losses)
        if cfg.copies_target_after(e):
            self.learner.copy_target()
        if (e + 1) % cfg.test_every == 0:
            self.metrics["test_rewards"][:, (e + 1) // cfg.test_every - 1] = self.greedy_episode().totals
        self.episode += 1

    def _check_finite(self, episode: int, losses: np.ndarray) -> None:
        """Raise ``TrainingDiverged`` if a run's loss or weights are no longer finite (cheap: the
        weights are small next to one update round's activations)."""
        bad = ~np.isfinite(losses)
        for p in self.learner.params.values():
            bad |= ~torch.isfinite(p.reshape(self.n_runs, -1)).all(dim=1).numpy()
        if bad.any():
            runs = ", ".join(str(k) for k in np.flatnonzero(bad)[:10])
            raise TrainingDiverged(f"training diverged at episode {episode + 1}: non-finite loss or weights in "
                                   f"run(s) {runs} (lower --lr, set --grad-clip, or shrink --step-cost)",
                                   episode=episode + 1)

    @property
    def done(self) -> bool:
        return self.episode >= self.config.episodes

    def train(self, *, until: int | None = None, callback: Callable[[BatchTrainer], None] | None = None) -> None:
        """Train to ``until`` episodes (default: the end), calling ``callback`` after each."""
        stop = self.config.episodes if until is None else min(until, self.config.episodes)
        while self.episode < stop:
            self.train_episode()
            if callback is not None:
                callback(self)

    # ---- state for checkpoints ------------------------------------------------------

    def state(self) -> dict[str, np.ndarray | dict]:
        """Everything needed to continue bit-identically: arrays plus JSON-able RNG states."""
        arrays = self.learner.state() | self.buffer.state() | {f"metrics/{k}": v for k, v in self.metrics.items()}
        return {"arrays": arrays, "rng_states": rng_states(self.rngs), "episode": self.episode}

    def validate_state(self, state: dict) -> None:
        """Check a saved state field by field before it is trusted (``gvdn.trainer_state``)."""
        validate_state(state, config=self.config, current=self.state()["arrays"], n_runs=self.n_runs)

    def load_state(self, state: dict) -> None:
        """Restore what ``state()`` returned, so training continues bit-identically.

        The state is validated first; a bad one raises ``GvdnError`` and leaves the trainer as it was.
        """
        self.validate_state(state)
        arrays = state["arrays"]
        self.learner.load_state(arrays)
        self.buffer.load_state(arrays)
        for k in self.metrics:
            self.metrics[k][...] = arrays[f"metrics/{k}"]
        restore_rngs(self.rngs, state["rng_states"])
        self.episode = checkpoint_episode(state["episode"], self.config)

    def agent_params(self, run: int) -> dict[str, np.ndarray]:
        """Run ``run``'s trained MLPs, each array with a leading agent axis (N, ...)."""
        sl = slice(run * self.n_agents, (run + 1) * self.n_agents)
        params = {k: self.learner.params[k][sl].numpy().copy() for k in LAYERS}
        params["b3"] = params["b3"][..., : params["w3"].shape[-1]].copy()
        return params
