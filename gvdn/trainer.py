"""VDN / G-VDN, batched: R independent runs (seeds and networks) trained in one process.

Each run has its own agents' MLPs, replay memory, exploration and random streams. The
runs only share tensors so that one batched matmul serves them all; every reduction is
per run, so a run's results do not depend on the rest of the batch (a test checks it).

One training iteration (per run, as in the paper): generate an episode with
epsilon-greedy agents, store its transitions, do ``updates_per_episode`` updates on
``batch_size`` sampled transitions minimizing the TD error of
``Q_tot = sum_i Q_i(o_i, a_i)`` against ``r_team + gamma * sum_i max_a Q_i^target(o_i', a)``
(masked at episode end), copy the targets on schedule, and every ``test_every``
episodes play one greedy test episode.

Three default deviations, each one config flag (README: the evidence): the sums run over
agents not yet on their goal (``mask_done``), the target values the online nets' choice
(``double_q``), and the learning rate decays linearly to ``lr_end``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from gvdn.buffer import ReplayBuffer
from gvdn.config import TrainConfig, as_int
from gvdn.errors import GvdnError
from gvdn.evaluate import Rollout, greedy_rollout
from gvdn.mlp import LAYERS, init_agent_params
from gvdn.qnets import backward, forward, pad_last, q_values
from gvdn.relational import RelationalNetwork
from gvdn.switch import GOAL_CELLS, N_ACTIONS, N_CELLS, VecSwitch, obs_dim, observation

_STREAMS = ("init", "explore", "sample")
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
    children = np.random.SeedSequence(seed).spawn(len(_STREAMS))
    return {name: np.random.Generator(np.random.PCG64(child)) for name, child in zip(_STREAMS, children, strict=True)}


class TrainingDiverged(GvdnError):
    """A loss or weight became NaN or infinite; ``episode`` is the (1-based) episode where it happened.
    The trainer's state is then unusable: nothing of it should be saved."""

    def __init__(self, message: str, *, episode: int) -> None:
        super().__init__(message)
        self.episode = episode


def checkpoint_episode(value: object, config: TrainConfig) -> int:
    """A saved episode count, checked: a whole number in ``0..config.episodes``."""
    episode = as_int(value, "episode")
    if not 0 <= episode <= config.episodes:
        raise GvdnError(f"episode must lie in 0..{config.episodes}, got {episode}")
    return episode


class BatchTrainer:
    """Trains ``runs`` (all with the same agent count) for ``config.episodes`` episodes each."""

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
        self.params = {k: torch.tensor(v) for k, v in stacked.items()}  # gradients are computed by hand (qnets)
        self.target = {k: v.clone() for k, v in self.params.items()}
        self._refresh_target_table()
        self.optimizer = torch.optim.Adam(self.params.values(), lr=config.lr, fused=True)
        self.team_weights = torch.tensor(np.stack([r.network.team_weights for r in runs]), dtype=torch.float32)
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

    # ---- acting -------------------------------------------------------------------

    def greedy_actions(self, obs: np.ndarray) -> np.ndarray:
        """Each agent's greedy action from its own observation: obs (R, N, d) -> (R, N)."""
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)).reshape(-1, 1, self.obs_dim)
        q = q_values(self.params, x)
        return q.argmax(dim=-1).reshape(self.n_runs, self.n_agents).numpy()

    def _exploration(self, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
        """Per run, per step, per agent: whether to explore and the random action, (R, T, N) each."""
        shape = (self.config.max_steps, 1 if self.config.joint_exploration else self.n_agents)
        explore, actions = [], []
        for rngs in self.rngs:
            explore.append(np.broadcast_to(rngs["explore"].random(shape) < epsilon, (shape[0], self.n_agents)))
            actions.append(rngs["explore"].integers(0, N_ACTIONS, size=(shape[0], self.n_agents)))
        return np.stack(explore), np.stack(actions)

    def _generate_episode(self, epsilon: float) -> None:
        env, buf, runs = self.env, self.buffer, np.arange(self.n_runs)
        explore, random_actions = self._exploration(epsilon)
        obs = env.reset()
        total = np.zeros((self.n_runs, self.n_agents))
        t = 0
        while not env.finished.all():
            live = runs[~env.finished]
            actions = np.where(explore[:, t], random_actions[:, t], self.greedy_actions(obs))
            cells, steps = env.cells.copy(), env.steps.copy()
            obs, rewards, _, _ = env.step(actions)
            total += rewards
            buf.add(live, cells=cells[live], steps=steps[live], actions=actions[live], rewards=rewards[live],
                    next_cells=env.cells[live], next_steps=env.steps[live], terminal=env.finished[live])
            t += 1
        self.metrics["train_rewards"][:, self.episode] = total
        self.metrics["train_steps"][:, self.episode] = env.steps

    # ---- learning -----------------------------------------------------------------

    def _stacked_obs(self, cells: np.ndarray, steps: np.ndarray) -> torch.Tensor:
        """cells (R, K, N), steps (R, K) -> observations stacked per agent net: (R*N, K, d)."""
        obs = observation(cells, steps, clock=self.config.clock, full_observable=self.config.full_observable,
                          max_steps=self.config.max_steps)  # (R, K, N, d)
        obs = np.ascontiguousarray(obs.transpose(0, 2, 1, 3)).reshape(self.n_runs * self.n_agents, -1, self.obs_dim)
        return torch.from_numpy(obs)

    def _live_masks(self, cells: np.ndarray) -> torch.Tensor:
        """Per agent net and transition: 0 where ``mask_done`` leaves the agent out, else 1.

        cells (R, K, N) -> (R*N, K). An agent is on its goal exactly when it is done (arriving ends it).
        """
        live = cells != GOAL_CELLS[: self.n_agents] if self.config.mask_done else np.ones(cells.shape, dtype=bool)
        per_net = np.ascontiguousarray(live.transpose(0, 2, 1)).reshape(self.n_runs * self.n_agents, -1)
        return torch.from_numpy(per_net).float()

    def _update(self) -> np.ndarray:
        """``updates_per_episode`` gradient steps of G-VDN; returns each run's mean loss (R,).

        Per run, on a minibatch of transitions (s, a, r, s'), with ``live`` masking done agents:

            r_team = team_reward(r)                                   sum_j c_j r_j
            y      = td_target(r_team, s')                            r_team + gamma (1 - end) Q_tot^target(s')
            Q_tot  = mix(Q_i(o_i, a_i), live(s))                      the VDN mixer: sum_i live_i Q_i
            loss   = mean (Q_tot - y)^2                               (or Huber)

        The gradient of the loss goes back through the mixer to each agent's taken action (``backward``).
        """
        cfg, R, N = self.config, self.n_runs, self.n_agents
        m, B = cfg.updates_per_episode, cfg.batch_size
        batch = self.buffer.gather(self.buffer.sample_indices([r["sample"] for r in self.rngs], (m * B,)))
        x = self._stacked_obs(batch["cells"], batch["steps"])  # (P, m*B, d)
        actions = torch.from_numpy(batch["actions"].astype(np.int64).transpose(0, 2, 1).reshape(R * N, m * B, 1))
        r_team = self._team_rewards(torch.from_numpy(batch["rewards"]))  # (R, m*B)
        not_end = torch.from_numpy(~batch["terminal"]).float()
        live, live_next = self._live_masks(batch["cells"]), self._live_masks(batch["next_cells"])
        # next observations only where a forward pass needs them: double Q, or no target table
        x_next = (self._stacked_obs(batch["next_cells"], batch["next_steps"])
                  if cfg.double_q or self._target_table is None else None)
        q_next_all = self._target_q(batch["next_cells"], batch["next_steps"], x_next)  # (P, m*B, A): fixed here
        if not cfg.double_q:  # the target's own argmax: the same for every update of this episode
            q_target_tot = self._mix(q_next_all.amax(dim=-1), live_next)
        losses = torch.zeros(R)
        for u in range(m):
            sl = slice(u * B, (u + 1) * B)
            if cfg.double_q:  # the online net picks the action, the target values it
                best = q_values(self.params, x_next[:, sl]).argmax(dim=-1, keepdim=True)
                q_target_u = self._mix(q_next_all[:, sl].gather(-1, best).squeeze(-1), live_next[:, sl])
            else:
                q_target_u = q_target_tot[:, sl]
            y = self._td_target(r_team[:, sl], not_end[:, sl], q_target_u)
            act = forward(self.params, x[:, sl])
            q_tot = self._mix(act.q.gather(-1, actions[:, sl]).squeeze(-1), live[:, sl])
            per_run, d_q_tot = self._loss(q_tot, y)
            # runs share no parameter, so each agent net gets its own run's gradient, through the mixer
            d_q_taken = d_q_tot.repeat_interleave(N, dim=0) * live[:, sl]  # (P, B)
            dq = torch.zeros_like(act.q).scatter_(-1, actions[:, sl], d_q_taken.unsqueeze(-1))
            for k, grad in backward(self.params, act, dq).items():
                self.params[k].grad = grad
            if cfg.grad_clip is not None:
                self._clip_per_run(cfg.grad_clip)
            self.optimizer.step()
            losses += per_run
        return (losses / max(m, 1)).numpy()

    def _mix(self, q: torch.Tensor, live: torch.Tensor) -> torch.Tensor:
        """The VDN mixer: per run, the sum over its live agents. q, live (P, K) per agent net -> (R, K)."""
        return (q * live).reshape(self.n_runs, self.n_agents, -1).sum(dim=1)

    def _td_target(self, r_team: torch.Tensor, not_end: torch.Tensor, q_target_tot: torch.Tensor) -> torch.Tensor:
        """y = r_team + gamma (1 - end) Q_tot^target(s'), each (R, B)."""
        return r_team + self.config.gamma * not_end * q_target_tot

    def _loss(self, q_tot: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each run's mean loss (R,) and its gradient with respect to q_tot (R, B): MSE, or Huber (delta 1)."""
        err, B = q_tot - y, q_tot.shape[1]
        if self.config.loss == "mse":
            return err.square().mean(dim=1), err * (2.0 / B)
        per_run = torch.nn.functional.huber_loss(q_tot, y, reduction="none", delta=1.0).mean(dim=1)
        return per_run, err.clamp(-1.0, 1.0) / B

    def _team_rewards(self, rewards: torch.Tensor) -> torch.Tensor:
        """``sum_j c_j r_j`` per transition: rewards (R, K, N) -> (R, K).

        Summed agent by agent in a fixed order: an ``einsum`` picks its kernel by the batch's
        shape, and with four agents a different summation order changes the last bit.
        """
        total = torch.zeros(rewards.shape[:2])
        for j in range(self.n_agents):
            total += rewards[..., j] * self.team_weights[:, j : j + 1]
        return total

    def _target_q(self, cells: np.ndarray, steps: np.ndarray, x: torch.Tensor | None) -> torch.Tensor:
        """Target networks' Q-values at the sampled next states: cells (R, K, N), steps (R, K) -> (P, K, A).

        With own-position observations there are only ``21 x (max_steps + 1)`` distinct
        observations, so when the targets are copied rarely enough, a table of every one
        (computed once per copy) is cheaper than a forward pass per update, and exact.
        Without a table, ``x`` (the stacked observations of those states) is evaluated.
        """
        if self._target_table is None:
            return q_values(self.target, x)
        rows = torch.from_numpy(cells.astype(np.int64) * (self.config.max_steps + 1) + steps[..., None])  # (R, K, N)
        rows = rows.permute(0, 2, 1).reshape(self.n_runs * self.n_agents, -1, 1)
        return self._target_table.gather(1, rows.expand(-1, -1, N_ACTIONS))

    def _tabulates_target(self) -> bool:
        cfg = self.config
        if cfg.full_observable or cfg.target_rule != "every":
            return False
        return N_CELLS * (cfg.max_steps + 1) < cfg.target_period * cfg.updates_per_episode * cfg.batch_size

    def _refresh_target_table(self) -> None:
        """Recompute the target's Q-table (P, rows, A) after the targets changed (if tabulating)."""
        if not self._tabulates_target():
            self._target_table = None
            return
        T = self.config.max_steps + 1
        cells, steps = np.repeat(np.arange(N_CELLS), T)[:, None], np.tile(np.arange(T), N_CELLS)
        obs = observation(cells, steps, clock=self.config.clock, full_observable=False, max_steps=self.config.max_steps)
        x = torch.from_numpy(np.ascontiguousarray(obs[:, 0], dtype=np.float32))
        self._target_table = q_values(self.target, x.expand(self.n_runs * self.n_agents, -1, -1))

    def _clip_per_run(self, max_norm: float) -> None:
        grads = [p.grad.reshape(self.n_runs, -1) for p in self.params.values()]
        norm = torch.sqrt(sum(g.square().sum(dim=1) for g in grads))
        scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
        for p in self.params.values():
            p.grad.mul_(scale.repeat_interleave(self.n_agents).reshape((-1,) + (1,) * (p.dim() - 1)))

    def _copy_target(self) -> None:
        for k, v in self.params.items():
            self.target[k].copy_(v)
        self._refresh_target_table()

    # ---- evaluation ---------------------------------------------------------------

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
        self._generate_episode(epsilon)
        if e >= cfg.warmup_episodes and cfg.updates_per_episode:
            for group in self.optimizer.param_groups:
                group["lr"] = cfg.learning_rate(e)
            losses = self._update()
            self.metrics["loss"][:, e] = losses
            self._check_finite(e, losses)
        if cfg.copies_target_after(e):
            self._copy_target()
        if (e + 1) % cfg.test_every == 0:
            self.metrics["test_rewards"][:, (e + 1) // cfg.test_every - 1] = self.greedy_episode().totals
        self.episode += 1

    def _check_finite(self, episode: int, losses: np.ndarray) -> None:
        """Raise ``TrainingDiverged`` if a run's loss or weights are no longer finite (cheap: the
        weights are small next to one update round's activations)."""
        bad = ~np.isfinite(losses)
        for p in self.params.values():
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
        arrays: dict[str, np.ndarray] = {}
        for k in LAYERS:
            arrays[f"params/{k}"] = self.params[k].numpy().copy()
            arrays[f"target/{k}"] = self.target[k].numpy().copy()
            st = self.optimizer.state.get(self.params[k], {})
            if st:
                arrays[f"adam/{k}/exp_avg"] = st["exp_avg"].numpy().copy()
                arrays[f"adam/{k}/exp_avg_sq"] = st["exp_avg_sq"].numpy().copy()
                arrays[f"adam/{k}/step"] = np.asarray(st["step"].item(), dtype=np.float64)
        arrays.update(self.buffer.state())
        arrays.update({f"metrics/{k}": v for k, v in self.metrics.items()})
        rng_states = [{name: g.bit_generator.state for name, g in rngs.items()} for rngs in self.rngs]
        return {"arrays": arrays, "rng_states": rng_states, "episode": self.episode}

    def _expected_arrays(self, arrays: dict[str, np.ndarray]) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
        """Every array ``load_state`` needs, with its dtype and shape (Adam's only where ``arrays`` has them)."""
        expected = {name: (a.dtype, a.shape) for name, a in self.state()["arrays"].items()
                    if not name.startswith("adam/")}
        for k in LAYERS:
            keys = [f"adam/{k}/exp_avg", f"adam/{k}/exp_avg_sq", f"adam/{k}/step"]
            if any(key in arrays for key in keys):
                shape = tuple(self.params[k].shape)
                expected |= {keys[0]: (np.dtype(np.float32), shape), keys[1]: (np.dtype(np.float32), shape),
                             keys[2]: (np.dtype(np.float64), ())}
        return expected

    def validate_state(self, state: dict) -> None:
        """Check a saved state field by field (presence, dtype, shape, range, finiteness) before it is
        trusted: ``GvdnError`` naming the first bad field, so a doctored checkpoint fails at load."""
        cfg, arrays = self.config, state.get("arrays")
        if not isinstance(arrays, dict):
            raise GvdnError("no arrays")
        checkpoint_episode(state.get("episode"), cfg)
        expected = self._expected_arrays(arrays)
        unknown = sorted(set(arrays) - set(expected))
        if unknown:
            raise GvdnError(f"unexpected field(s) {', '.join(unknown[:5])}")
        for name, (dtype, shape) in expected.items():
            if name not in arrays:
                raise GvdnError(f"field {name} is missing")
            a = arrays[name]
            if a.dtype != dtype or a.shape != shape:
                raise GvdnError(f"field {name} is {a.dtype} of shape {a.shape}, expected {dtype} of shape {shape}")
            if a.dtype.kind == "f" and not np.isfinite(a).all():
                raise GvdnError(f"field {name} holds non-finite values")
        steps_range = (0, cfg.max_steps)
        ranges = {"buffer/cells": (0, N_CELLS - 1), "buffer/next_cells": (0, N_CELLS - 1),
                  "buffer/actions": (0, N_ACTIONS - 1), "buffer/steps": steps_range,
                  "buffer/next_steps": steps_range, "buffer/pos": (0, cfg.buffer_size - 1),
                  "buffer/size": (0, cfg.buffer_size), "metrics/train_steps": steps_range,
                  "metrics/epsilon": (0.0, 1.0)}
        ranges |= {f"adam/{k}/exp_avg_sq": (0.0, np.inf) for k in LAYERS}
        ranges |= {f"adam/{k}/step": (0.0, float(cfg.episodes * cfg.updates_per_episode)) for k in LAYERS}
        for name, (low, high) in ranges.items():
            if name in arrays and arrays[name].size and not (low <= arrays[name].min() and arrays[name].max() <= high):
                raise GvdnError(f"field {name} holds values outside {low}..{high}")
        pos, size = arrays["buffer/pos"], arrays["buffer/size"]
        if ((size < cfg.buffer_size) & (pos != size)).any():
            raise GvdnError("field buffer/pos does not match buffer/size")
        for k in LAYERS:
            step = arrays.get(f"adam/{k}/step")
            if step is not None and not float(step).is_integer():
                raise GvdnError(f"field adam/{k}/step must be a whole number, got {float(step)}")
        if not np.array_equal(arrays["metrics/test_episodes"], self.metrics["test_episodes"]):
            raise GvdnError("field metrics/test_episodes does not match the config")
        rng_states = state.get("rng_states")
        if not isinstance(rng_states, list) or len(rng_states) != self.n_runs or not all(
                isinstance(r, dict) and set(r) == set(_STREAMS) for r in rng_states):
            raise GvdnError(f"field rng_states must hold the streams {', '.join(_STREAMS)} of {self.n_runs} run(s)")

    def load_state(self, state: dict) -> None:
        """Restore what ``state()`` returned, so training continues bit-identically.

        The state is validated first (``validate_state``); a bad one raises ``GvdnError`` and
        leaves the trainer as it was, except for the random streams if one of those is bad.
        """
        self.validate_state(state)
        arrays = state["arrays"]
        for k in LAYERS:
            self.params[k].copy_(torch.from_numpy(arrays[f"params/{k}"]))
            self.target[k].copy_(torch.from_numpy(arrays[f"target/{k}"]))
            if f"adam/{k}/exp_avg" in arrays:
                self.optimizer.state[self.params[k]] = {
                    "exp_avg": torch.from_numpy(arrays[f"adam/{k}/exp_avg"].copy()),
                    "exp_avg_sq": torch.from_numpy(arrays[f"adam/{k}/exp_avg_sq"].copy()),
                    "step": torch.tensor(float(arrays[f"adam/{k}/step"]), dtype=torch.float32),
                }
        self._refresh_target_table()
        self.buffer.load_state(arrays)
        for k in self.metrics:
            self.metrics[k][...] = arrays[f"metrics/{k}"]
        for rngs, saved in zip(self.rngs, state["rng_states"], strict=True):
            for name, g in rngs.items():
                g.bit_generator.state = saved[name]
        self.episode = checkpoint_episode(state["episode"], self.config)

    def agent_params(self, run: int) -> dict[str, np.ndarray]:
        """Run ``run``'s trained MLPs, each array with a leading agent axis (N, ...)."""
        sl = slice(run * self.n_agents, (run + 1) * self.n_agents)
        params = {k: self.params[k][sl].numpy().copy() for k in LAYERS}
        params["b3"] = params["b3"][..., : params["w3"].shape[-1]].copy()
        return params
