"""The compiled DQN update against the torch reference: same parameters, same Adam state.

Tolerance: float32 rounding only (the products sum in another order), ~1e-7 per update; the
tests allow 1e-5 after 30 updates. Longer runs can drift apart by up to the learning rate
per update once a ReLU pre-activation within rounding of 0 takes the other side (then one
sample's gradient through that unit differs); the lockstep test re-syncs every update so that
it checks each of 60 updates on its own.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from memphis_sumo.agents.algorithms import make_optimizer, torch_update, update
from memphis_sumo.agents.buffer import Batch, ReplayBuffer, batch_from_arrays
from memphis_sumo.agents.fast_update import FlatAdam
from memphis_sumo.agents.networks import NumpyActor, QNetwork

GAMMA = 0.97
LR = 1e-3
CONFIGS = [
    (loss, double_q, clip, transform)
    for loss in ("mse", "huber")
    for double_q in (False, True)
    for clip in (0.0, 1.0)  # 1.0 clips (the gradient norms here are ~2-30)
    for transform in ("identity", "log")
]


def _batch(gen: torch.Generator, n: int = 128) -> Batch:
    return Batch(
        obs=torch.rand(n, 7, generator=gen),
        actions=torch.randint(0, 3, (n,), generator=gen),
        rewards=torch.randn(n, generator=gen) * 5,
        next_obs=torch.rand(n, 7, generator=gen),
        terminated=(torch.rand(n, generator=gen) < 0.1).float(),
        truncated=torch.zeros(n),
    )


def _nets(transform: str = "identity", seed: int = 0) -> tuple[QNetwork, QNetwork]:
    torch.manual_seed(seed)
    online = QNetwork(input_transform=transform)
    target = QNetwork(input_transform=transform)
    target.load_state_dict(online.state_dict())
    return online, target


def _moments(opt: torch.optim.Optimizer, net: QNetwork, key: str) -> torch.Tensor:
    return torch.cat([opt.state[p][key].reshape(-1) for p in net.parameters()])


def _run(fast: bool, config, updates: int, seed: int = 0):
    loss, double_q, clip, transform = config
    online, target = _nets(transform, seed)
    opt = make_optimizer(online, LR, fast=fast)
    step = update if fast else torch_update
    gen = torch.Generator().manual_seed(seed + 1)
    losses = []
    for i in range(updates):
        value = step(
            online, target, opt, _batch(gen), gamma=GAMMA, double_q=double_q, loss=loss,
            max_grad_norm=clip,
        )  # fmt: skip
        losses.append(value.item())
        if i % 10 == 9:
            target.load_state_dict(online.state_dict())
    return online, opt, losses


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: "-".join(map(str, c)))
def test_fast_update_matches_torch_after_30_updates(config):
    fast_net, fast_opt, fast_losses = _run(True, config, 30)
    ref_net, ref_opt, ref_losses = _run(False, config, 30)
    assert isinstance(fast_opt, FlatAdam) and not isinstance(ref_opt, FlatAdam)
    torch.testing.assert_close(fast_net.flat, ref_net.flat, rtol=0, atol=1e-5)
    for key in ("exp_avg", "exp_avg_sq"):
        torch.testing.assert_close(
            _moments(fast_opt, fast_net, key), _moments(ref_opt, ref_net, key), rtol=1e-3, atol=1e-8
        )
    np.testing.assert_allclose(fast_losses, ref_losses, rtol=1e-5)
    assert fast_net.flat.ne(_nets(config[3])[0].flat).any()  # it did learn something


@pytest.mark.parametrize("config", CONFIGS[::5], ids=lambda c: "-".join(map(str, c)))
def test_fast_update_matches_torch_step_by_step(config):
    """60 updates, each from the same state (the reference's, copied over)."""
    loss, double_q, clip, transform = config
    ref, target = _nets(transform)
    fast = QNetwork(input_transform=transform)
    ref_opt = make_optimizer(ref, LR, fast=False)
    fast_opt = make_optimizer(fast, LR)
    gen = torch.Generator().manual_seed(5)
    for i in range(60):
        fast.load_state_dict(ref.state_dict())
        fast_opt.load_state_dict(ref_opt.state_dict())
        batch = _batch(gen)
        kwargs = {"gamma": GAMMA, "double_q": double_q, "loss": loss, "max_grad_norm": clip}
        a = torch_update(ref, target, ref_opt, batch, **kwargs).item()
        b = update(fast, target, fast_opt, batch, **kwargs).item()
        assert b == pytest.approx(a, rel=1e-5)
        torch.testing.assert_close(fast.flat, ref.flat, rtol=0, atol=2e-6)
        if i % 20 == 19:
            target.load_state_dict(ref.state_dict())


def test_vanilla_nn_online_path_matches_torch():
    """No target network (the online net bootstraps itself), one transition per update."""
    fast, _ = _nets()
    ref, _ = _nets()
    fast_opt, ref_opt = make_optimizer(fast, LR), make_optimizer(ref, LR, fast=False)
    rng = np.random.default_rng(3)
    for _ in range(30):
        batch = batch_from_arrays(
            rng.random((1, 7)), rng.integers(0, 3, 1), rng.normal(size=1),
            rng.random((1, 7)), rng.random(1) < 0.2, np.zeros(1, dtype=bool),
        )  # fmt: skip
        a = update(fast, fast, fast_opt, batch, gamma=GAMMA, double_q=False).item()
        b = torch_update(ref, ref, ref_opt, batch, gamma=GAMMA, double_q=False).item()
        assert a == pytest.approx(b, rel=1e-5, abs=1e-7)
    torch.testing.assert_close(fast.flat, ref.flat, rtol=0, atol=1e-5)


def test_same_seed_same_bits_and_actor_follows():
    config = ("huber", True, 10.0, "log")
    a, _, losses_a = _run(True, config, 20, seed=4)
    b, _, losses_b = _run(True, config, 20, seed=4)
    assert torch.equal(a.flat, b.flat) and losses_a == losses_b
    obs = np.random.default_rng(0).random((5, 7), dtype=np.float32)
    expected = a(torch.from_numpy(obs)).detach().numpy()
    np.testing.assert_allclose(NumpyActor(a)(obs), expected, atol=1e-5)


def test_resume_through_a_checkpoint_continues_bit_for_bit():
    """state_dicts saved and loaded as last.pt does (weights_only) continue exactly."""
    net, target = _nets()
    opt = make_optimizer(net, LR)
    gen = torch.Generator().manual_seed(2)
    batches = [_batch(gen) for _ in range(30)]
    for batch in batches[:20]:
        update(net, target, opt, batch, gamma=GAMMA, double_q=False, loss="huber")
    buffer = io.BytesIO()
    torch.save({"q": net.state_dict(), "opt": opt.state_dict()}, buffer)
    buffer.seek(0)
    saved = torch.load(buffer, weights_only=True)
    resumed = QNetwork()
    resumed.load_state_dict(saved["q"])
    resumed_opt = make_optimizer(resumed, LR)
    resumed_opt.load_state_dict(saved["opt"])
    for batch in batches[20:]:
        update(net, target, opt, batch, gamma=GAMMA, double_q=False, loss="huber")
        update(resumed, target, resumed_opt, batch, gamma=GAMMA, double_q=False, loss="huber")
    assert torch.equal(net.flat, resumed.flat)
    assert torch.equal(
        _moments(opt, net, "exp_avg_sq"), _moments(resumed_opt, resumed, "exp_avg_sq")
    )


def test_torch_adam_state_of_an_old_checkpoint_loads_and_both_ways():
    """A plain torch Adam state_dict (as in last.pt before the fast path) resumes the fast
    path; a FlatAdam state_dict loads into torch's Adam."""
    old, target = _nets()
    old_opt = make_optimizer(old, LR, fast=False)
    gen = torch.Generator().manual_seed(6)
    batches = [_batch(gen) for _ in range(25)]
    for batch in batches[:15]:
        torch_update(old, target, old_opt, batch, gamma=GAMMA, double_q=False)
    new = QNetwork()
    new.load_state_dict(old.state_dict())
    new_opt = make_optimizer(new, LR)
    new_opt.load_state_dict(old_opt.state_dict())
    back = torch.optim.Adam(QNetwork().parameters(), lr=LR)
    back.load_state_dict(new_opt.state_dict())  # the saved format is torch's own
    for batch in batches[15:]:
        torch_update(old, target, old_opt, batch, gamma=GAMMA, double_q=False)
        update(new, target, new_opt, batch, gamma=GAMMA, double_q=False)
    torch.testing.assert_close(new.flat, old.flat, rtol=0, atol=1e-5)
    assert float(new_opt.state[next(new.parameters())]["step"]) == 25.0
    with pytest.raises(ValueError, match="expected 512|doesn't match"):
        make_optimizer(QNetwork(hidden_sizes=(8,)), LR).load_state_dict(old_opt.state_dict())


def test_torch_step_on_flat_adam_shares_its_state():
    """`FlatAdam.step()` (torch's fused Adam, the fallback) and the fast path interleave."""
    mixed, target = _nets()
    ref, _ = _nets()
    mixed_opt, ref_opt = make_optimizer(mixed, LR), make_optimizer(ref, LR, fast=False)
    gen = torch.Generator().manual_seed(7)
    for i in range(20):
        batch = _batch(gen)
        step = torch_update if i % 2 else update
        step(mixed, target, mixed_opt, batch, gamma=GAMMA, double_q=False)
        torch_update(ref, target, ref_opt, batch, gamma=GAMMA, double_q=False)
    torch.testing.assert_close(mixed.flat, ref.flat, rtol=0, atol=1e-5)


def test_fallbacks_to_torch_and_rebound_parameters():
    net, target = _nets()
    plain = torch.optim.Adam(net.parameters(), lr=LR)
    ref, _ = _nets()
    ref_opt = torch.optim.Adam(ref.parameters(), lr=LR)
    batch = _batch(torch.Generator().manual_seed(8))
    update(net, target, plain, batch, gamma=GAMMA, double_q=False)
    torch_update(ref, target, ref_opt, batch, gamma=GAMMA, double_q=False)
    assert torch.equal(net.flat, ref.flat)  # not a FlatAdam: the torch path, same bits
    doubled, doubled_target = _nets()
    doubled.double()  # rebinds the parameters: no flat vector any more, torch's Adam
    with pytest.raises(RuntimeError, match="no longer views"):
        doubled.flat_parameters()
    opt = make_optimizer(doubled, LR)
    assert not isinstance(opt, FlatAdam)
    double_batch = Batch(
        *(t.double() if t is not None and t.is_floating_point() else t for t in batch)
    )
    update(doubled, doubled_target.double(), opt, double_batch, gamma=GAMMA, double_q=False)


def test_subnormal_moments_are_stored_as_zero():
    """Adam moments of parameters without gradient decay to 0 without passing subnormals."""
    net, target = _nets()
    opt = make_optimizer(net, LR)
    gen = torch.Generator().manual_seed(9)
    batch = _batch(gen)._replace(actions=torch.zeros(128, dtype=torch.int64))  # only action 0
    update(net, target, opt, batch, gamma=GAMMA, double_q=False)
    last_bias = list(net.parameters())[-1]
    m = opt.state[last_bias]["exp_avg"]
    m[1:] = 1.5e-38  # actions 1, 2: never taken, no gradient: m decays by 0.9 per update
    for expected in (1.35e-38, 1.215e-38, 0.0):
        update(net, target, opt, batch, gamma=GAMMA, double_q=False)
        assert m[1:].tolist() == pytest.approx([expected] * 2, rel=1e-5, abs=0)
    assert torch.finfo(torch.float32).tiny > 1.2e-38 * 0.9


def test_update_switch(monkeypatch):
    """MEMPHIS_SUMO_UPDATE=torch (read into algorithms.FAST_UPDATE) turns the fast path off."""
    import memphis_sumo.agents.algorithms as algorithms

    assert isinstance(make_optimizer(QNetwork(), LR), FlatAdam)
    monkeypatch.setattr(algorithms, "FAST_UPDATE", False)
    assert not isinstance(make_optimizer(QNetwork(), LR), FlatAdam)
    assert isinstance(make_optimizer(QNetwork(), LR, fast=True), FlatAdam)


def test_replay_batches_take_the_fast_path():
    buffer = ReplayBuffer(500, 7, seed=0)
    rng = np.random.default_rng(1)
    buffer.add(rng.random((300, 7)), rng.integers(0, 3, 300), rng.normal(size=300),
               rng.random((300, 7)), rng.random(300) < 0.1, np.zeros(300, bool))  # fmt: skip
    net, target = _nets()
    opt = make_optimizer(net, LR)
    before = opt.exp_avg.clone()
    update(net, target, opt, buffer.sample(128), gamma=GAMMA, double_q=False)
    assert not torch.equal(opt.exp_avg, before)  # the flat moments moved: the fast path ran
    assert float(opt.steps[0]) == 1.0


def _run_with_expert_rows(
    fast: bool, seed: int, expert_share: float, sync_every: int = 0, **kwargs
) -> tuple[torch.Tensor, list[float]]:
    """30 updates on batches with `expert_share` of the rows marked expert (margin 0.5, clip
    10, `kwargs` to the update); the target re-synced every `sync_every` (0: never)."""
    online, target = _nets("log")
    opt = make_optimizer(online, LR, fast=fast)
    step = update if fast else torch_update
    gen = torch.Generator().manual_seed(seed)
    losses = []
    for i in range(30):
        expert = (torch.rand(128, generator=gen) < expert_share).float()
        batch = _batch(gen)._replace(expert=expert)
        value = step(
            online, target, opt, batch, gamma=GAMMA, max_grad_norm=10.0, margin=0.5, **kwargs
        )
        losses.append(value.item())
        if sync_every and i % sync_every == sync_every - 1:
            target.load_state_dict(online.state_dict())
    return online.flat.clone(), losses


@pytest.mark.parametrize("loss", ["mse", "huber"])
def test_fast_update_matches_torch_with_the_margin_loss_on_expert_rows(loss):
    """DQfD's large-margin term (algorithms.margin_loss) on a third of the rows: the compiled
    update moves the parameters as torch's autograd does."""
    (fast_flat, fast_losses), (ref_flat, ref_losses) = (
        _run_with_expert_rows(fast, 5, 0.33, double_q=False, loss=loss) for fast in (True, False)
    )
    torch.testing.assert_close(fast_flat, ref_flat, rtol=0, atol=1e-5)
    np.testing.assert_allclose(fast_losses, ref_losses, rtol=1e-5)


@pytest.mark.parametrize("double_q", [False, True])
def test_fast_update_matches_torch_with_advantage_learning(double_q):
    """Advantage learning's target term (algorithms.td_targets) with the margin loss on some
    rows: the compiled update moves the parameters as torch's autograd does, and not as it
    does without the term."""
    runs = [
        _run_with_expert_rows(fast, 7, 0.25, 10, double_q=double_q, loss="huber", advantage=a)
        for fast, a in ((True, 0.9), (False, 0.9), (True, 0.0))
    ]
    (fast_flat, fast_losses), (ref_flat, ref_losses), (plain_flat, _) = runs
    torch.testing.assert_close(fast_flat, ref_flat, rtol=0, atol=1e-5)
    np.testing.assert_allclose(fast_losses, ref_losses, rtol=1e-5)
    assert (fast_flat - plain_flat).abs().max() > 1e-4
