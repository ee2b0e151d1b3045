"""Per-agent Q-networks, stacked: one (P, ...) tensor per layer for P = runs x agents MLPs.

Each agent has its own MLP ``obs -> hidden -> ReLU -> hidden -> ReLU -> 5`` (no parameter
sharing, as in the paper). Stacking every agent of every run lets one ``bmm`` per layer
evaluate them all, while each slice stays an independent network. The numpy twin
(layout, initialisation, greedy forward) is ``gvdn.mlp``.

The gradient is written out by hand (``forward`` keeps the activations, ``backward``
turns dL/dQ into parameter gradients): an MLP's backward pass is six matmuls, and doing
them directly skips autograd's bookkeeping and the broadcast copies of ``baddbmm``.
``tests/test_trainer.py`` holds it equal to autograd.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Activations(NamedTuple):
    """What ``backward`` needs from a forward pass: input (P, B, d), hidden layers (P, B, H), Q (P, B, A)."""

    x: torch.Tensor
    h1: torch.Tensor
    h2: torch.Tensor
    q: torch.Tensor


def forward(params: dict[str, torch.Tensor], x: torch.Tensor) -> Activations:
    """Q-values of P stacked MLPs with the activations kept: x (P, B, obs_dim)."""
    h1 = torch.bmm(x, params["w1"]).add_(params["b1"]).relu_()
    h2 = torch.bmm(h1, params["w2"]).add_(params["b2"]).relu_()
    q = torch.bmm(h2, params["w3"]).add_(params["b3"][..., : params["w3"].shape[-1]])
    return Activations(x, h1, h2, q)


def q_values(params: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """Q-values of P stacked MLPs: x (P, B, obs_dim) -> (P, B, n_actions)."""
    return forward(params, x).q


def backward(params: dict[str, torch.Tensor], act: Activations, dq: torch.Tensor) -> dict[str, torch.Tensor]:
    """Gradients of a loss with respect to every parameter, given dL/dQ ``dq`` (P, B, A).

    Returns one tensor per parameter, shaped like it (``b3`` keeps its zero padding).
    """
    dz2 = _relu_backward(torch.bmm(dq, params["w3"].transpose(1, 2)), act.h2)
    dz1 = _relu_backward(torch.bmm(dz2, params["w2"].transpose(1, 2)), act.h1)
    db3 = torch.zeros_like(params["b3"])
    db3[..., : dq.shape[-1]] = dq.sum(dim=1, keepdim=True)
    return {
        "w1": torch.bmm(act.x.transpose(1, 2), dz1), "b1": dz1.sum(dim=1, keepdim=True),
        "w2": torch.bmm(act.h1.transpose(1, 2), dz2), "b2": dz2.sum(dim=1, keepdim=True),
        "w3": torch.bmm(act.h2.transpose(1, 2), dq), "b3": db3,
    }


def _relu_backward(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """``grad`` where the ReLU's output is positive, else 0: one fused kernel (6x faster than ``grad * (out > 0)``)."""
    return torch.ops.aten.threshold_backward(grad, out, 0.0)


def pad_last(x: np.ndarray, multiple: int = 64) -> np.ndarray:
    """Zero-pad the last axis to a multiple of ``multiple``.

    Why: fused Adam runs SIMD lanes over the flattened tensor and a scalar loop over the
    tail, with different rounding. Padding the only tensor whose per-run size is not a
    multiple of the vector width (the 5-wide output bias) keeps every run's elements on
    the same code path whatever the batch size, so a run is bit-identical alone or batched.
    The padding gets zero gradient and stays zero.
    """
    width = -(-x.shape[-1] // multiple) * multiple
    return np.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, width - x.shape[-1])])
