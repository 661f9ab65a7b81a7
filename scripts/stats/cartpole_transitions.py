"""Random-policy Gymnasium CartPole-v1 transitions, the states on which signal sizes are compared."""

import gymnasium as gym
import numpy as np


def random_transitions(steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """`steps` transitions under uniformly random actions from a reset seeded with `seed`, resetting at
    every end: the states s and s′ (`steps × 4`, float64)."""
    env = gym.make("CartPole-v1")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    states, next_states = [], []
    for _ in range(steps):
        next_obs, _, terminated, truncated, _ = env.step(int(rng.integers(2)))
        states.append(obs)
        next_states.append(next_obs)
        obs = env.reset()[0] if terminated or truncated else next_obs
    return np.array(states, dtype=np.float64), np.array(next_states, dtype=np.float64)
