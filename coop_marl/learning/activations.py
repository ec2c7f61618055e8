"""The hidden layers' activation of the SB3 policies that ``coop-marl train`` builds.

:class:`Tanh` is the hyperbolic tangent, SB3's default activation, with numpy's kernel for CPU
float tensors: this torch build's ``tanh`` took 175-240 µs on a 512×128 minibatch on one thread
where ``np.tanh`` took 28 (``docs/performance-history.md``, "A faster tanh"), and four of them are in
every minibatch of PPO's epochs. Its values are within one unit in the last place of torch's
(numpy's SIMD tanh is not always correctly rounded; torch's nearly is), and they are the values
the data-only checkpoint's numpy actor computes (:mod:`coop_marl.learning.checkpoint`). Its
gradient is torch's own formula on the output, ``grad · (1 − y²)``. Other devices and dtypes
(CUDA, half precision) go through ``torch.tanh`` unchanged. Needs torch (the ``rl`` extra).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

__all__ = ["Tanh"]

#: the dtypes whose tanh numpy computes here (in their own precision)
NUMPY_DTYPES = (torch.float32, torch.float64)


def _numpy_kernel(x: torch.Tensor) -> bool:
    return x.device.type == "cpu" and x.layout == torch.strided and x.dtype in NUMPY_DTYPES


def _tanh(x: torch.Tensor) -> torch.Tensor:
    """tanh of a CPU float tensor by numpy, as a new tensor (never a view of ``x``)."""
    return torch.from_numpy(np.tanh(x.detach().numpy()))


class _NumpyTanh(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        y = _tanh(x)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad):
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)  # grad * (1 - y^2), what torch.tanh's backward runs


class Tanh(nn.Module):
    """``nn.Tanh`` with numpy's kernel on CPU float32/float64 tensors (see the module's text);
    a drop-in ``activation_fn`` for SB3's policies."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not _numpy_kernel(x):
            return torch.tanh(x)
        if torch.is_grad_enabled() and x.requires_grad:
            return _NumpyTanh.apply(x)
        return _tanh(x)
