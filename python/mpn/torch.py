"""``mpn.Dmp`` as a ``torch.autograd.Function`` (needs torch; import ``mpn.torch`` explicitly).

``dmp_rollout(dmp, y0, goal, weights)`` rolls out ``mpn.Dmp`` on torch tensors (B, D),
(B, D), (B, D, K) → (B, T, D); the backward pass is the Rust DMP's vector-Jacobian product
(``Dmp.rollout_vjp``), computed in float64 on the CPU, and is returned in each input's
dtype and device.
"""

from __future__ import annotations

import numpy as np
import torch

from ._mpn import Dmp


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float64).numpy()


class DmpRollout(torch.autograd.Function):
    """Differentiable DMP rollout: ``DmpRollout.apply(dmp, y0, goal, weights)``."""

    @staticmethod
    def forward(ctx, dmp: Dmp, y0, goal, weights):
        ctx.dmp = dmp
        ctx.save_for_backward(y0, goal, weights)
        out = dmp.rollout(_np(y0), _np(goal), _np(weights))
        return torch.from_numpy(out).to(device=y0.device, dtype=y0.dtype)

    @staticmethod
    def backward(ctx, grad):
        y0, goal, weights = ctx.saved_tensors
        gy, gg, gw = ctx.dmp.rollout_vjp(_np(y0), _np(goal), _np(weights), _np(grad))
        back = lambda g, like: torch.from_numpy(g).to(device=like.device, dtype=like.dtype)  # noqa: E731
        return None, back(gy, y0), back(gg, goal), back(gw, weights)


def dmp_rollout(dmp: Dmp, y0, goal, weights):
    """Positions (B, T, D) of ``dmp``'s rollout, differentiable in all three inputs."""
    return DmpRollout.apply(dmp, y0, goal, weights)


__all__ = ["DmpRollout", "dmp_rollout"]
