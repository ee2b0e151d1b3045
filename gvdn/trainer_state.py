"""A trainer's checkpoint state, checked field by field before it is trusted.

The state is arrays (the learner's nets and Adam moments, the replay memory, the metrics) plus
each run's random-stream states and the episode count: everything needed to continue a training
bit-identically. A doctored or truncated checkpoint fails here with one line naming its first bad
field, before anything of it is loaded.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gvdn.config import TrainConfig, as_int
from gvdn.errors import GvdnError
from gvdn.mlp import LAYERS
from gvdn.switch import N_ACTIONS, N_CELLS

STREAMS = ("init", "explore", "sample")
"""Each run's private random streams: initial weights, exploration, minibatch sampling."""


def checkpoint_episode(value: object, config: TrainConfig) -> int:
    """A saved episode count, checked: a whole number in ``0..config.episodes``."""
    episode = as_int(value, "episode")
    if not 0 <= episode <= config.episodes:
        raise GvdnError(f"episode must lie in 0..{config.episodes}, got {episode}")
    return episode


def expected_arrays(current: dict[str, np.ndarray],
                    saved: dict[str, np.ndarray]) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
    """Every array a state must hold, with its dtype and shape: those of the trainer's ``current``
    arrays, Adam's left out (a state saved before the first update has none) unless ``saved`` has them."""
    expected = {name: (a.dtype, a.shape) for name, a in current.items() if not name.startswith("adam/")}
    for k in LAYERS:
        keys = [f"adam/{k}/exp_avg", f"adam/{k}/exp_avg_sq", f"adam/{k}/step"]
        if any(key in saved for key in keys):
            shape = current[f"params/{k}"].shape
            expected |= {keys[0]: (np.dtype(np.float32), shape), keys[1]: (np.dtype(np.float32), shape),
                         keys[2]: (np.dtype(np.float64), ())}
    return expected


def validate_state(state: dict, *, config: TrainConfig, current: dict[str, np.ndarray], n_runs: int) -> None:
    """Check a saved ``state`` against a trainer whose own arrays are ``current``: presence, dtype,
    shape, range and finiteness of every field; ``GvdnError`` naming the first bad one."""
    cfg, arrays = config, state.get("arrays")
    if not isinstance(arrays, dict):
        raise GvdnError("no arrays")
    checkpoint_episode(state.get("episode"), cfg)
    expected = expected_arrays(current, arrays)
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
    if not np.array_equal(arrays["metrics/test_episodes"], current["metrics/test_episodes"]):
        raise GvdnError("field metrics/test_episodes does not match the config")
    check_rng_states(state.get("rng_states"), n_runs)


def check_rng_states(rng_states: object, n_runs: int) -> None:
    """Each run's streams by name, each a state a PCG64 generator accepts (tried on a scratch one)."""
    if not isinstance(rng_states, list) or len(rng_states) != n_runs or not all(
            isinstance(r, dict) and set(r) == set(STREAMS) for r in rng_states):
        raise GvdnError(f"field rng_states must hold the streams {', '.join(STREAMS)} of {n_runs} run(s)")
    for run, streams in enumerate(rng_states):
        for name, state in streams.items():
            try:
                np.random.PCG64().state = state
            except (TypeError, ValueError, KeyError, OverflowError):
                raise GvdnError(f"field rng_states of run {run} holds a bad {name} stream state") from None


def rng_states(rngs: Sequence[dict[str, np.random.Generator]]) -> list[dict]:
    """JSON-able states of every run's streams."""
    return [{name: g.bit_generator.state for name, g in streams.items()} for streams in rngs]


def restore_rngs(rngs: Sequence[dict[str, np.random.Generator]], saved: list[dict]) -> None:
    for streams, states in zip(rngs, saved, strict=True):
        for name, g in streams.items():
            g.bit_generator.state = states[name]
