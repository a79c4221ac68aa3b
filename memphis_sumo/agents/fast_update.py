"""The DQN update (TD targets, loss, backward, gradient clipping, Adam) without autograd.

The 7-64-64-3 network's update is ~5 M floating-point operations at batch 128, so torch spends
most of its ~700 us in per-op overhead (autograd, dispatch, the optimizer's Python). Here the
same maths runs as a dozen BLAS products (numpy's `matmul` with `out=`, into preallocated
arrays) glued by four small numba kernels (bias + ReLU, TD targets + loss + its gradient, ReLU
backward, clipping + Adam), on the QNetwork's flat float32 parameter vector (which its torch
parameters are views of) and on Adam moments that are views of the torch optimizer's own state,
so checkpoints, `state_dict()` and `load_state_dict()` stay torch's. `algorithms.update` keeps
the torch version as the reference; tests check both give the same parameters (float32
rounding only: the sums run in another order). The same inputs give the same bits: the
products run on one BLAS thread (OpenBLAS packs its operands, so their alignment does not
matter either), the kernels are plain loops. ~0.1 ms per update against torch's ~0.7 ms.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np
import torch

from memphis_sumo.agents.networks import LOG_SCALE, QNetwork

_LOG_NORM = np.float32(1.0 / math.log1p(LOG_SCALE))
_F32 = np.float32
_TINY = np.float32(np.finfo(np.float32).tiny)  # smallest normal float32


def _openblas_thread_setter() -> Callable[[int], int] | None:
    """numpy's OpenBLAS `openblas_set_num_threads_local` (this thread only; returns the old
    count), or None where numpy links another BLAS or an OpenBLAS older than 0.3.27.

    Why: OpenBLAS splits a 128x64x64 product over its threads; on a loaded 2-core machine
    waiting for the other thread made an update take 4 ms instead of 0.1 ms.
    """
    libs = Path(np.__file__).parent.parent / "numpy.libs"
    for path in sorted(libs.glob("libscipy_openblas*.so*")) if libs.is_dir() else []:
        try:
            setter = ctypes.CDLL(str(path)).openblas_set_num_threads_local
        except (OSError, AttributeError):
            continue
        setter.argtypes, setter.restype = [ctypes.c_int], ctypes.c_int
        return setter
    return None


_SET_BLAS_THREADS = _openblas_thread_setter()


@numba.njit(cache=True, error_model="numpy")
def _log_inputs(obs, out, log_columns):
    """`QNetwork`'s log input transform, `log1p(1000 x) / log1p(1000)` on the first
    `log_columns` columns (the rays), into `out`; the other columns are copied."""
    for b in range(obs.shape[0]):
        for k in range(log_columns):
            out[b, k] = np.log1p(obs[b, k] * _F32(LOG_SCALE)) * _LOG_NORM
        for k in range(log_columns, obs.shape[1]):
            out[b, k] = obs[b, k]


@numba.njit(cache=True, error_model="numpy")
def _bias_relu(h, bias, relu):
    """`h += bias`, then ReLU in place where `relu` (every layer but the last)."""
    for b in range(h.shape[0]):
        for j in range(h.shape[1]):
            v = h[b, j] + bias[j]
            if relu and v < 0.0:  # NaN stays NaN, as torch.relu
                v = 0.0
            h[b, j] = v


@numba.njit(cache=True, error_model="numpy")
def _td_loss(
    q, q_next, q_next_online, q_target, actions, rewards, terminated, expert, gamma, double_q,
    huber, margin, advantage, delta, g_bias,
):  # fmt: skip
    """TD targets, the loss (mean over the batch) and its gradient w.r.t. the Q-values.

    Targets: `r + gamma * (1 - terminated) * V(s')`, `V(s') = max_a q_next(s', a)`, or with
    `double_q` `q_next(s', argmax_a q_next_online(s', a))`; with `advantage` > 0, minus
    `advantage * (max_a q_target(s, a) - q_target(s, a_taken))`. On rows with `expert` 1, plus
    `algorithms.margin_loss`. `delta` gets dLoss/dQ, `g_bias` its column sums (the last
    layer's bias gradient).
    """
    n_batch, n_actions = q.shape
    g32 = _F32(gamma)
    norm = _F32(1.0 / n_batch) if huber else _F32(2.0 / n_batch)
    delta[:] = 0.0
    g_bias[:] = 0.0
    loss = 0.0
    for b in range(n_batch):
        a_taken = actions[b]
        if a_taken < 0 or a_taken >= n_actions:
            raise ValueError("fast_update: an action index is out of range")
        if double_q:
            best = 0
            for a in range(1, n_actions):
                if q_next_online[b, a] > q_next_online[b, best]:
                    best = a
            value = q_next[b, best]
        else:
            value = q_next[b, 0]
            for a in range(1, n_actions):
                if q_next[b, a] > value or np.isnan(q_next[b, a]):
                    value = q_next[b, a]
        target = rewards[b] + g32 * (_F32(1.0) - terminated[b]) * value
        if advantage > 0.0:
            best_here = q_target[b, 0]
            for a in range(1, n_actions):
                if q_target[b, a] > best_here or np.isnan(q_target[b, a]):
                    best_here = q_target[b, a]
            target = target - _F32(advantage) * (best_here - q_target[b, a_taken])
        d = q[b, a_taken] - target
        if huber:  # smooth L1 with beta 1, as F.smooth_l1_loss
            z = abs(d)
            loss += 0.5 * d * d if z < 1.0 else z - 0.5
            g = -norm if d < -1.0 else (norm if d > 1.0 else norm * d)
        else:
            loss += d * d
            g = d * norm
        delta[b, a_taken] = g
        g_bias[a_taken] += g
        if expert[b] > 0.0:  # max_a [q + margin (a != a_E)] - q[a_E], first maximum as torch
            best = 0
            best_value = q[b, 0] + (_F32(0.0) if a_taken == 0 else _F32(margin))
            for a in range(1, n_actions):
                v = q[b, a] + (_F32(0.0) if a == a_taken else _F32(margin))
                if v > best_value:
                    best, best_value = a, v
            if best != a_taken:
                loss += expert[b] * (best_value - q[b, a_taken])
                g = expert[b] / _F32(n_batch)
                delta[b, best] += g
                g_bias[best] += g
                delta[b, a_taken] -= g
                g_bias[a_taken] -= g
    return loss / n_batch


@numba.njit(cache=True, error_model="numpy")
def _relu_backward(d, h, g_bias):
    """`d` (dLoss/d of a hidden layer's output) through its ReLU, in place; `g_bias` its sums."""
    g_bias[:] = 0.0
    for b in range(d.shape[0]):
        for k in range(d.shape[1]):
            if h[b, k] <= 0.0:
                d[b, k] = 0.0
            g_bias[k] += d[b, k]


@numba.njit(cache=True, error_model="numpy")
def _clip_and_adam(theta, grad, exp_avg, exp_avg_sq, steps, max_grad_norm, lr, beta1, beta2, eps):
    """`clip_grad_norm_` (if `max_grad_norm > 0`), then torch's fused CPU Adam step, in place.

    As torch: float32 moments and update, the bias corrections in double precision. One
    difference: a moment below float32's smallest normal number (1.2e-38) is stored as 0.
    Moments of parameters whose gradient stays 0 (dead ReLU units) decay through that range,
    and x86 computes on subnormals ~100x slower (it made this step 20 us instead of 3); the
    parameter step such a moment gives is < 1e-30, far below a float32 parameter's rounding.
    """
    if max_grad_norm > 0.0:
        total = 0.0
        for i in range(grad.shape[0]):
            total += float(grad[i]) * float(grad[i])
        coef = _F32(max_grad_norm) / (_F32(math.sqrt(total)) + _F32(1e-6))
        if not coef >= 1.0:  # torch multiplies by min(coef, 1) (NaN included)
            for i in range(grad.shape[0]):
                grad[i] *= coef
    for i in range(steps.shape[0]):
        steps[i] += 1.0
    step = int(steps[0])
    step_size = _F32(lr / (1.0 - beta1**step))
    bc2_sqrt = _F32(math.sqrt(1.0 - beta2**step))
    b1, b2, e = _F32(beta1), _F32(beta2), _F32(eps)
    c1, c2 = _F32(1.0 - beta1), _F32(1.0 - beta2)
    for i in range(theta.shape[0]):
        g = grad[i]
        m = exp_avg[i] * b1 + g * c1
        v = exp_avg_sq[i] * b2 + g * g * c2
        if abs(m) < _TINY:  # a dead unit's moments decay through the subnormals: store 0
            m = _F32(0.0)
        if v < _TINY:
            v = _F32(0.0)
        exp_avg[i] = m
        exp_avg_sq[i] = v
        theta[i] = theta[i] - step_size * m / (np.sqrt(v) / bc2_sqrt + e)


class FlatAdam(torch.optim.Adam):
    """torch's Adam on a QNetwork, its moments kept in flat float32 vectors for `fast_update`.

    The per-parameter state tensors (`exp_avg`, `exp_avg_sq`, `step`) are views of those
    vectors, so `step()` (torch's fused Adam), `state_dict()` and `load_state_dict()` are
    torch's own and a torch Adam state_dict (e.g. in an older last.pt) loads unchanged.
    """

    def __init__(self, net: QNetwork, lr: float, fused: bool | None = True) -> None:
        super().__init__(net.parameters(), lr=lr, fused=fused)
        self.net = net
        size = net.flat_parameters().numel()
        self.exp_avg = torch.zeros(size)
        self.exp_avg_sq = torch.zeros(size)
        self.steps = torch.zeros(len(self.param_groups[0]["params"]))
        self._views = (self.exp_avg.numpy(), self.exp_avg_sq.numpy(), self.steps.numpy())
        self._bind_state()
        self._work: dict[int, _Workspace] = {}

    def _bind_state(self) -> None:
        """Point each parameter's torch Adam state at its slice of the flat vectors."""
        offset = 0
        for i, p in enumerate(self.param_groups[0]["params"]):
            n = p.numel()
            self.state[p] = {
                "step": self.steps[i],
                "exp_avg": self.exp_avg[offset : offset + n].view_as(p),
                "exp_avg_sq": self.exp_avg_sq[offset : offset + n].view_as(p),
            }
            offset += n

    def load_state_dict(self, state_dict: dict) -> None:
        """torch's load, then its tensors copied into the flat vectors (missing state: zeros)."""
        super().load_state_dict(state_dict)
        loaded = dict(self.state)
        offset = 0
        with torch.no_grad():
            for i, p in enumerate(self.param_groups[0]["params"]):
                n = p.numel()
                st = loaded.get(p)
                if st:
                    for key, flat in (("exp_avg", self.exp_avg), ("exp_avg_sq", self.exp_avg_sq)):
                        if st[key].numel() != n:
                            raise ValueError(
                                f"optimizer state {key} of parameter {i} has "
                                f"{st[key].numel()} values, expected {n}"
                            )
                        flat[offset : offset + n] = st[key].reshape(-1)
                    self.steps[i] = float(st["step"])
                else:
                    self.exp_avg[offset : offset + n] = 0.0
                    self.exp_avg_sq[offset : offset + n] = 0.0
                    self.steps[i] = 0.0
                offset += n
        self._bind_state()

    def fast_step_supported(self) -> bool:
        """Plain Adam (no weight decay, amsgrad, ...; a number as lr): what `fast_update` does."""
        if len(self.param_groups) != 1:
            return False
        group = self.param_groups[0]
        special = ("weight_decay", "amsgrad", "maximize", "differentiable", "capturable")
        lr = group["lr"]
        number = isinstance(lr, (int, float)) and not isinstance(lr, bool)
        return number and not any(group.get(key) for key in special)

    def workspace(self, n_batch: int) -> _Workspace:
        """Work arrays for a batch of `n_batch` (kept per batch size)."""
        work = self._work.get(n_batch)
        if work is None:
            work = self._work[n_batch] = _Workspace(self.net, n_batch)
        return work


class _Workspace:
    """Preallocated activations, gradients and their per-layer views for one batch size."""

    def __init__(self, net: QNetwork, n_batch: int) -> None:
        sizes = [net.obs_size, *net.hidden_sizes, net.n_actions]

        def activations() -> list[np.ndarray]:
            return [np.zeros((n_batch, width), np.float32) for width in sizes]

        self.acts, self.acts_next, self.acts_next_online, self.acts_target = (
            activations(),
            activations(),
            activations(),
            activations(),
        )
        self.deltas = activations()[1:]  # dLoss/d(output of layer l)
        self.grad = np.zeros(net.flat.numel(), np.float32)
        self.grad_layers = _layer_views(self.grad, sizes)


def _layer_views(flat: np.ndarray, sizes: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """`(weight (out, in), bias (out,))` views of each layer in a flat parameter vector."""
    views, offset = [], 0
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        weight = flat[offset : offset + n_out * n_in].reshape(n_out, n_in)
        offset += n_out * n_in
        views.append((weight, flat[offset : offset + n_out]))
        offset += n_out
    return views


def numpy_layers(net: QNetwork) -> list[tuple[np.ndarray, np.ndarray]]:
    """`net`'s layers as numpy views of its flat parameters (cached on the net; the caller
    checks `net.has_flat_parameters()`)."""
    flat = net.flat
    cached = getattr(net, "_numpy_layers", None)
    if cached is None or cached[0] is not flat:
        sizes = [net.obs_size, *net.hidden_sizes, net.n_actions]
        cached = (flat, _layer_views(flat.numpy(), sizes))
        net._numpy_layers = cached  # plain attribute: not a parameter, not in state_dict
    return cached[1]


def _forward(
    layers: list[tuple[np.ndarray, np.ndarray]],
    obs: np.ndarray,
    acts: list[np.ndarray],
    log_columns: int,
) -> np.ndarray:
    """Q-values of `obs` into `acts[-1]`; `acts[l]` is layer l's input (acts[0] the obs)."""
    if log_columns:
        _log_inputs(obs, acts[0], log_columns)
        x = acts[0]
    else:
        x = acts[0] = obs
    last = len(layers) - 1
    for i, (weight, bias) in enumerate(layers):
        h = acts[i + 1]
        np.matmul(x, weight.T, out=h)
        _bias_relu(h, bias, i < last)
        x = h
    return x


def same_architecture(a: QNetwork, b: QNetwork) -> bool:
    """Whether `b` is laid out like `a` (so its flat vector reads with `a`'s layout)."""
    return a is b or (
        a.obs_size == b.obs_size
        and a.n_actions == b.n_actions
        and a.hidden_sizes == b.hidden_sizes
        and a.input_transform == b.input_transform
        and a.log_columns == b.log_columns
    )


def fast_update(
    online: QNetwork,
    target: QNetwork,
    optimizer: FlatAdam,
    obs: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    next_obs: np.ndarray,
    terminated: np.ndarray,
    expert: np.ndarray,
    *,
    gamma: float,
    double_q: bool,
    loss: str,
    max_grad_norm: float,
    margin: float = 0.0,
    advantage: float = 0.0,
) -> float:
    """`algorithms.torch_update`'s step on numpy arrays (float32, actions int64); the loss.
    `expert`: 1.0 on the rows the large-margin loss applies to (all zeros: none)."""
    if not (online.has_flat_parameters() and target.has_flat_parameters()):
        raise RuntimeError("fast_update: a QNetwork's parameters are no longer its flat vector")
    threads = _SET_BLAS_THREADS(1) if _SET_BLAS_THREADS is not None else None
    try:
        group = optimizer.param_groups[0]
        work = optimizer.workspace(obs.shape[0])
        log_columns = online.log_columns if online.input_transform == "log" else 0
        layers = numpy_layers(online)
        # -- forward: target values of the next states, then the online Q-values ------------
        q_next = _forward(numpy_layers(target), next_obs, work.acts_next, log_columns)
        q_next_online = q_next
        if double_q:
            q_next_online = _forward(layers, next_obs, work.acts_next_online, log_columns)
        q_target = q_next  # read only with advantage learning
        if advantage > 0.0:
            q_target = _forward(numpy_layers(target), obs, work.acts_target, log_columns)
        q = _forward(layers, obs, work.acts, log_columns)
        # -- loss, then backward layer by layer into the flat gradient -----------------------
        deltas, grads, acts = work.deltas, work.grad_layers, work.acts
        last = len(layers) - 1
        value = _td_loss(
            q,
            q_next,
            q_next_online,
            q_target,
            actions,
            rewards,
            terminated,
            expert,
            gamma,
            double_q,
            loss == "huber",
            margin,
            advantage,
            deltas[last],
            grads[last][1],
        )
        for i in range(last, -1, -1):
            np.matmul(deltas[i].T, acts[i], out=grads[i][0])
            if i > 0:
                np.matmul(deltas[i], layers[i][0], out=deltas[i - 1])
                _relu_backward(deltas[i - 1], acts[i], grads[i - 1][1])
        # -- clipping and Adam, in place on the parameters and the optimizer's moments -------
        beta1, beta2 = group["betas"]
        exp_avg, exp_avg_sq, steps = optimizer._views
        _clip_and_adam(
            online.flat.numpy(),  # the parameters' memory (checked above)
            work.grad,
            exp_avg,
            exp_avg_sq,
            steps,
            float(max_grad_norm),
            float(group["lr"]),
            float(beta1),
            float(beta2),
            float(group["eps"]),
        )
        return float(value)
    finally:
        if threads is not None:
            _SET_BLAS_THREADS(threads)
