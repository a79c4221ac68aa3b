"""The paper's Q-network: a small ReLU MLP from sensor readings to one Q-value per action."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

INPUT_TRANSFORMS = ("identity", "log")
LOG_SCALE = 1000.0  # readings are distance / 1000 px: log1p(1000 x) is log1p(distance_px)


class QNetwork(nn.Module):
    """MLP `obs_size -> hidden... -> n_actions` with ReLU; the paper's is 7 -> 64 -> 64 -> 3.

    With the defaults the three linear layers hold 512, 4160 and 195 parameters (weights plus
    biases), as in the paper's model summary.

    `input_transform="log"` (no parameters) feeds `log1p(1000 x) / log1p(1000)` instead of the
    readings `x` (distance / 1000 px): near walls read ~0.01 and far ones ~0.7, and the log
    spreads the near range the car must react to over [0, 1]. It applies to the first
    `log_columns` columns (the rays; None: all), not to a steering level, speed or signal.
    """

    def __init__(
        self,
        obs_size: int = 7,
        n_actions: int = 3,
        hidden_sizes: Sequence[int] = (64, 64),
        input_transform: str = "identity",
        log_columns: int | None = None,
    ) -> None:
        super().__init__()
        if obs_size < 1 or n_actions < 1 or any(h < 1 for h in hidden_sizes):
            raise ValueError(
                f"QNetwork sizes must be >= 1, got obs_size={obs_size}, "
                f"n_actions={n_actions}, hidden_sizes={tuple(hidden_sizes)}"
            )
        if input_transform not in INPUT_TRANSFORMS:
            raise ValueError(
                f"input_transform: expected one of {INPUT_TRANSFORMS}, got {input_transform!r}"
            )
        self.input_transform = input_transform
        self.obs_size = int(obs_size)
        self.log_columns = self.obs_size if log_columns is None else int(log_columns)
        if not 0 <= self.log_columns <= self.obs_size:
            raise ValueError(f"log_columns: expected 0..{obs_size}, got {log_columns}")
        self.n_actions = int(n_actions)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        layers: list[nn.Module] = []
        width = self.obs_size
        for hidden in self.hidden_sizes:
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        layers.append(nn.Linear(width, self.n_actions))
        self.layers = nn.Sequential(*layers)
        self.flat = _flatten_parameters(self)
        self._flat_views = [(p, p.data_ptr()) for p in self.parameters()]

    def has_flat_parameters(self) -> bool:
        """Whether the parameters are still views of `flat` (see `flat_parameters`)."""
        for p, address in self._flat_views:  # a loop: called on every update
            if p.data_ptr() != address or p.dtype != torch.float32:
                return False
        return True

    def flat_parameters(self) -> torch.Tensor:
        """All weights and biases as one float32 vector (W1, b1, W2, b2, ... in torch's order).

        The parameters are views into it (so in-place writes to either are seen by both); the
        fast update (`fast_update.py`) works on it. Raises if something rebound a parameter
        (e.g. `net.double()`), so callers fall back to the torch path.
        """
        if not self.has_flat_parameters():
            raise RuntimeError("QNetwork parameters are no longer views of its flat vector")
        return self.flat

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values, shape `(batch, n_actions)`, for observations of shape `(batch, obs_size)`."""
        if self.input_transform == "log":
            k = self.log_columns
            rays = torch.log1p(obs[:, :k] * LOG_SCALE) * (1.0 / math.log1p(LOG_SCALE))
            obs = rays if k == self.obs_size else torch.cat([rays, obs[:, k:]], dim=1)
        return self.layers(obs)


def _flatten_parameters(net: nn.Module) -> torch.Tensor:
    """Move `net`'s parameters into one contiguous float32 vector, leaving them as its views.

    Values and the init RNG draws are unchanged; `load_state_dict` copies in place, so the
    views (and NumpyActor's, and the fast update's) survive loading weights.
    """
    params = list(net.parameters())
    flat = torch.empty(sum(p.numel() for p in params), dtype=torch.float32)
    offset = 0
    for p in params:
        n = p.numel()
        flat[offset : offset + n].copy_(p.data.reshape(-1))
        p.data = flat[offset : offset + n].view_as(p)
        offset += n
    return flat


def layer_parameter_counts(net: nn.Module) -> list[int]:
    """Parameters (weights + biases) of each linear layer, in order, e.g. [512, 4160, 195]."""
    return [
        sum(p.numel() for p in module.parameters())
        for module in net.modules()
        if isinstance(module, nn.Linear)
    ]


class NumpyActor:
    """Q-values of a QNetwork computed in numpy from zero-copy views of its weights.

    For acting one observation at a time, torch's per-call overhead (~100 us) dwarfs the
    arithmetic; numpy does the same 7x64x64x3 forward pass in a few microseconds. The views
    share memory with the parameters, so in-place optimizer steps and `load_state_dict` are
    seen immediately (tests check it matches `QNetwork.forward`).

    Row-invariant: each layer is an `einsum` (numpy's own loop, not BLAS, whose kernels round
    differently for different batch sizes), so a row's Q-values are bit-identical whatever
    else is in the batch; batched and one-at-a-time greedy evaluation act identically.
    """

    def __init__(self, net: QNetwork) -> None:
        linears = [m for m in net.layers if isinstance(m, nn.Linear)]
        self.weights = [m.weight.detach().numpy() for m in linears]  # (out, in) views
        self.biases = [m.bias.detach().numpy() for m in linears]
        self.log_columns = net.log_columns if net.input_transform == "log" else 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if self.log_columns:  # as QNetwork.forward: the rays logged, the rest as they are
            k = self.log_columns
            rays = np.log1p(x[:, :k] * np.float32(LOG_SCALE)) * np.float32(
                1.0 / math.log1p(LOG_SCALE)
            )
            x = rays if k == x.shape[1] else np.concatenate([rays, x[:, k:]], axis=1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = np.einsum("bi,oi->bo", x, w)
            x += b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x
