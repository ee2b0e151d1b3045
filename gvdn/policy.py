"""Trained grid policies: greedy decentralized agents, saved as safe ``.npz`` files.

A policy file holds each agent's MLP weights and a JSON header with its relational
network, observation layout, env options, hyper-parameters, seed and metrics. It loads
with numpy only (no torch, no pickle), which is all the physics layer needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.checkpoint import load_npz, save_npz
from gvdn.errors import GvdnError
from gvdn.mlp import LAYERS, q_values_numpy
from gvdn.relational import RelationalNetwork, preset_key
from gvdn.switch import N_ACTIONS, SwitchOptions, obs_dim

KIND = "policy"
SHIPPED = "gvdn.policies"


@dataclass(frozen=True)
class GridPolicy:
    """Greedy agents: ``act(obs)`` picks each agent's argmax-Q action from its own observation."""

    params: dict[str, np.ndarray]
    """Each layer with a leading agent axis: w1 (N, d, H), b1 (N, 1, H), ..., w3 (N, H, 5)."""
    network: RelationalNetwork
    options: SwitchOptions
    """The game the policy was trained in (the file's ``env`` header)."""
    meta: dict[str, Any] = field(default_factory=dict)
    """Everything else from the file: config, seed, metrics, command."""

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """``options`` as ``Switch`` keywords: ``Switch(n_agents=policy.n_agents, **policy.env_kwargs)``."""
        return self.options.to_dict()

    @property
    def n_agents(self) -> int:
        return self.network.n_agents

    @property
    def obs_dim(self) -> int:
        return int(self.params["w1"].shape[1])

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """obs (..., N, d) as returned by ``Switch`` -> Q-values (..., N, 5).

        A full-observable policy also takes own-position observations (``Switch``'s default):
        together they hold every agent's position, and concatenated they are exactly the
        full observation each agent was trained on.
        """
        try:
            obs = np.asarray(obs, dtype=np.float32)
        except (TypeError, ValueError):
            raise GvdnError("observations must be an array of numbers") from None
        if not np.isfinite(obs).all():
            raise GvdnError("observations must be finite (got NaN or infinity)")
        own = 2 + int(self.options.clock)
        if self.options.full_observable and obs.ndim >= 2 and obs.shape[-2:] == (self.n_agents, own):
            flat = obs.reshape(*obs.shape[:-2], 1, self.n_agents * own)
            obs = np.repeat(flat, self.n_agents, axis=-2)
        if obs.shape[-2:] != (self.n_agents, self.obs_dim):
            raise GvdnError(f"observation shape {obs.shape} does not fit a policy for {self.n_agents} agents "
                            f"with {self.obs_dim}-d observations")
        lead = obs.shape[:-2]
        x = np.moveaxis(obs.reshape(-1, self.n_agents, self.obs_dim), 1, 0)  # (N, E, d)
        q = q_values_numpy(self.params, x)  # (N, E, 5)
        return np.moveaxis(q, 0, 1).reshape(*lead, self.n_agents, N_ACTIONS)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions: obs (N, d) -> (N,) ints, or batched (E, N, d) -> (E, N)."""
        return self.q_values(obs).argmax(axis=-1)


def save_policy(path: str | Path, policy: GridPolicy) -> None:
    """Write ``policy`` as a safe ``.npz`` (weights + JSON header with network, env options, meta), atomically."""
    meta = {**policy.meta, "network": policy.network.to_dict(), "env": policy.options.to_dict(),
            "n_agents": policy.n_agents, "obs_dim": policy.obs_dim,
            "observation": "per agent [round(row/2,2), round(col/6,2)] (+ step/max_steps if clock)"
                           "; all agents concatenated if full_observable"}
    save_npz(path, policy.params, meta, kind=KIND)


def shipped_policy_path(name: str) -> Path | None:
    """The file of a preset's shipped policy (``"fig2i"`` or ``"i"``), or None if there is none."""
    key = preset_key(name)
    if key is None:
        return None
    candidate = resources.files(SHIPPED).joinpath(f"{key}.npz")
    return Path(str(candidate)) if candidate.is_file() else None


def load_policy(path: str | Path) -> GridPolicy:
    """Load a policy file, or a preset's shipped policy by name (``load_policy("fig2i")``)."""
    name = str(path)
    shipped = shipped_policy_path(name)
    if shipped is not None:
        path = shipped
    elif preset_key(name) is not None and not Path(name).exists():
        raise GvdnError(f"no shipped policy for {name!r} in this installation")
    arrays, meta = load_npz(path, kind=KIND)
    try:
        label = meta["network"].get("label")
        if label is not None and not (isinstance(label, str) and len(label) <= 200 and label.isprintable()):
            raise GvdnError(f"policy file {path}: the network label must be a short line of text, got {label!r:.60}")
        network = RelationalNetwork(meta["network"]["weights"], meta["network"]["names"], label=label, warn=False)
        try:
            options = SwitchOptions.from_dict(meta["env"])
        except GvdnError as exc:
            raise GvdnError(f"policy file {path}: bad env options: {exc}") from None
        n = network.n_agents
        d = obs_dim(clock=options.clock, full_observable=options.full_observable, n_agents=n)
    except (KeyError, TypeError) as exc:
        raise GvdnError(f"policy file {path} has an incomplete header (missing {exc})") from None
    params = {}
    for k in LAYERS:
        if k not in arrays:
            raise GvdnError(f"policy file {path} lacks layer {k!r}")
        if not np.issubdtype(arrays[k].dtype, np.floating) or arrays[k].ndim != 3:
            raise GvdnError(f"policy file {path}: layer {k} must be a 3-d float array, got {arrays[k].dtype} "
                            f"of shape {arrays[k].shape}")
        params[k] = arrays[k].astype(np.float32, copy=False)
    hidden = params["w2"].shape[-1]
    expected = {"w1": (n, d, hidden), "b1": (n, 1, hidden), "w2": (n, hidden, hidden), "b2": (n, 1, hidden),
                "w3": (n, hidden, N_ACTIONS), "b3": (n, 1, N_ACTIONS)}
    for k, shape in expected.items():
        if params[k].shape != shape:
            raise GvdnError(f"policy file {path}: layer {k} has shape {params[k].shape}, expected {shape}")
        if not np.isfinite(params[k]).all():
            raise GvdnError(f"policy file {path}: layer {k} contains non-finite values")
    extra = {k: v for k, v in meta.items() if k not in ("network", "env", "format", "kind")}
    return GridPolicy(params=params, network=network, options=options, meta=extra)
