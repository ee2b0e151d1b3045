"""Fingerprints of the computations a restructuring must not change: run it before and after, diff the output.

    python scripts/fingerprint.py > before.txt     # ... change the code ...
    python scripts/fingerprint.py > after.txt && diff before.txt after.txt

One line per case, ``name sha256-prefix``:
- ``train/*``: four short trainings (the defaults; own-position observations with the tabulated
  target; the paper's plain VDN; Huber loss with gradient clipping and joint exploration), each of a
  4-agent batch holding fig2i and a network with a zero-weight agent: the whole trained state
  (weights, targets, Adam moments, replay, metrics, RNG states);
- ``policy/*``: every shipped policy's greedy episode (rewards and cells);
- ``rollout/*``: six physics rollouts of the shipped fig2i policy (adg nominal, moderate and harsh;
  barrier harsh; period 4 s moderate; tb4-nav2 moderate): the whole report but its wall-clock time.

Same machine, same versions: equal lines mean bit-identical results (on a MuJoCo other than the
tested release, it says so first: the rollout lines differ between releases). About a minute.
"""

from __future__ import annotations

import hashlib
import json
import sys
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np

from gvdn import load_policy
from gvdn.config import TrainConfig
from gvdn.evaluate import greedy_rollout
from gvdn.relational import PRESETS, RelationalNetwork
from gvdn.trainer import BatchTrainer, Run
from sim2real.disturbances import LEVELS
from sim2real.lab import mujoco_version_note
from sim2real.rollout import RolloutConfig, run_rollout

TRAININGS = {
    "defaults": {},
    "own-obs-target-table": {"full_observable": False, "target_period": 6, "updates_per_episode": 4,
                             "batch_size": 32, "max_steps": 15},
    "plain-vdn": {"double_q": False, "mask_done": False, "lr_end": None},
    "huber-clip-joint": {"loss": "huber", "grad_clip": 1.0, "joint_exploration": True},
}
ROLLOUTS = {
    "adg-nominal": {},
    "adg-moderate-3": {"disturbances": LEVELS["moderate"], "seed": 3},
    "adg-harsh-5": {"disturbances": LEVELS["harsh"], "seed": 5},
    "barrier-harsh-5": {"execution": "barrier", "disturbances": LEVELS["harsh"], "seed": 5},
    "period4-moderate-2": {"step_period": 4.0, "disturbances": LEVELS["moderate"], "seed": 2},
    "tb4-nav2-moderate-1": {"controller": "tb4-nav2", "disturbances": LEVELS["moderate"], "seed": 1},
}


def digest(value: Any) -> str:
    """A stable hash of nested dicts, lists, arrays and scalars (keys sorted, arrays by dtype, shape and bytes)."""
    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, dict):
            for k in sorted(x):
                h.update(str(k).encode())
                feed(x[k])
        elif isinstance(x, list | tuple):
            for v in x:
                feed(v)
        elif isinstance(x, np.ndarray):
            h.update(f"{x.dtype}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).tobytes())
        else:
            h.update(repr(x).encode())

    feed(value)
    return h.hexdigest()[:16]


def fingerprints() -> Iterator[tuple[str, str]]:
    """(case, hash) for every case of the module docstring."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the zero-weight agent's warning
        unweighted = RelationalNetwork.from_string("R->B, R->G, B->B, B->G, G->G, Y->Y")
    for name, changes in TRAININGS.items():
        config = TrainConfig(episodes=60, hidden=16, buffer_size=2000, test_every=20, **changes)
        trainer = BatchTrainer(config, [Run(RelationalNetwork.preset("fig2i"), 0), Run(unweighted, 1)])
        trainer.train()
        yield f"train/{name}", digest({"state": trainer.state(), "metrics": trainer.metrics})
    for preset in PRESETS:
        policy = load_policy(preset)
        episode = greedy_rollout(policy.act, n_envs=1, n_agents=policy.n_agents, options=policy.options)
        yield f"policy/{preset}", digest({"rewards": episode.totals, "cells": episode.cells})
    for name, changes in ROLLOUTS.items():
        report = run_rollout(policy=load_policy("fig2i"), config=RolloutConfig(**changes)).to_dict()
        report.pop("wall_time")
        report["summary"].pop("real_time_factor")
        yield f"rollout/{name}", digest(json.loads(json.dumps(report)))


def main() -> None:
    note = mujoco_version_note()
    if note is not None:  # physics is bit-identical per MuJoCo release only
        print(f"{note}: compare rollout/* lines only against a run on the same release", file=sys.stderr)
    for name, value in fingerprints():
        print(f"{name} {value}", flush=True)


if __name__ == "__main__":
    main()
