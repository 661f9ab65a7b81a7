"""Observation spaces the learner's networks can take, through the worker's environment factory."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from rewardmux_worker.environment import environment_shape, make_vector_env


class _Spaced(gym.Env):
    """A one-step environment whose observations come from ``space``."""

    def __init__(self, space: gym.Space):
        self.observation_space, self.action_space = space, gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


def test_a_discrete_observation_is_one_hot() -> None:
    envs = make_vector_env("FrozenLake-v1", 2, None)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 16) and np.all(obs.sum(axis=1) == 1.0) and obs[0, 0] == 1.0, obs
    assert environment_shape("FrozenLake-v1", envs, [])["obs_dim"] == 16
    envs.close()


def test_dict_and_tuple_observations_are_flattened_to_their_width() -> None:
    box = gym.spaces.Box(-1.0, 1.0, shape=(3,))
    pair = gym.spaces.Tuple((box, gym.spaces.MultiBinary(2)))
    nested = gym.spaces.Dict({"position": box, "gear": gym.spaces.Discrete(4), "pair": pair})
    envs = make_vector_env(lambda: _Spaced(nested), 3, None)
    obs, _ = envs.reset(seed=1)
    assert obs.shape == (3, 3 + 4 + 3 + 2), obs.shape
    assert environment_shape("nested", envs, [])["obs_dim"] == 12
    envs.close()


def test_a_space_without_a_flat_form_is_refused_by_name() -> None:
    sequence = gym.spaces.Sequence(gym.spaces.Box(-1.0, 1.0, shape=(2,)))
    with pytest.raises(ValueError, match=r"observation space Sequence\(.*has no flat form"):
        make_vector_env(lambda: _Spaced(sequence), 1, None)
