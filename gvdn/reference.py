"""G-VDN's update written from its equations alone: the readable specification of what the fast learner
(``gvdn.learner.Learner``, batched ``bmm``s, a hand-written backward pass, fused Adam, a tabulated target)
computes, and what ``tests/test_update_reference.py`` holds it to, update by update.

Float64 torch with autograd, one agent of one run at a time, nothing shared with the fast code but the
snapshot it starts from (own constants, own observation encoding)::

    o_i                 = ma-gym's observation of agent i (own or every agent's [row/2, col/6, step/T])
    live_i(s)           = 1 if agent i is not on its goal in s (or always 1 without ``mask_done``)
    Q_tot(s, a)         = sum_i live_i(s) Q_i(o_i, a_i)                      (VDN: the team's value is a sum)
    a*_i                = argmax_a Q_i(o_i', a)   (online net with ``double_q``, else the target's own argmax)
    y                   = sum_j c_j r_j + gamma (1 - terminal) sum_i live_i(s') Q_i^target(o_i', a*_i)
    c_j                 = sum_i w_ij           (G-VDN: the relational network weights agent j's reward)
    L                   = mean_b (Q_tot - y)^2 (per run; runs share nothing)
    lr_e                = lr + (lr_end - lr) e / (episodes - 1)
    theta               <- Adam(theta, dL/dtheta, lr_e)   (betas 0.9, 0.999, eps 1e-8)
    theta^target        <- theta after episode e when (e + 1) % target_period == 0

With ``mask_done`` off, ``double_q`` off and a constant learning rate this is the paper's plain VDN with
the team reward weighted by the graph.
"""

from __future__ import annotations

import numpy as np
import torch

from gvdn.config import TrainConfig

N_ACTIONS = 5
COLS = 7
GOAL_RC = ((0, 6), (0, 0), (2, 6), (2, 0))  # ma-gym Switch: red, blue, green, yellow
BETA1, BETA2, ADAM_EPS = 0.9, 0.999, 1e-8
LAYERS = ("w1", "b1", "w2", "b2", "w3", "b3")


def reference_obs(cells: np.ndarray, steps: np.ndarray, agent: int, cfg: TrainConfig) -> torch.Tensor:
    """Agent ``agent``'s observations of K states, cells (K, N), steps (K,) -> (K, d) float64, ma-gym's encoding."""
    rows = []
    for k in range(cells.shape[0]):
        def own(j: int, k: int = k) -> list[float]:
            r, c = divmod(int(cells[k, j]), COLS)
            feat = [float(np.float32(round(r / 2, 2))), float(np.float32(round(c / 6, 2)))]
            if cfg.clock:
                feat.append(float(np.float32(int(steps[k]) / cfg.max_steps)))
            return feat

        agents = range(cells.shape[1]) if cfg.full_observable else [agent]
        rows.append([x for j in agents for x in own(j)])
    return torch.tensor(rows, dtype=torch.float64)


def mlp(p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    h = torch.relu(x @ p["w1"] + p["b1"])
    h = torch.relu(h @ p["w2"] + p["b2"])
    return h @ p["w3"] + p["b3"]


def net_params(params: dict[str, torch.Tensor], net: int, *, grad: bool = False) -> dict[str, torch.Tensor]:
    """One agent net's layers in float64 (the output bias without the trainer's zero padding)."""
    out = {}
    for k in LAYERS:
        v = params[k][net].double().clone()
        if k == "b3":
            v = v[..., :N_ACTIONS].clone()
        out[k] = v.requires_grad_(grad)
    return out


def reference_update(snapshot: dict, batch: dict[str, np.ndarray], cfg: TrainConfig, team_weights: np.ndarray,
                     episode: int) -> tuple[dict, dict, np.ndarray, int]:
    """``updates_per_episode`` steps of G-VDN from ``snapshot`` on ``batch``: (params, adam state, per-run losses,
    how many live next-state agents' online and target argmax differ: where double Q changes the target)."""
    R, N = team_weights.shape
    B = cfg.batch_size
    lr = cfg.lr if cfg.lr_end is None else cfg.lr + (cfg.lr_end - cfg.lr) * episode / max(cfg.episodes - 1, 1)
    params = [[net_params(snapshot["params"], r * N + i, grad=True) for i in range(N)] for r in range(R)]
    target = [[net_params(snapshot["target"], r * N + i) for i in range(N)] for r in range(R)]
    adam = [[{k: {m: v[r * N + i].double().clone() for m, v in snapshot["adam"][k].items()} if snapshot["adam"]
              else {} for k in LAYERS} for i in range(N)] for r in range(R)]
    losses, disagree = np.zeros(R), 0
    goals = [rc[0] * COLS + rc[1] for rc in GOAL_RC]
    for u in range(cfg.updates_per_episode):
        rows = slice(u * B, (u + 1) * B)
        for r in range(R):
            cells, next_cells = batch["cells"][r, rows], batch["next_cells"][r, rows]
            steps, next_steps = batch["steps"][r, rows], batch["next_steps"][r, rows]
            actions = torch.tensor(batch["actions"][r, rows].astype(np.int64))
            rewards = torch.tensor(batch["rewards"][r, rows], dtype=torch.float64)
            not_end = 1.0 - torch.tensor(batch["terminal"][r, rows], dtype=torch.float64)
            r_team = (rewards * torch.tensor(team_weights[r], dtype=torch.float64)).sum(dim=1)
            q_tot = torch.zeros(B, dtype=torch.float64)
            q_next = torch.zeros(B, dtype=torch.float64)
            for i in range(N):
                live = torch.tensor(cells[:, i] != goals[i] if cfg.mask_done else np.ones(B, bool), dtype=torch.float64)
                live_next = torch.tensor(next_cells[:, i] != goals[i] if cfg.mask_done else np.ones(B, bool),
                                         dtype=torch.float64)
                o, o_next = reference_obs(cells, steps, i, cfg), reference_obs(next_cells, next_steps, i, cfg)
                q = mlp(params[r][i], o)
                q_tot = q_tot + live * q.gather(1, actions[:, i : i + 1]).squeeze(1)
                with torch.no_grad():
                    q_target = mlp(target[r][i], o_next)
                    chooser = mlp(params[r][i], o_next) if cfg.double_q else q_target
                    best = chooser.argmax(dim=1, keepdim=True)
                    own_best = q_target.argmax(dim=1, keepdim=True)
                    disagree += int(((best != own_best).squeeze(1) & (live_next > 0)).sum())
                    q_next = q_next + live_next * q_target.gather(1, best).squeeze(1)
            y = r_team + cfg.gamma * not_end * q_next
            loss = ((q_tot - y) ** 2).mean()
            losses[r] += loss.item() / cfg.updates_per_episode
            grads = torch.autograd.grad(loss, [params[r][i][k] for i in range(N) for k in LAYERS])
            with torch.no_grad():
                for (i, k), g in zip([(i, k) for i in range(N) for k in LAYERS], grads, strict=True):
                    p, st = params[r][i][k], adam[r][i][k]
                    if not st:
                        st.update(step=torch.tensor(0.0, dtype=torch.float64), exp_avg=torch.zeros_like(p),
                                  exp_avg_sq=torch.zeros_like(p))
                    st["step"] = st["step"] + 1
                    t = st["step"].item()
                    st["exp_avg"] = BETA1 * st["exp_avg"] + (1 - BETA1) * g
                    st["exp_avg_sq"] = BETA2 * st["exp_avg_sq"] + (1 - BETA2) * g * g
                    m_hat = st["exp_avg"] / (1 - BETA1**t)
                    v_hat = st["exp_avg_sq"] / (1 - BETA2**t)
                    p -= lr * m_hat / (v_hat.sqrt() + ADAM_EPS)
    return params, adam, losses, disagree
