"""One ``BatchTrainer`` update against a plain reference of the equations it implements.

The trainer's update is fast and hand-written (batched ``bmm``s, a hand-written backward pass, fused
Adam, a tabulated target, masks built from compact states). Here every update a short training
run does is redone from a snapshot by ``gvdn.reference.reference_update``, the readable specification
written from the equations alone (its docstring has them).

Both sides see the same minibatch: the test wraps the learner's ``update`` and keeps the batch
the trainer's sampler drew. The replay is filled by the trainer's own episodes; only the
behaviour policy is replaced by a goal-seeking one (plus the trainer's own epsilon exploration),
so that sampled transitions hold agents already on their goal and episode ends, which random
walks of an untrained net almost never reach.

Tolerance: the trainer computes in float32, the reference in float64 from the same float32
snapshot. A float32 sum of a few hundred terms is off by ~1e-6 relative at worst, so gradients (seen
through Adam's moments) agree to ~1e-5 relative, and the parameters, which move by about lr per
step, agree to ~1e-7 absolute: ``rtol=1e-5, atol=1e-6`` is tight (one Adam step moves a weight by about lr,
1e-3 to 1e-2 here; the largest difference seen is noted at ``RTOL``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections import deque

import numpy as np
import pytest
import torch

from gvdn import RelationalNetwork
from gvdn.config import TrainConfig
from gvdn.reference import COLS, GOAL_RC, LAYERS, N_ACTIONS, reference_update
from gvdn.switch import NEXT_CELL
from gvdn.trainer import BatchTrainer, Run

RTOL, ATOL = 1e-5, 1e-6  # largest parameter difference seen over all four tests: 5.6e-8

# lr 1e-2 and a copy every 4 episodes: online and target nets drift apart enough that their argmax differ
# at some sampled next states, so double Q changes the target (checked, not assumed)
BASE = TrainConfig(episodes=12, hidden=8, batch_size=4, buffer_size=300, updates_per_episode=1, max_steps=30,
                   lr=1e-2, target_period=4, test_every=12, eps_start=0.3, eps_end=0.3)


def network(spec: str) -> RelationalNetwork:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the zero-weight warnings of the networks that test them
        return RelationalNetwork.preset(spec) if spec.startswith("fig2") else RelationalNetwork.parse(spec)


# ---- the reference ------------------------------------------------------------------


# ---- driving the trainer ------------------------------------------------------------


def snapshot(trainer: BatchTrainer) -> dict:
    adam = {}
    for k in LAYERS:
        st = trainer.learner.optimizer.state.get(trainer.learner.params[k], {})
        if st:
            adam[k] = {"step": st["step"].clone().expand(trainer.learner.params[k].shape[0]),
                       "exp_avg": st["exp_avg"].clone(), "exp_avg_sq": st["exp_avg_sq"].clone()}
    if adam:
        adam = {k: {**v, "exp_avg": v["exp_avg"][..., :N_ACTIONS] if k == "b3" else v["exp_avg"],
                    "exp_avg_sq": v["exp_avg_sq"][..., :N_ACTIONS] if k == "b3" else v["exp_avg_sq"]}
                for k, v in adam.items()}
    return {"params": {k: v.clone() for k, v in trainer.learner.params.items()},
            "target": {k: v.clone() for k, v in trainer.learner.targets.params.items()}, "adam": adam}


def goal_seeking_policy(trainer: BatchTrainer):
    """A behaviour policy for filling the replay: each agent's shortest-path move to its goal (ignoring the others)."""
    n = trainer.n_agents
    dist = np.full((n, NEXT_CELL.shape[0]), 10**6)
    for i in range(n):
        goal = GOAL_RC[i][0] * COLS + GOAL_RC[i][1]
        dist[i, goal], todo = 0, deque([goal])
        while todo:
            c = todo.popleft()
            for prev in range(NEXT_CELL.shape[0]):
                if c in NEXT_CELL[prev] and dist[i, prev] > dist[i, c] + 1:
                    dist[i, prev] = dist[i, c] + 1
                    todo.append(prev)

    def act(obs: np.ndarray) -> np.ndarray:
        cells = trainer.env.cells
        out = np.full(cells.shape, 4)
        for r in range(cells.shape[0]):
            for i in range(n):
                moves = [a for a in range(N_ACTIONS) if NEXT_CELL[cells[r, i], a] >= 0]
                best = min(moves, key=lambda a: dist[i, NEXT_CELL[cells[r, i], a]], default=4)
                if dist[i, NEXT_CELL[cells[r, i], best]] < dist[i, cells[r, i]]:
                    out[r, i] = best
        return out

    return act


def check_every_update(cfg: TrainConfig, specs: list[str], seeds: list[int]) -> dict:
    """Train ``cfg.episodes`` episodes, checking each update against the reference; returns what was seen."""
    trainer = BatchTrainer(cfg, [Run(network(s), seed) for s, seed in zip(specs, seeds, strict=True)])
    team_weights = np.stack([network(s).weights.sum(axis=0) for s in specs])  # c_j = sum_i w_ij
    torch.testing.assert_close(trainer.learner.targets.params, trainer.learner.params, rtol=0, atol=0)
    ref_target = {k: v.clone() for k, v in trainer.learner.params.items()}
    trainer.greedy_actions = goal_seeking_policy(trainer)
    seen = {"updates": 0, "lrs": set(), "done_agents": 0, "terminal": 0, "copies": 0, "table": False,
            "argmax_differ": 0}
    update = trainer.learner.update

    def checked_update(sampled: dict[str, np.ndarray]) -> np.ndarray:
        e = trainer.episode
        # the target the trainer holds is the one the rule says it copied
        torch.testing.assert_close(trainer.learner.targets.params, ref_target, rtol=0, atol=0)
        snap = snapshot(trainer)
        batch = {k: v.copy() for k, v in sampled.items()}
        losses = update(sampled)
        params, adam, ref_losses, disagree = reference_update(snap, batch, cfg, team_weights, e)
        N = trainer.n_agents
        for r in range(trainer.n_runs):
            for i in range(N):
                for k in LAYERS:
                    got = trainer.learner.params[k][r * N + i]
                    if k == "b3":
                        assert not got[..., N_ACTIONS:].any(), "b3's padding left zero"
                        got = got[..., :N_ACTIONS]
                    st = trainer.learner.optimizer.state[trainer.learner.params[k]]
                    msg = f"episode {e}, run {r}, agent {i}, {k}"
                    torch.testing.assert_close(got.double(), params[r][i][k], rtol=RTOL, atol=ATOL, msg=msg)
                    for m in ("exp_avg", "exp_avg_sq"):
                        got_m = st[m][r * N + i][..., :N_ACTIONS] if k == "b3" else st[m][r * N + i]
                        want_m = adam[r][i][k][m]
                        scale = want_m.abs().max().item()
                        torch.testing.assert_close(got_m.double(), want_m, rtol=1e-4, atol=1e-6 * scale + 1e-30,
                                                   msg=f"{msg}, Adam {m}")
                    assert st["step"].item() == adam[r][i][k]["step"].item()
        np.testing.assert_allclose(losses, ref_losses, rtol=1e-5, atol=1e-6)
        goals = np.array([rc[0] * COLS + rc[1] for rc in GOAL_RC[:N]])
        seen["updates"] += 1
        seen["lrs"].add(trainer.learner.optimizer.param_groups[0]["lr"])
        seen["done_agents"] += int((batch["cells"] == goals).sum() + (batch["next_cells"] == goals).sum())
        seen["terminal"] += int(batch["terminal"].sum())
        seen["argmax_differ"] += disagree
        seen["table"] |= trainer.learner.targets.table is not None
        return losses

    trainer.learner.update = checked_update
    for e in range(cfg.episodes):
        trainer.train_episode()
        if (e + 1) % cfg.target_period == 0:  # target_rule "every"
            ref_target = {k: v.clone() for k, v in trainer.learner.params.items()}
            seen["copies"] += 1
    torch.testing.assert_close(trainer.learner.targets.params, ref_target, rtol=0, atol=0)
    assert seen["updates"] == cfg.episodes
    assert seen["done_agents"] > 0 and seen["terminal"] > 0, "the minibatches must exercise masking and episode ends"
    return seen


def test_default_update_mask_done_and_double_q():
    assert BASE.mask_done and BASE.double_q and BASE.lr_end is not None
    seen = check_every_update(BASE, ["fig2d", "fig2e"], [0, 1])
    assert seen["copies"] == 3 and not seen["table"] and seen["argmax_differ"] > 0
    assert len(seen["lrs"]) == BASE.episodes and BASE.lr in seen["lrs"]  # episode 0 at lr, then decaying


def test_plain_vdn_update_without_mask_or_double_q():
    cfg = dataclasses.replace(BASE, mask_done=False, double_q=False, lr_end=None)
    seen = check_every_update(cfg, ["fig2d", "fig2f"], [2, 3])
    assert seen["lrs"] == {cfg.lr}


def test_relational_weights_zero_and_fractional_with_target_table():
    # own-position observations with targets copied rarely enough: the trainer tabulates the target
    cfg = dataclasses.replace(BASE, full_observable=False, batch_size=32, updates_per_episode=2, target_period=6,
                              max_steps=15, episodes=12)
    assert 21 * (cfg.max_steps + 1) < cfg.target_period * cfg.updates_per_episode * cfg.batch_size
    nets = ["R->B, R->G, B->B, B->G, G->G", "R->B:0.5, B->B, G->G"]  # red of zero weight in both
    assert [list(network(s).team_weights) for s in nets] == [[0.0, 2.0, 3.0], [0.0, 1.5, 1.0]]
    seen = check_every_update(cfg, nets, [4, 5])
    assert seen["table"] and seen["copies"] == 2 and seen["argmax_differ"] > 0


def test_lr_decay_step_is_the_linear_schedule():
    # a steep decay, so that an update at the wrong rate is far outside the tolerance
    cfg = dataclasses.replace(BASE, lr=1e-2, lr_end=1e-4, episodes=6)
    seen = check_every_update(cfg, ["fig2e", "fig2f", "fig2d"], [6, 7, 8])
    want = {cfg.lr + (cfg.lr_end - cfg.lr) * e / (cfg.episodes - 1) for e in range(cfg.episodes)}
    assert all(any(math.isclose(a, b, rel_tol=1e-12) for b in want) for a in seen["lrs"])
    assert min(seen["lrs"]) == pytest.approx(cfg.lr_end)
