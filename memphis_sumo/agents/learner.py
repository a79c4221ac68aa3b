"""The learning state of one DQN-family agent and its four moves: act, store, learn, sync.

Holds the online and target networks, the optimizer, the replay memory and the exploration RNG;
`AgentConfig.flags` decides replay vs online updates, target network vs none and double
targets, so the training loop never asks which algorithm it runs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from memphis_sumo.agents.algorithms import (
    AgentConfig,
    bootstrap_network,
    make_optimizer,
    select_actions,
    update,
)
from memphis_sumo.agents.buffer import Batch, ReplayBuffer, batch_from_arrays
from memphis_sumo.agents.networks import NumpyActor, QNetwork
from memphis_sumo.envs.observation import ObsLayout

TRANSITION = ("obs", "actions", "rewards", "next_obs", "terminated", "truncated")


class Learner:
    """Online + target Q-networks, the greedy policy's network (the online one, or with
    `policy_averaging` a running average of it), Adam, replay memory and RNG, seeded from `seed`."""

    def __init__(
        self,
        config: AgentConfig,
        obs_size: int,
        n_actions: int,
        seed: int,
        layout: ObsLayout | None = None,
    ) -> None:
        """`layout`: the env's observation columns (None: all rays), for the log transform and
        the priority rule."""
        self.config = config
        self.flags = config.flags
        self.layout = layout if layout is not None else ObsLayout(rays=obs_size)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        net_args = (obs_size, n_actions, config.hidden_sizes, config.input_transform)
        self.q_net = QNetwork(*net_args, log_columns=self.layout.rays)
        self.target_net = QNetwork(*net_args, log_columns=self.layout.rays)
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.target_net.requires_grad_(False)
        self._bootstrap_net = bootstrap_network(self.flags, self.q_net, self.target_net)
        # the network the greedy policy uses: the online one, or a running average of it
        self.policy_net = self.q_net
        if config.policy_averaging > 0:
            self.policy_net = QNetwork(*net_args, log_columns=self.layout.rays)
            self.policy_net.load_state_dict(self.q_net.state_dict())
            self.policy_net.requires_grad_(False)
        self._actor = NumpyActor(self.q_net)  # numpy forward pass on views of q_net's weights
        self.optimizer = make_optimizer(self.q_net, config.learning_rate)
        self.buffer = ReplayBuffer(config.buffer_capacity, obs_size, seed=seed + 1)
        # demo_steps: the scripted driver's transitions, never overwritten by the agent's own
        self.demos: ReplayBuffer | None = None
        if config.demo_steps and self.flags.replay:  # without replay there is no minibatch
            self.demos = ReplayBuffer(config.demo_steps, obs_size, seed=seed + 2)
        self.last_loss = math.nan
        self._steps_since_update = 0  # env steps not yet paid for by an update
        self._value_init_pending = config.value_init == "survival" and self.flags.replay

    def act(self, obs: np.ndarray, epsilon: float) -> np.ndarray:
        """Epsilon-greedy actions on Q (plus the priority factor where the algo has one)."""
        return select_actions(self._actor(obs), obs, epsilon, self.rng, self.config, self.layout)

    def store(self, *transitions: np.ndarray) -> None:
        """Keep (obs, actions, rewards, next_obs, terminated, truncated) in the replay memory,
        or, without replay (vanilla NN), learn from them at once."""
        if self.flags.replay:
            self.buffer.add(*transitions)
        else:
            self.last_loss = self._update(batch_from_arrays(*transitions), double_q=False)

    def add_demonstrations(self, *transitions: np.ndarray) -> None:
        """Keep (obs, actions, rewards, next_obs, terminated, truncated) of the scripted driver
        in the demonstration memory (`demo_steps` of them at most)."""
        if self.demos is None:
            raise ValueError("add_demonstrations: this agent has no demonstration memory")
        self.demos.add(*transitions)

    def _sample(self) -> Batch:
        """A minibatch of the replay memory; with demonstrations, `demo_share` of it theirs
        (marked `expert`), the rest the agent's own."""
        size = self.config.batch_size
        if self.demos is None or len(self.demos) == 0:
            return self.buffer.sample(size)
        n_demo = max(1, round(size * self.config.demo_share))
        own, demo = self.buffer.sample(size - n_demo), self.demos.sample(n_demo)
        expert = torch.cat([torch.zeros(size - n_demo), torch.ones(n_demo)])
        joined = {name: torch.cat([getattr(own, name), getattr(demo, name)]) for name in TRANSITION}
        return Batch(**joined, expert=expert)

    def learn(self, new_steps: int) -> None:
        """`gradient_steps` replay updates per `train_frequency` env steps, once the memory
        holds `learning_starts` transitions."""
        cfg = self.config
        if not self.flags.replay or len(self.buffer) < cfg.learning_starts:
            return
        if self._value_init_pending:
            self._init_values()
        self._steps_since_update += new_steps
        while self._steps_since_update >= cfg.train_frequency:
            self._steps_since_update -= cfg.train_frequency
            for _ in range(cfg.gradient_steps):
                batch = self._sample()
                self.last_loss = self._update(batch, double_q=self.flags.double_q)

    def settle(self, best_lap_rate: float) -> None:
        """`settle_lap_rate`: once best.pt laps that share of its evaluation (`best_lap_rate`),
        Adam's learning rate is `settled_learning_rate` from then on."""
        cfg = self.config
        if cfg.settle_lap_rate > 0 and best_lap_rate >= cfg.settle_lap_rate:
            for group in self.optimizer.param_groups:
                group["lr"] = cfg.settled_learning_rate

    def _init_values(self) -> None:
        """`value_init="survival"`: every network's output biases := mean(r) / (1 - gamma) over
        the memory's non-terminal transitions (once, before the first update)."""
        self._value_init_pending = False
        n = len(self.buffer)
        rewards = self.buffer.rewards[:n][self.buffer.terminated[:n] == 0]
        if rewards.size == 0:  # every transition ended an episode: nothing to go on from
            return
        value = float(rewards.mean()) / (1.0 - self.config.gamma)
        with torch.no_grad():
            for net in {self.q_net, self.target_net, self.policy_net}:
                net.layers[-1].bias.fill_(value)  # in place: the flat vector's views stay

    def sync_target(self, global_step: int, new_steps: int, episodes_ended: range) -> None:
        """Copy the online weights into the target network when a sync interval (in env steps
        or in episodes, `target_sync_unit`) was crossed by this step."""
        cfg = self.config
        if not self.flags.target_network:
            return
        every = cfg.target_sync_interval
        if cfg.target_sync_unit == "step":
            crossed = global_step // every != (global_step - new_steps) // every
        else:
            crossed = any(episode % every == 0 for episode in episodes_ended)
        if crossed:
            self.target_net.load_state_dict(self.q_net.state_dict())

    def _update(self, batch: Any, double_q: bool) -> float:
        cfg = self.config
        loss = update(
            self.q_net,
            self._bootstrap_net,
            self.optimizer,
            batch,
            gamma=cfg.gamma,
            double_q=double_q,
            loss=cfg.loss,
            max_grad_norm=cfg.max_grad_norm,
            margin=cfg.demo_margin,
            advantage=cfg.advantage_learning,
        )
        if self.policy_net is not self.q_net:
            with torch.no_grad():
                self.policy_net.flat.lerp_(self.q_net.flat, cfg.policy_averaging)
        return float(loss)

    # -- checkpoints (the `training` part of last.pt) ---------------------------------------
    # A checkpoint's `q_network` is the policy's network; with policy averaging the online
    # network it averages is saved here as `online_network`.
    def state_dict(self) -> dict[str, Any]:
        state = {
            "target_network": self.target_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng_numpy": self.rng.bit_generator.state,
            "rng_torch": torch.get_rng_state(),
            "value_init_pending": self._value_init_pending,
        }
        if self.policy_net is not self.q_net:
            state["online_network"] = self.q_net.state_dict()
        if self.demos is not None:
            state["demos"] = self.demos.state_dict()
        return state

    def load_state_dict(self, q_network: dict[str, Any], training: dict[str, Any]) -> None:
        self.q_net.load_state_dict(training.get("online_network", q_network))
        if self.policy_net is not self.q_net:
            self.policy_net.load_state_dict(q_network)
        self.target_net.load_state_dict(training["target_network"])
        self.optimizer.load_state_dict(training["optimizer"])
        self.buffer.load_state_dict(training["buffer"])
        if self.demos is not None and "demos" in training:
            self.demos.load_state_dict(training["demos"])
        self.rng.bit_generator.state = training["rng_numpy"]
        torch.set_rng_state(training["rng_torch"])
        self._value_init_pending = bool(training.get("value_init_pending", False))
