"""The G-VDN learner: R runs' agent networks, their targets and Adam, and the update that trains them.

Per run, on a minibatch of transitions (s, a, r, s'), with ``live`` the agents not yet on their goal
(all agents unless ``mask_done``):

    r_team = sum_j c_j r_j                                      team_rewards (c: the relational network)
    Q_tot  = sum_i live_i(s) Q_i(o_i, a_i)                      mix, the VDN mixer
    y      = r_team + gamma (1 - end) sum_i live_i(s') Q_i^target(o_i', a_i*)
             a_i* = argmax_a Q_i(o_i', a) with double Q, else argmax_a Q_i^target(o_i', a)
    loss   = mean (Q_tot - y)^2                                 loss (or Huber, delta 1)

``gvdn.reference`` is the readable specification: the same lines as a float64 autograd transcription,
one agent at a time; ``tests/test_update_reference.py`` holds every update equal to it. The speed
tricks are confined to three places: the stacked hand-written MLPs (``gvdn.qnets``), the target
table (``TargetNetworks``) and doing every update of an episode on one sampled block (so the
target's values are computed once per episode).
"""

from __future__ import annotations

import numpy as np
import torch

from gvdn.config import TrainConfig
from gvdn.mlp import LAYERS
from gvdn.qnets import backward, forward, q_values
from gvdn.switch import GOAL_CELLS, N_ACTIONS, N_CELLS, observation

Params = dict[str, torch.Tensor]
"""One (P, ...) tensor per MLP layer, P = runs x agents (``gvdn.qnets``)."""


def team_rewards(rewards: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``sum_j c_j r_j`` per transition: rewards (R, K, N), weights (R, N) -> (R, K).

    Summed agent by agent in a fixed order: an ``einsum`` picks its kernel by the batch's
    shape, and with four agents a different summation order changes the last bit.
    """
    total = torch.zeros(rewards.shape[:2])
    for j in range(rewards.shape[2]):
        total += rewards[..., j] * weights[:, j : j + 1]
    return total


def mix(q: torch.Tensor, live: torch.Tensor, n_runs: int) -> torch.Tensor:
    """The VDN mixer: per run, the sum over its live agents. q, live (P, K) per agent net -> (R, K)."""
    return (q * live).reshape(n_runs, q.shape[0] // n_runs, -1).sum(dim=1)


def td_target(r_team: torch.Tensor, not_end: torch.Tensor, q_target_tot: torch.Tensor, *,
              gamma: float) -> torch.Tensor:
    """y = r_team + gamma (1 - end) Q_tot^target(s'), each (R, B)."""
    return r_team + gamma * not_end * q_target_tot


def loss_and_gradient(q_tot: torch.Tensor, y: torch.Tensor, *, kind: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Each run's mean loss (R,) and its gradient with respect to q_tot (R, B): ``mse``, or Huber (delta 1)."""
    err, B = q_tot - y, q_tot.shape[1]
    if kind == "mse":
        return err.square().mean(dim=1), err * (2.0 / B)
    per_run = torch.nn.functional.huber_loss(q_tot, y, reduction="none", delta=1.0).mean(dim=1)
    return per_run, err.clamp(-1.0, 1.0) / B


class TargetNetworks:
    """The target copies of every agent network, and (when it pays) a table of their Q-values.

    With own-position observations there are only ``21 x (max_steps + 1)`` distinct observations,
    so when the targets are copied rarely enough a table of every one (computed once per copy) is
    cheaper than a forward pass per update, and exact.
    """

    def __init__(self, params: Params, config: TrainConfig) -> None:
        self.config = config
        self.params = {k: v.clone() for k, v in params.items()}
        self.table: torch.Tensor | None = None
        self.refresh()

    def copy_from(self, params: Params) -> None:
        for k, v in params.items():
            self.params[k].copy_(v)
        self.refresh()

    @property
    def tabulates(self) -> bool:
        cfg = self.config
        if cfg.full_observable or cfg.target_rule != "every":
            return False
        return N_CELLS * (cfg.max_steps + 1) < cfg.target_period * cfg.updates_per_episode * cfg.batch_size

    def refresh(self) -> None:
        """Recompute the table (P, rows, A) after the targets changed (if tabulating)."""
        if not self.tabulates:
            self.table = None
            return
        T = self.config.max_steps + 1
        cells, steps = np.repeat(np.arange(N_CELLS), T)[:, None], np.tile(np.arange(T), N_CELLS)
        obs = observation(cells, steps, clock=self.config.clock, full_observable=False, max_steps=self.config.max_steps)
        x = torch.from_numpy(np.ascontiguousarray(obs[:, 0], dtype=np.float32))
        n_nets = self.params["w1"].shape[0]
        self.table = q_values(self.params, x.expand(n_nets, -1, -1))

    def q(self, cells: np.ndarray, steps: np.ndarray, x: torch.Tensor | None) -> torch.Tensor:
        """Q-values at the states cells (R, K, N), steps (R, K) -> (P, K, A).

        Without a table, ``x`` (those states' stacked observations, (P, K, d)) is evaluated.
        """
        if self.table is None:
            return q_values(self.params, x)
        rows = torch.from_numpy(cells.astype(np.int64) * (self.config.max_steps + 1) + steps[..., None])  # (R, K, N)
        rows = rows.permute(0, 2, 1).reshape(self.table.shape[0], -1, 1)
        return self.table.gather(1, rows.expand(-1, -1, N_ACTIONS))


class Learner:
    """Trains R runs' N agent networks (stacked as P = R*N) with G-VDN updates and Adam.

    ``params`` are the online networks (gradients computed by hand, ``gvdn.qnets``); ``targets``
    their target copies; ``team_weights`` (R, N) each run's ``c_j``, its relational network's
    weight on agent j's reward.
    """

    def __init__(self, config: TrainConfig, params: Params, team_weights: torch.Tensor) -> None:
        self.config = config
        self.params = params
        self.n_runs, self.n_agents = team_weights.shape
        self.obs_dim = params["w1"].shape[1]
        self.team_weights = team_weights
        self.targets = TargetNetworks(params, config)
        self.optimizer = torch.optim.Adam(self.params.values(), lr=config.lr, fused=True)

    def greedy_actions(self, obs: np.ndarray) -> np.ndarray:
        """Each agent's greedy action from its own observation: obs (R, N, d) -> (R, N)."""
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)).reshape(-1, 1, self.obs_dim)
        q = q_values(self.params, x)
        return q.argmax(dim=-1).reshape(self.n_runs, self.n_agents).numpy()

    def set_learning_rate(self, lr: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def copy_target(self) -> None:
        self.targets.copy_from(self.params)

    def stacked_obs(self, cells: np.ndarray, steps: np.ndarray) -> torch.Tensor:
        """cells (R, K, N), steps (R, K) -> observations stacked per agent net: (R*N, K, d)."""
        cfg = self.config
        obs = observation(cells, steps, clock=cfg.clock, full_observable=cfg.full_observable,
                          max_steps=cfg.max_steps)  # (R, K, N, d)
        obs = np.ascontiguousarray(obs.transpose(0, 2, 1, 3)).reshape(self.n_runs * self.n_agents, -1, self.obs_dim)
        return torch.from_numpy(obs)

    def live_masks(self, cells: np.ndarray) -> torch.Tensor:
        """Per agent net and transition: 0 where ``mask_done`` leaves the agent out, else 1.

        cells (R, K, N) -> (R*N, K). An agent is on its goal exactly when it is done (arriving ends it).
        """
        live = cells != GOAL_CELLS[: self.n_agents] if self.config.mask_done else np.ones(cells.shape, dtype=bool)
        per_net = np.ascontiguousarray(live.transpose(0, 2, 1)).reshape(self.n_runs * self.n_agents, -1)
        return torch.from_numpy(per_net).float()

    def update(self, batch: dict[str, np.ndarray]) -> np.ndarray:
        """``updates_per_episode`` gradient steps, each on the next ``batch_size`` of ``batch``'s
        transitions (``ReplayBuffer.gather``, (R, m*B, ...) per field); returns each run's mean loss (R,).

        The gradient of the loss goes back through the mixer to each agent's taken action (``backward``).
        """
        cfg, R, N = self.config, self.n_runs, self.n_agents
        m, B = cfg.updates_per_episode, cfg.batch_size
        x = self.stacked_obs(batch["cells"], batch["steps"])  # (P, m*B, d)
        actions = torch.from_numpy(batch["actions"].astype(np.int64).transpose(0, 2, 1).reshape(R * N, m * B, 1))
        r_team = team_rewards(torch.from_numpy(batch["rewards"]), self.team_weights)  # (R, m*B)
        not_end = torch.from_numpy(~batch["terminal"]).float()
        live, live_next = self.live_masks(batch["cells"]), self.live_masks(batch["next_cells"])
        # next observations only where a forward pass needs them: double Q, or no target table
        x_next = (self.stacked_obs(batch["next_cells"], batch["next_steps"])
                  if cfg.double_q or self.targets.table is None else None)
        q_next_all = self.targets.q(batch["next_cells"], batch["next_steps"], x_next)  # (P, m*B, A): fixed here
        if not cfg.double_q:  # the target's own argmax: the same for every update of this episode
            q_target_tot = mix(q_next_all.amax(dim=-1), live_next, R)
        losses = torch.zeros(R)
        for u in range(m):
            sl = slice(u * B, (u + 1) * B)
            if cfg.double_q:  # the online net picks the action, the target values it
                best = q_values(self.params, x_next[:, sl]).argmax(dim=-1, keepdim=True)
                q_target_u = mix(q_next_all[:, sl].gather(-1, best).squeeze(-1), live_next[:, sl], R)
            else:
                q_target_u = q_target_tot[:, sl]
            y = td_target(r_team[:, sl], not_end[:, sl], q_target_u, gamma=cfg.gamma)
            act = forward(self.params, x[:, sl])
            q_tot = mix(act.q.gather(-1, actions[:, sl]).squeeze(-1), live[:, sl], R)
            per_run, d_q_tot = loss_and_gradient(q_tot, y, kind=cfg.loss)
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

    def _clip_per_run(self, max_norm: float) -> None:
        grads = [p.grad.reshape(self.n_runs, -1) for p in self.params.values()]
        norm = torch.sqrt(sum(g.square().sum(dim=1) for g in grads))
        scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
        for p in self.params.values():
            p.grad.mul_(scale.repeat_interleave(self.n_agents).reshape((-1,) + (1,) * (p.dim() - 1)))

    # ---- checkpoint state: the online and target nets and Adam's moments ---------------

    def state(self) -> dict[str, np.ndarray]:
        arrays: dict[str, np.ndarray] = {}
        for k in LAYERS:
            arrays[f"params/{k}"] = self.params[k].numpy().copy()
            arrays[f"target/{k}"] = self.targets.params[k].numpy().copy()
            st = self.optimizer.state.get(self.params[k], {})
            if st:
                arrays[f"adam/{k}/exp_avg"] = st["exp_avg"].numpy().copy()
                arrays[f"adam/{k}/exp_avg_sq"] = st["exp_avg_sq"].numpy().copy()
                arrays[f"adam/{k}/step"] = np.asarray(st["step"].item(), dtype=np.float64)
        return arrays

    def load_state(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore what ``state`` returned (checked before: ``gvdn.trainer_state``)."""
        for k in LAYERS:
            self.params[k].copy_(torch.from_numpy(arrays[f"params/{k}"]))
            self.targets.params[k].copy_(torch.from_numpy(arrays[f"target/{k}"]))
            if f"adam/{k}/exp_avg" in arrays:
                self.optimizer.state[self.params[k]] = {
                    "exp_avg": torch.from_numpy(arrays[f"adam/{k}/exp_avg"].copy()),
                    "exp_avg_sq": torch.from_numpy(arrays[f"adam/{k}/exp_avg_sq"].copy()),
                    "step": torch.tensor(float(arrays[f"adam/{k}/step"]), dtype=torch.float32),
                }
        self.targets.refresh()
