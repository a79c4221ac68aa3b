"""The DQN family as one config, one set of flags and one update function.

Each algorithm is a choice of four flags (`ALGORITHMS`), not a copied variant:

| algo           | target network | replay | double targets | priority factor |
|----------------|----------------|--------|----------------|-----------------|
| `dqn`          | yes            | yes    | no             | no              |
| `double-dqn`   | yes            | yes    | yes            | no              |
| `modified-dqn` | yes            | yes    | no             | yes             |
| `vanilla-nn`   | no             | no     | no             | no              |
| `priority`     | (no network: the rule alone, see `priority.py`)                   |

`AgentConfig` holds every hyperparameter of the paper with the paper's value as default
(`profile="paper"`); `TUNED` lists what the `tuned` profile changes, with the reason for each:

| field                 | paper            | tuned                                         |
|-----------------------|------------------|-----------------------------------------------|
| input_transform       | identity         | log (log1p of the pixel distance, scaled)     |
| epsilon               | 0.99 -> 0.001, x0.993 per episode | 1.0 -> 0.01 linearly over 20k steps |
| target sync           | every 5 episodes | every 5000 env steps                          |
| loss                  | MSE              | Huber, gradient norm clipped at 10            |
| train_frequency       | every step       | every 4 env steps (batch 128)                 |
| replay memory / start | 3000 / 500       | 500000 / 1000                                 |
| priority_factor       | 5.0              | 0.25 (modified DQN only)                      |
| learning rate (Adam)  | 1e-3             | 5e-4                                          |
| demonstrations        | none             | track envs: 50k scripted steps, DQfD margin (`TUNED_TRACK`) |
| self-imitation        | off              | track envs: lapped training episodes join them |
| value_init            | zero             | track envs: survival (r / (1 - gamma))       |

Unchanged: the 7-64-64-3 network, batch 128, gamma 0.97. Tried on the tuned profile and not
adopted (both made the best model worse, seeds 0 and 1, 4 min runs): Polyak target updates and a
linear learning-rate decay. `policy_averaging` (off in both profiles) makes the greedy policy a
running average of the online weights; with a learning rate of 1e-4 it gives a steadier curve
on the campus loop but slower learning on the street track set (docs/results/stability).
`settle_lap_rate` (off in both) cuts the learning rate once best.pt laps that often; the curve
still falls away afterwards, later and more slowly (same report). `advantage_learning` (off in
both) widens the gaps between actions; it did not steady the curve either (same report).
The last three rows (`TUNED_TRACK`) apply to the replay algorithms on track envs, where the
scripted driver drives (envs/demonstrations.py); in SUMO traffic (`traffic=True`) the tuned
profile is `TUNED` alone, as measured there (docs/results/traffic).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from memphis_sumo.agents.buffer import Batch
from memphis_sumo.agents.fast_update import FlatAdam, fast_update, same_architecture
from memphis_sumo.agents.networks import NumpyActor, QNetwork
from memphis_sumo.agents.priority import priority_bonus
from memphis_sumo.envs.actions import N_ACTIONS, STEER_SPEED_ACTIONS
from memphis_sumo.envs.observation import ObsLayout

AlgoName = Literal["dqn", "double-dqn", "modified-dqn", "vanilla-nn", "priority"]
ProfileName = Literal["paper", "tuned"]
ALGO_NAMES: tuple[str, ...] = ("dqn", "double-dqn", "modified-dqn", "vanilla-nn", "priority")
LEARNING_ALGOS: tuple[str, ...] = ("dqn", "double-dqn", "modified-dqn", "vanilla-nn")


class UpdateFlags(NamedTuple):
    """What distinguishes the algorithms of the family."""

    target_network: bool  # bootstrap from a periodically synced copy (else the online net)
    replay: bool  # learn from minibatches of the replay memory (else the latest transition)
    double_q: bool  # online net picks the next action, target net evaluates it
    priority: bool  # add the priority factor to Q-values when exploiting


ALGORITHMS: dict[str, UpdateFlags] = {
    "dqn": UpdateFlags(target_network=True, replay=True, double_q=False, priority=False),
    "double-dqn": UpdateFlags(target_network=True, replay=True, double_q=True, priority=False),
    "modified-dqn": UpdateFlags(target_network=True, replay=True, double_q=False, priority=True),
    "vanilla-nn": UpdateFlags(target_network=False, replay=False, double_q=False, priority=False),
    "priority": UpdateFlags(target_network=False, replay=False, double_q=False, priority=True),
}


@dataclass(frozen=True)
class AgentConfig:
    """Hyperparameters of one agent; defaults are the paper's (or, where it is silent, ours).

    Where the paper gives no value (learning rate, decay rate, target sync period, priority
    factor) the default is marked "ours" and chosen to match the paper's description.
    """

    algo: AlgoName = "dqn"
    profile: ProfileName = "paper"
    hidden_sizes: tuple[int, ...] = (64, 64)  # paper: 7 -> 64 -> 64 -> 3
    input_transform: Literal["identity", "log"] = "identity"  # paper: readings as they are
    buffer_capacity: int = 3000  # paper: replay memory 3000
    learning_starts: int = 500  # paper: minimum replay size 500 before training
    batch_size: int = 128  # paper: minibatch 128
    gamma: float = 0.97  # paper: discount 0.97
    learning_rate: float = 1e-3  # ours (Adam's usual default; the paper does not say)
    loss: Literal["mse", "huber"] = "mse"  # paper: mean squared error
    train_frequency: int = 1  # paper: train every step (env steps per update)
    gradient_steps: int = 1  # updates per training step
    max_grad_norm: float = 0.0  # gradient clipping; 0 = off (paper: none)
    target_sync_interval: int = 5  # ours: copy online -> target every 5 ...
    target_sync_unit: Literal["episode", "step"] = "episode"  # ... episodes
    epsilon_start: float = 0.99  # paper: epsilon starts at 0.99
    epsilon_end: float = 0.001  # paper: floor 0.001
    epsilon_decay: float = 0.993  # ours: x0.993 per episode, reaching the floor near ep 1000
    epsilon_decay_steps: int = 0  # if > 0: linear decay over this many env steps instead
    priority_factor: float = 5.0  # ours: added to the rule's action's Q-value (modified DQN)
    priority_margin: float = 0.1  # ours: relative left/right imbalance that counts as a side
    # ours: > 0 makes the greedy policy (evaluations, best.pt) a running average of the online
    # weights, moved this fraction toward them after every update (weight averaging, Nikishin
    # et al. 2018); 0: the greedy policy is the online network, as in the paper
    policy_averaging: float = 0.0
    # ours: "survival" starts the Q-network's output biases, just before the first update, at
    # mean(r) / (1 - gamma) over the non-terminal transitions in the replay memory (the value of
    # going on for ever at the reward seen so far: 5 / 0.03 ~ 167 on the track; replay
    # algorithms only); "zero" (the paper's): torch's default init, from which the Q-values
    # climb there over ~100 target syncs while the policy is trained on them
    value_init: Literal["zero", "survival"] = "zero"
    # ours: > 0: once a model that laps at least this share of its (confirmed) greedy
    # evaluation has been saved as best.pt, Adam's learning rate is settled_learning_rate for
    # the rest of the run, so that later updates move a policy that laps less. 0: off (the
    # paper: one learning rate throughout)
    settle_lap_rate: float = 0.0
    settled_learning_rate: float = 5e-5
    # ours: > 0: before learning, the scripted driver (envs/planner.py) drives this many steps
    # on the training tracks; they stay in a memory of their own, make up `demo_share` of every
    # minibatch, and on them a large-margin loss asks the demonstrated action's Q-value to
    # beat every other by `demo_margin` (DQfD, Hester et al. 2018; replay algorithms only, as
    # value_init). 0: off (the paper: none)
    demo_steps: int = 0
    demo_share: float = 0.25
    demo_margin: float = 5.0  # about one step's reward (the paper's +5)
    # ours: > 0: the chance per step that the scripted driver is knocked off its line while it
    # demonstrates (held random steering for 1-2 steps, driven, not stored), so its stored steps
    # include bringing the car back (DART, Laskey et al. 2017). 0: clean laps only
    demo_noise: float = 0.0
    # ours: True: every training episode that laps joins the demonstration memory (capacity
    # demo_steps, the oldest transitions overwritten first, so the scripted driver's give way
    # to the agent's own laps) and gets the margin loss there (agents/self_imitation.py).
    # Without that memory (demo_steps = 0, or no replay) there is nothing to join: no effect,
    # so `--agent demo_steps=0` turns both off. False: off (the paper: none)
    self_imitation: bool = False
    # ours: > 0: advantage learning (Bellemare et al. 2016): every TD target is lowered by
    # this fraction of the action's gap to the best action, max_a' Q_target(s, a') -
    # Q_target(s, a), so that at the fixed point the gaps are 1 / (1 - it) times wider and a
    # small error in Q no longer flips the greedy action. 0: off (the paper: Bellman targets)
    advantage_learning: float = 0.0

    @property
    def flags(self) -> UpdateFlags:
        return ALGORITHMS[self.algo]

    def validate(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo: expected one of {', '.join(ALGO_NAMES)}, got {self.algo!r}")
        positive = ("buffer_capacity", "batch_size", "train_frequency", "gradient_steps")
        for name in (*positive, "target_sync_interval"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {getattr(self, name)}")
        if self.learning_starts < 0 or self.epsilon_decay_steps < 0:
            raise ValueError("learning_starts and epsilon_decay_steps must be >= 0")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma: expected a number in [0, 1], got {self.gamma}")
        if self.learning_rate <= 0:
            raise ValueError(f"learning_rate: expected > 0, got {self.learning_rate}")
        if not 0.0 <= self.epsilon_end <= self.epsilon_start <= 1.0:
            raise ValueError(
                f"epsilon: expected 0 <= epsilon_end <= epsilon_start <= 1, got "
                f"{self.epsilon_end} and {self.epsilon_start}"
            )
        if not 0.0 < self.epsilon_decay <= 1.0:
            raise ValueError(
                f"epsilon_decay: expected a number in (0, 1], got {self.epsilon_decay}"
            )
        if not 0.0 <= self.policy_averaging <= 1.0:
            raise ValueError(
                f"policy_averaging: expected a number in [0, 1], got {self.policy_averaging}"
            )
        if not 0.0 <= self.settle_lap_rate <= 1.0:
            raise ValueError(
                f"settle_lap_rate: expected a number in [0, 1], got {self.settle_lap_rate}"
            )
        if self.settled_learning_rate <= 0:
            raise ValueError(
                f"settled_learning_rate: expected > 0, got {self.settled_learning_rate}"
            )
        if self.demo_steps < 0:
            raise ValueError(f"demo_steps: expected an integer >= 0, got {self.demo_steps}")
        if not 0.0 < self.demo_share < 1.0:
            raise ValueError(f"demo_share: expected a number in (0, 1), got {self.demo_share}")
        if not 0.0 <= self.advantage_learning < 1.0:
            raise ValueError(
                f"advantage_learning: expected a number in [0, 1), got {self.advantage_learning}"
            )
        if not 0.0 <= self.demo_noise < 1.0:
            raise ValueError(f"demo_noise: expected a number in [0, 1), got {self.demo_noise}")
        if self.demo_margin < 0:
            raise ValueError(f"demo_margin: expected a number >= 0, got {self.demo_margin}")
        if any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes: expected sizes >= 1, got {self.hidden_sizes}")
        if self.value_init not in ("zero", "survival"):
            raise ValueError(f"value_init: expected 'zero' or 'survival', got {self.value_init!r}")
        if self.value_init == "survival" and self.gamma >= 1.0:
            raise ValueError("value_init 'survival' needs gamma < 1 (its value is r / (1 - gamma))")


# What `--profile tuned` changes, and why (each is a field of AgentConfig):
TUNED: dict[str, object] = {
    # log-scaled sensor readings (QNetwork.input_transform): side walls read ~0.01 of the
    # 1000 px range, far too small a signal for the first layer to pick up quickly
    "input_transform": "log",
    # a linear schedule over env steps explores enough early and then exploits; the paper's
    # per-episode decay needs ~1000 episodes to get greedy
    "epsilon_start": 1.0,
    "epsilon_end": 0.01,
    "epsilon_decay_steps": 20_000,
    # a step-based target sync keeps the bootstrap target fresh at a fixed rate, independent
    # of how long episodes last (long episodes would otherwise freeze the target for minutes);
    # every 5000 steps (1250 updates): with 1000, or Polyak averaging at tau 0.005, the
    # greedy lap rate swung between ~0.2 and ~0.9 from one evaluation to the next
    "target_sync_interval": 5000,
    "target_sync_unit": "step",
    # Huber loss + clipping: the -20 crash reward against Q ~ 5 / (1 - gamma) gives large TD
    # errors early; Huber keeps those steps bounded
    "loss": "huber",
    "max_grad_norm": 10.0,
    # one update of 128 every 4 env steps: updates cost ~1 ms on this CPU against ~0.1 ms for
    # an env step, and each transition is still sampled ~32 times while in the replay memory
    "train_frequency": 4,
    # half the paper-profile rate: with 1e-3 the greedy lap rate peaked after ~50k steps and
    # then oscillated (100% -> 0% -> 100% between evaluations). 1e-4 with policy_averaging
    # 1e-3 steadies the campus curve (docs/results/stability) but learns the street track set
    # too slowly for 15 minutes (seeds 0, 1: held-out lap rates fell on 5 of 8 circuits, rose on 1)
    "learning_rate": 5e-4,
    # a replay memory that holds most of a 10-minute run keeps the rare corner transitions
    # (4 right-angle turns in a ~1800-step lap): with 50k, once the agent lapped, the crashes
    # at the hard corner were overwritten and the lap rate collapsed after ~100k steps
    # (seed 0, 4 min: best model 0.90 -> 0.99 of 100 test spawns); 3000 holds < two laps
    "buffer_capacity": 500_000,
    "learning_starts": 1000,
    # a smaller priority factor: the rule steers toward the open side road before a corner,
    # i.e. onto the inside line, from which the right-angle turn no longer fits; it must only
    # break near-ties. At 5 it overrode Q-value gaps that matter (90% vs 45% of spawns for
    # one network); at 1 the late networks' Q-gaps shrink below it and the rule took over
    # (lap rate 0.94 -> 0.10 from best to last model); 0.25, seed 1, 4 min: best model laps
    # 100/100 test spawns, against 0.76-0.94 at 1.0
    "priority_factor": 0.25,
}


# What `--profile tuned` adds on track envs, for the replay algorithms (a demonstration memory
# and the survival init live beside the replay memory). Together they keep the campus loop's
# greedy lap rate up once it gets there: 11 of 13 seeds (0-12, 5 min each) meet issue 11's
# stability goal, against 8 of 12 with the first two alone and 3 of 9 with the demonstrations
# alone (docs/results/stability, "The tuned profile"). The street track set turns the last two
# off in its [agent] table: there they made held-out real-city loops worse (docs/results/
# generalise).
TUNED_TRACK: dict[str, object] = {
    # the scripted driver's 50k steps (a few seconds), learnt from with DQfD's large-margin
    # loss: the network starts from a driver that laps instead of finding the corners by crashing
    "demo_steps": 50_000,
    # every training episode that laps joins that memory, so the margin loss holds the network
    # to its own lapping line as well (the scripted driver's steps give way, oldest first)
    "self_imitation": True,
    # the output biases start at the value of going on for ever (5 / 0.03 ~ 167 on the campus
    # loop), so the Q-values need not climb there over ~100 target syncs while the policy is
    # read off them: with it, the seeds that slid or swung with the first two alone held
    "value_init": "survival",
}


def layered_config(
    algo: str,
    profile: str,
    layers: Sequence[tuple[str, Mapping[str, Any]]],
    traffic: bool = False,
) -> AgentConfig:
    """The profile's config (for a SUMO traffic env if `traffic`) with each `(where, fields)`
    layer applied in turn (e.g. a scenario file's [agent] table, then --agent flags); a bad
    field or value is a UserError naming the layer it came from."""
    from memphis_sumo.config import from_dict, to_dict

    config = make_config(algo, profile, traffic=traffic)
    values = to_dict(config)
    for where, fields in layers:
        if fields:
            values.update(fields)
            config = from_dict(AgentConfig, values, where=where)
    return config


def make_config(
    algo: str, profile: str = "paper", traffic: bool = False, **overrides: object
) -> AgentConfig:
    """The resolved config for `algo` under `profile`, with optional field overrides; the
    tuned profile of a track env unless `traffic` (a SUMO traffic env: no scripted driver)."""
    if profile not in ("paper", "tuned"):
        raise ValueError(f"profile: expected 'paper' or 'tuned', got {profile!r}")
    values: dict[str, object] = {"algo": algo, "profile": profile}
    if profile == "tuned":
        values.update(TUNED)
        if not traffic and algo in ALGORITHMS and ALGORITHMS[algo].replay:
            values.update(TUNED_TRACK)
    values.update(overrides)
    config = AgentConfig(**values)  # type: ignore[arg-type]
    config.validate()
    return config


def epsilon_at(config: AgentConfig, episode: int, step: int) -> float:
    """Exploration rate after `episode` finished episodes and `step` env steps."""
    if config.epsilon_decay_steps > 0:
        frac = min(1.0, step / config.epsilon_decay_steps)
        return config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)
    return max(config.epsilon_end, config.epsilon_start * config.epsilon_decay**episode)


# -- the update ------------------------------------------------------------------------------


def td_targets(
    batch: Batch,
    online: nn.Module,
    target: nn.Module,
    gamma: float,
    double_q: bool,
    advantage: float = 0.0,
) -> torch.Tensor:
    """`r + gamma * (1 - terminated) * V(s')`: a crash ends the return, a time limit does not.

    `V(s') = max_a Q_target(s', a)`, or with double targets `Q_target(s', argmax_a Q_online(s', a))`.
    Without a target network, pass the online network as `target`. With `advantage` > 0, minus
    `advantage * (max_a' Q_target(s, a') - Q_target(s, a))` (AgentConfig.advantage_learning).
    """
    with torch.no_grad():
        next_q = target(batch.next_obs)
        if double_q:
            best = online(batch.next_obs).argmax(dim=1, keepdim=True)
            next_value = next_q.gather(1, best).squeeze(1)
        else:
            next_value = next_q.max(dim=1).values
        targets = batch.rewards + gamma * (1.0 - batch.terminated) * next_value
        if advantage > 0:
            q = target(batch.obs)
            gap = q.max(dim=1).values - q.gather(1, batch.actions.unsqueeze(1)).squeeze(1)
            targets = targets - advantage * gap
        return targets


def bootstrap_network(flags: UpdateFlags, online: nn.Module, target: nn.Module) -> nn.Module:
    """The network that evaluates next states: the target network, or the online one."""
    return target if flags.target_network else online


def update(
    online: nn.Module,
    target: nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    *,
    gamma: float,
    double_q: bool,
    loss: str = "mse",
    max_grad_norm: float = 0.0,
    margin: float = 0.0,
    advantage: float = 0.0,
) -> torch.Tensor:
    """One gradient step on the TD error of `batch` (plus, on its `expert` rows, the
    large-margin loss with `margin`); returns the loss (a 0-d tensor).

    With the optimizer of `make_optimizer` on QNetworks (the training loop's case) this runs
    the compiled update of `fast_update.py` (~10x faster; same parameters up to float32
    rounding, see tests/test_agents_fast_update.py); anything else runs `torch_update`.
    """
    arrays = _fast_path_arrays(online, target, optimizer, batch)
    if arrays is None:
        return torch_update(
            online,
            target,
            optimizer,
            batch,
            gamma=gamma,
            double_q=double_q,
            loss=loss,
            max_grad_norm=max_grad_norm,
            margin=margin,
            advantage=advantage,
        )
    value = fast_update(
        online,  # type: ignore[arg-type]
        target,  # type: ignore[arg-type]
        optimizer,  # type: ignore[arg-type]
        *arrays,
        gamma=gamma,
        double_q=double_q,
        loss=loss,
        max_grad_norm=max_grad_norm,
        margin=margin,
        advantage=advantage,
    )
    return torch.tensor(value, dtype=torch.float32)


def torch_update(
    online: nn.Module,
    target: nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    *,
    gamma: float,
    double_q: bool,
    loss: str = "mse",
    max_grad_norm: float = 0.0,
    margin: float = 0.0,
    advantage: float = 0.0,
) -> torch.Tensor:
    """`update` in plain torch (autograd + the optimizer's step): the reference implementation."""
    targets = td_targets(batch, online, target, gamma, double_q, advantage)
    q = online(batch.obs)
    q_taken = q.gather(1, batch.actions.unsqueeze(1)).squeeze(1)
    if loss == "huber":
        value = F.smooth_l1_loss(q_taken, targets)
    else:
        value = F.mse_loss(q_taken, targets)
    if batch.expert is not None:
        value = value + margin_loss(q, batch.actions, batch.expert, margin)
    optimizer.zero_grad(set_to_none=True)
    value.backward()
    if max_grad_norm > 0:
        nn.utils.clip_grad_norm_(online.parameters(), max_grad_norm)
    optimizer.step()
    return value.detach()


def margin_loss(
    q: torch.Tensor, actions: torch.Tensor, expert: torch.Tensor, margin: float
) -> torch.Tensor:
    """DQfD's large-margin loss, averaged over the batch: on the rows where `expert` is 1,
    max_a [Q(s, a) + margin * (a != a_E)] - Q(s, a_E), zero once a_E leads by the margin."""
    others = torch.full_like(q, margin).scatter_(1, actions.unsqueeze(1), 0.0)
    q_expert = q.gather(1, actions.unsqueeze(1)).squeeze(1)
    return ((q + others).max(dim=1).values - q_expert).mul(expert).mean()


def _fast_path_arrays(
    online: nn.Module, target: nn.Module, optimizer: torch.optim.Optimizer, batch: Batch
) -> tuple[np.ndarray, ...] | None:
    """The batch as the compiled update's arrays, or None where only torch can do the step."""
    if not (
        isinstance(optimizer, FlatAdam)
        and optimizer.net is online
        and isinstance(target, QNetwork)
        and same_architecture(online, target)  # type: ignore[arg-type]
        and optimizer.fast_step_supported()
    ):
        return None
    if not (online.has_flat_parameters() and target.has_flat_parameters()):  # type: ignore[operator]
        return None  # e.g. after net.double()
    try:  # .numpy() refuses tensors that need grad or live off the CPU
        arrays = (
            batch.obs.numpy(),
            batch.actions.numpy(),
            batch.rewards.numpy(),
            batch.next_obs.numpy(),
            batch.terminated.numpy(),
            (batch.expert if batch.expert is not None else torch.zeros_like(batch.rewards)).numpy(),
        )
    except (RuntimeError, TypeError):
        return None
    obs, actions = arrays[0], arrays[1]
    if (
        actions.dtype != np.int64
        or any(a.dtype != np.float32 for a in arrays[2:])
        or obs.dtype != np.float32
        or obs.ndim != 2
        or obs.shape[1] != online.obs_size
        or actions.shape != (obs.shape[0],)
    ):
        return None
    return arrays


# The default of make_optimizer's `fast`: MEMPHIS_SUMO_UPDATE=torch makes every run take the
# torch reference update (to rule the fast path out when debugging; scripts/bench_train.py
# sets it to compare both).
FAST_UPDATE = os.environ.get("MEMPHIS_SUMO_UPDATE", "fast") != "torch"


def make_optimizer(
    net: nn.Module, learning_rate: float, fast: bool | None = None
) -> torch.optim.Optimizer:
    """Adam. For a QNetwork with `fast` (default: `FAST_UPDATE`, on) a `FlatAdam`, which
    `update` steps with the compiled update; else torch's Adam. Both use torch's fused CPU
    kernel for `step()`."""
    if fast is None:
        fast = FAST_UPDATE
    if fast and isinstance(net, QNetwork) and net.has_flat_parameters():
        return _fused_if_available(lambda fused: FlatAdam(net, learning_rate, fused=fused))
    return _fused_if_available(
        lambda fused: torch.optim.Adam(net.parameters(), lr=learning_rate, fused=fused)
    )


def _fused_if_available(build: Callable[[bool | None], torch.optim.Optimizer]):
    """`build(fused=True)`, or torch's default Adam implementation where fused is missing."""
    try:
        return build(True)
    except (RuntimeError, TypeError):  # pragma: no cover - torch builds without fused Adam
        return build(None)


# -- acting ----------------------------------------------------------------------------------


def greedy_actions(
    q_values: np.ndarray,
    obs: np.ndarray,
    config: AgentConfig | None = None,
    layout: ObsLayout | None = None,
) -> np.ndarray:
    """argmax of the Q-values, plus the priority factor for the modified DQN (its rule reads
    the rays and steering level where `layout` says they are)."""
    if config is not None and config.flags.priority:
        n = q_values.shape[1]
        if n not in (N_ACTIONS, STEER_SPEED_ACTIONS):
            raise ValueError(
                f"the priority factor needs the 3 steering actions (or 9 with speed changes), "
                f"got {n}"
            )
        bonus = priority_bonus(obs, config.priority_factor, config.priority_margin, layout, n)
        q_values = q_values + bonus
    return np.asarray(q_values.argmax(axis=1), dtype=np.int64)


def select_actions(
    q_values: np.ndarray,
    obs: np.ndarray,
    epsilon: float,
    rng: np.random.Generator,
    config: AgentConfig,
    layout: ObsLayout | None = None,
) -> np.ndarray:
    """Epsilon-greedy over `greedy_actions` (exploration ignores the priority factor)."""
    actions = greedy_actions(q_values, obs, config, layout)
    explore = rng.random(actions.shape[0]) < epsilon
    if explore.any():
        actions[explore] = rng.integers(0, q_values.shape[1], size=int(explore.sum()))
    return actions


class GreedyPolicy:
    """A trained Q-network acting greedily (with the priority factor where the algo has it)."""

    def __init__(self, net: QNetwork, config: AgentConfig, layout: ObsLayout | None = None) -> None:
        self.net = net.eval()
        self.actor = NumpyActor(net)
        self.config = config
        self.obs_size = net.obs_size
        self.layout = layout if layout is not None else ObsLayout(rays=net.obs_size)
        self.name = config.algo

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        return self.actor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_size))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions, shape `(N,)`, for observations of shape `(N, obs_size)`."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_size)
        return greedy_actions(self.q_values(obs), obs, self.config, self.layout)


def config_fields() -> tuple[str, ...]:
    """Names of all AgentConfig fields (for help texts and validation)."""
    return tuple(f.name for f in dataclasses.fields(AgentConfig))
