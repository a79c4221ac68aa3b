"""The DQN update (TD targets, loss, backward, gradient clipping, Adam) as one numba call.

The 7-64-64-3 network's update is ~5 M floating-point operations at batch 128, so torch spends
most of its ~700 us in per-op overhead (autograd, dispatch, the optimizer's Python). This
module does the same maths in one compiled call on the QNetwork's flat float32 parameter
vector (`QNetwork.flat_parameters`, which its torch parameters are views of) and on Adam
moments that are views of the torch optimizer's own state, so checkpoints, `state_dict()` and
`load_state_dict()` stay torch's. `algorithms.update` keeps the torch version as the
reference; tests check both give the same parameters after many updates (float32 rounding
only: the sums run in another order).

Layout: activations are batch-major `(B, width)`; each layer's inner loop runs over a
contiguous feature axis, so it vectorises without reassociating any sum (every output is
accumulated in the same order on every call: deterministic, and the compiled code uses FMA
where the CPU has it). ReLU zeros are skipped (their products are zero).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch

from memphis_sumo.agents.networks import LOG_SCALE, QNetwork

_LOG_NORM = np.float32(1.0 / math.log1p(LOG_SCALE))
_F32 = np.float32


@numba.njit(cache=True, fastmath={"contract"}, inline="always")
def _acc_rows(out, coefs, idx, n, rows):
    """`out += sum(coefs[i] * rows[idx[i]] for i < n)`, in that order, four rows per pass.

    The one inner loop of every product here: it runs over `out`'s contiguous axis, so it
    vectorises without reordering any sum; the four-row passes cut its loads and stores
    (more rows per pass exceed LLVM's runtime alias checks and it stops vectorising).
    """
    m = out.shape[0]
    i = 0
    while i + 4 <= n:
        c0, c1, c2, c3 = coefs[i], coefs[i + 1], coefs[i + 2], coefs[i + 3]
        r0, r1, r2, r3 = rows[idx[i]], rows[idx[i + 1]], rows[idx[i + 2]], rows[idx[i + 3]]
        for j in range(m):
            out[j] += c0 * r0[j] + c1 * r1[j] + c2 * r2[j] + c3 * r3[j]
        i += 4
    while i < n:
        c0, r0 = coefs[i], rows[idx[i]]
        for j in range(m):
            out[j] += c0 * r0[j]
        i += 1


@numba.njit(cache=True, inline="always")
def _nonzeros(values, idx, coefs):
    """Indices and values of the nonzero entries of `values` (ReLU zeros add nothing)."""
    n = 0
    for k in range(values.shape[0]):  # branch-free: ReLU zeros are unpredictable
        v = values[k]
        idx[n] = k
        coefs[n] = v
        n += v != 0.0
    return n


@numba.njit(cache=True, inline="always")
def _matrix(flat, offset, n_rows, n_cols):
    """The `(n_rows, n_cols)` row-major matrix stored in `flat` at `offset` (a view)."""
    return flat[offset : offset + n_rows * n_cols].reshape((n_rows, n_cols))


@numba.njit(cache=True, inline="always")
def _width(layout, layer):
    """Width of activation `layer`: 0 is the input, `l + 1` the output of linear layer `l`."""
    return layout[0, 3] if layer == 0 else layout[layer - 1, 2]


@numba.njit(cache=True, inline="always")
def _layer(acts, layout, layer, n_batch):
    """Activation `layer` as a contiguous `(n_batch, width)` view of the flat `acts`."""
    offset = 0
    for i in range(layer):
        offset += n_batch * _width(layout, i)
    return _matrix(acts, offset, n_batch, _width(layout, layer))


@numba.njit(cache=True)
def _transpose_weights(theta, layout, wt):
    """`wt` holds each layer's weight matrix transposed, `(in, out)`, at the same offset."""
    for layer in range(layout.shape[0]):
        w_off, n_out, n_in = layout[layer, 0], layout[layer, 2], layout[layer, 3]
        w = _matrix(theta, w_off, n_out, n_in)
        w_t = _matrix(wt, w_off, n_in, n_out)
        for j in range(n_out):
            for k in range(n_in):
                w_t[k, j] = w[j, k]


@numba.njit(cache=True, fastmath={"contract"})
def _forward(theta, wt, layout, obs, acts, idx, coefs, log_inputs):
    """Q-values of `obs` (B, I) into activation L; activation l is layer l's input (post-ReLU)."""
    n_batch, n_in0 = obs.shape
    x0 = _layer(acts, layout, 0, n_batch)
    for b in range(n_batch):
        for k in range(n_in0):
            v = obs[b, k]
            if log_inputs:
                v = np.log1p(v * _F32(LOG_SCALE)) * _LOG_NORM
            x0[b, k] = v
    n_layers = layout.shape[0]
    for layer in range(n_layers):
        w_off, b_off = layout[layer, 0], layout[layer, 1]
        n_out, n_in = layout[layer, 2], layout[layer, 3]
        w_t = _matrix(wt, w_off, n_in, n_out)
        bias = theta[b_off : b_off + n_out]
        relu = layer < n_layers - 1
        src = _layer(acts, layout, layer, n_batch)
        dst = _layer(acts, layout, layer + 1, n_batch)
        for b in range(n_batch):
            row = dst[b]
            row[:] = 0.0
            n = _nonzeros(src[b], idx, coefs)
            _acc_rows(row, coefs, idx, n, w_t)
            for j in range(n_out):
                v = row[j] + bias[j]
                if relu and v < 0.0:
                    v = 0.0
                row[j] = v


@numba.njit(cache=True, fastmath={"contract"})
def _dqn_update(
    theta,
    theta_target,
    wt,
    wt_target,
    layout,
    obs,
    actions,
    rewards,
    next_obs,
    terminated,
    acts,
    acts_next,
    delta,
    delta_prev,
    grad,
    exp_avg,
    exp_avg_sq,
    steps,
    gamma,
    double_q,
    huber,
    max_grad_norm,
    lr,
    beta1,
    beta2,
    eps,
    log_inputs,
):
    """One DQN step in place on `theta`, `exp_avg`, `exp_avg_sq`, `steps`; returns the loss."""
    n_batch = obs.shape[0]
    n_layers = layout.shape[0]
    n_actions = layout[n_layers - 1, 2]
    width = n_batch
    for layer in range(n_layers + 1):
        width = max(width, _width(layout, layer))
    idx = np.empty(width, dtype=np.int64)
    coefs = np.empty(width, dtype=np.float32)
    q_next = _layer(acts_next, layout, n_layers, n_batch)
    q_now = _layer(acts, layout, n_layers, n_batch)
    # -- TD targets: r + gamma * (1 - terminated) * V(s') ------------------------------------
    _transpose_weights(theta, layout, wt)
    best = np.zeros(n_batch, dtype=np.int64)
    if double_q:  # the online net picks the next action
        _forward(theta, wt, layout, next_obs, acts_next, idx, coefs, log_inputs)
        for b in range(n_batch):
            q = q_next[b]
            for a in range(1, n_actions):
                if q[a] > q[best[b]]:
                    best[b] = a
    _transpose_weights(theta_target, layout, wt_target)
    _forward(theta_target, wt_target, layout, next_obs, acts_next, idx, coefs, log_inputs)
    targets = np.empty(n_batch, dtype=np.float32)
    g32 = _F32(gamma)
    for b in range(n_batch):
        q = q_next[b]
        if double_q:
            value = q[best[b]]
        else:
            value = q[0]
            for a in range(1, n_actions):
                if q[a] > value or np.isnan(q[a]):
                    value = q[a]
        targets[b] = rewards[b] + g32 * (_F32(1.0) - terminated[b]) * value
    # -- loss and its gradient w.r.t. the taken action's Q-value -----------------------------
    _forward(theta, wt, layout, obs, acts, idx, coefs, log_inputs)
    d_out = _matrix(delta, 0, n_batch, n_actions)
    d_out[:] = 0.0
    loss = 0.0
    if huber:
        norm = _F32(1.0 / n_batch)
    else:
        norm = _F32(2.0 / n_batch)
    for b in range(n_batch):
        if actions[b] < 0 or actions[b] >= n_actions:
            raise ValueError("fast_update: an action index is out of range")
        d = q_now[b, actions[b]] - targets[b]
        if huber:
            z = abs(d)
            loss += 0.5 * d * d if z < 1.0 else z - 0.5
            if d < -1.0:
                g = -norm
            elif d > 1.0:
                g = norm
            else:
                g = norm * d
        else:
            loss += d * d
            g = d * norm
        d_out[b, actions[b]] = g
    # -- backward ---------------------------------------------------------------------------
    grad[:] = 0.0
    for layer in range(n_layers - 1, -1, -1):
        w_off, b_off = layout[layer, 0], layout[layer, 1]
        n_out, n_in = layout[layer, 2], layout[layer, 3]
        x = _layer(acts, layout, layer, n_batch)
        d_out = _matrix(delta, 0, n_batch, n_out)
        g_w = _matrix(grad, w_off, n_out, n_in)
        # dW = delta^T x, summed over the batch in order; the inner loop over the longer axis
        if n_out >= n_in:
            g_t = _matrix(wt_target, w_off, n_in, n_out)  # scratch (redone every update)
            for k in range(n_in):
                g_t[k] = 0.0
                n = _nonzeros(x[:, k], idx, coefs)
                _acc_rows(g_t[k], coefs, idx, n, d_out)
            for j in range(n_out):
                for k in range(n_in):
                    g_w[j, k] = g_t[k, j]
        else:
            for j in range(n_out):
                n = _nonzeros(d_out[:, j], idx, coefs)
                _acc_rows(g_w[j], coefs, idx, n, x)
        g_b = grad[b_off : b_off + n_out]
        for b in range(n_batch):
            for j in range(n_out):
                g_b[j] += d_out[b, j]
        if layer > 0:  # gradient w.r.t. this layer's input, through the previous ReLU
            w = _matrix(theta, w_off, n_out, n_in)
            d_prev = _matrix(delta_prev, 0, n_batch, n_in)
            for b in range(n_batch):
                d_in = d_prev[b]
                d_in[:] = 0.0
                n = _nonzeros(d_out[b], idx, coefs)
                _acc_rows(d_in, coefs, idx, n, w)
                for k in range(n_in):
                    if x[b, k] <= 0.0:
                        d_in[k] = 0.0
            delta, delta_prev = delta_prev, delta
    # -- gradient clipping (torch.nn.utils.clip_grad_norm_) ----------------------------------
    if max_grad_norm > 0.0:
        total = 0.0
        for i in range(grad.shape[0]):
            total += float(grad[i]) * float(grad[i])
        coef = _F32(max_grad_norm) / (_F32(math.sqrt(total)) + _F32(1e-6))
        if not coef >= 1.0:  # torch multiplies by min(coef, 1) (NaN included)
            for i in range(grad.shape[0]):
                grad[i] *= coef
    # -- Adam (torch's fused CPU kernel: float32 moments, double bias corrections) ------------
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
        exp_avg[i] = m
        exp_avg_sq[i] = v
        theta[i] = theta[i] - step_size * m / (np.sqrt(v) / bc2_sqrt + e)
    return loss / n_batch


def layer_layout(net: QNetwork) -> np.ndarray:
    """`(layers, 4)` int64: weight offset, bias offset, outputs, inputs of each linear layer."""
    rows, offset = [], 0
    linears = [m for m in net.layers if isinstance(m, torch.nn.Linear)]
    for linear in linears:
        n_out, n_in = linear.weight.shape
        rows.append((offset, offset + n_out * n_in, n_out, n_in))
        offset += n_out * n_in + n_out
    return np.asarray(rows, dtype=np.int64)


class FlatAdam(torch.optim.Adam):
    """torch's Adam on a QNetwork, its moments kept in flat float32 vectors for `fast_update`.

    The per-parameter state tensors (`exp_avg`, `exp_avg_sq`, `step`) are views of those
    vectors, so `step()` (torch's fused Adam), `state_dict()` and `load_state_dict()` are
    torch's own and a torch Adam state_dict (e.g. in an older last.pt) loads unchanged.
    """

    def __init__(self, net: QNetwork, lr: float, fused: bool | None = True) -> None:
        super().__init__(net.parameters(), lr=lr, fused=fused)
        self.net = net
        self.layout = layer_layout(net)
        size = net.flat_parameters().numel()
        self.exp_avg = torch.zeros(size)
        self.exp_avg_sq = torch.zeros(size)
        self.steps = torch.zeros(len(self.param_groups[0]["params"]))
        self._views = (self.exp_avg.numpy(), self.exp_avg_sq.numpy(), self.steps.numpy())
        self._bind_state()
        self._scratch: dict[int, tuple[np.ndarray, ...]] = {}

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
        """Plain Adam (no weight decay, amsgrad, maximize) on one group of the net's params."""
        if len(self.param_groups) != 1:
            return False
        group = self.param_groups[0]
        plain = not (group["weight_decay"] or group["amsgrad"] or group["maximize"])
        return plain and isinstance(group["lr"], float) and not torch.is_tensor(group["lr"])

    def scratch(self, n_batch: int) -> tuple[np.ndarray, ...]:
        """Work arrays for a batch of `n_batch` (kept per batch size)."""
        if n_batch not in self._scratch:
            widths = [int(self.layout[0, 3]), *(int(w) for w in self.layout[:, 2])]
            size = self.exp_avg.numel()
            self._scratch[n_batch] = (
                np.zeros(size, np.float32),  # wt
                np.zeros(size, np.float32),  # wt_target
                np.zeros(n_batch * sum(widths), np.float32),  # acts (all layers, flat)
                np.zeros(n_batch * sum(widths), np.float32),  # acts_next
                np.zeros(n_batch * max(widths), np.float32),  # delta
                np.zeros(n_batch * max(widths), np.float32),  # delta_prev
                np.zeros(size, np.float32),  # grad
            )
        return self._scratch[n_batch]


def same_architecture(a: QNetwork, b: QNetwork) -> bool:
    """Whether `b` is laid out like `a` (so its flat vector reads with `a`'s layout)."""
    return a is b or (
        a.obs_size == b.obs_size
        and a.n_actions == b.n_actions
        and a.hidden_sizes == b.hidden_sizes
        and a.input_transform == b.input_transform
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
    *,
    gamma: float,
    double_q: bool,
    loss: str,
    max_grad_norm: float,
) -> float:
    """The compiled update on numpy arrays (float32, actions int64); returns the loss."""
    group = optimizer.param_groups[0]
    beta1, beta2 = group["betas"]
    exp_avg, exp_avg_sq, steps = optimizer._views
    wt, wt_target, acts, acts_next, delta, delta_prev, grad = optimizer.scratch(obs.shape[0])
    return _dqn_update(
        online.flat_parameters().numpy(),
        target.flat_parameters().numpy(),
        wt,
        wt_target,
        optimizer.layout,
        obs,
        actions,
        rewards,
        next_obs,
        terminated,
        acts,
        acts_next,
        delta,
        delta_prev,
        grad,
        exp_avg,
        exp_avg_sq,
        steps,
        float(gamma),
        bool(double_q),
        loss == "huber",
        float(max_grad_norm),
        float(group["lr"]),
        float(beta1),
        float(beta2),
        float(group["eps"]),
        online.input_transform == "log",
    )
