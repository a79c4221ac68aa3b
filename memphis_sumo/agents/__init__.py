"""The DQN family: q-networks, replay buffer, updates, training loop, evaluation, checkpoints."""
