"""Signals loaded from a file (and what is wrong with a bad one), the copies' same-step auto-reset with
φ of the true last observation, and the environment options a Gymnasium worker refuses."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from rewardmux_worker.environment import GymCopies, GymEnvironments, make_vector_env
from rewardmux_worker.signals import load_signals

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_a_signals_file_gives_its_functions_in_order() -> None:
    signals = load_signals(EXAMPLES / "cartpole_fu_signals.py")
    assert [name for name, _ in signals] == ["cart_position", "pole_angle"]
    obs = np.array([0.5, 0.0, -0.25, 0.0], dtype=np.float32)
    assert [phi(obs) for _, phi in signals] == [-0.5, -0.25]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("X = 1", "defines no SIGNALS"),
        ("SIGNALS = {'': lambda o: 0.0}", "is not a non-empty string"),
        ("SIGNALS = {'a': 3}", "signal 'a' is not callable"),
        ("SIGNALS = [('a', abs), ('a', abs)]", "signal names repeat"),
    ],
)
def test_a_bad_signals_file_is_refused_with_what_is_wrong(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "signals.py"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_signals(path)


def test_the_copies_reset_on_the_same_step_and_take_phi_of_the_true_last_observation() -> None:
    signals = load_signals(EXAMPLES / "cartpole_fu_signals.py")
    copies = GymCopies(make_vector_env("CartPole-v1", 2, None), signals, seed=3)
    obs, phi = copies.observations()
    assert obs.shape == (2, 4) and phi.shape == (2, 2) and obs.dtype == phi.dtype == np.float32
    # Always push right: both copies fall within a few dozen steps.
    for _ in range(200):
        before = obs.copy()
        rows, rewards = copies.step(np.ones(2, dtype=np.float32))
        assert rows.shape == (2, 4 + 2 + 4 + 2 + 2) and rows.dtype == np.float32
        assert rewards.dtype == np.float64 and np.array_equal(rewards, [1.0, 1.0]), "CartPole pays 1 per step"
        next_obs, next_phi, obs, phi = rows[:, :4], rows[:, 4:6], rows[:, 6:10], rows[:, 10:12]
        done = (rows[:, -2] == 1.0) | (rows[:, -1] == 1.0)
        assert set(rows[:, -2:].ravel()) <= {0.0, 1.0}
        if done.any():
            break
        # Within the episode, the next s is this s′, and φ(s) this φ(s′).
        assert np.array_equal(obs, next_obs) and np.array_equal(phi, next_phi)
        assert not np.array_equal(before, next_obs)
    else:
        raise AssertionError("no copy finished in 200 steps")
    k = int(np.flatnonzero(done)[0])
    # φ(s′) of the ending transition is φ of the observation the episode ended in, not of the reset one.
    assert np.allclose(next_phi[k], [f(next_obs[k]) for _, f in signals])
    assert abs(next_obs[k][2]) > 0.2 or abs(next_obs[k][0]) > 2.4
    # The next step starts from the reset observation, with its own φ.
    assert not np.array_equal(obs[k], next_obs[k]) and np.all(np.abs(obs[k]) <= 0.05)
    assert np.allclose(phi[k], [f(obs[k]) for _, f in signals])


def test_the_environments_refuse_an_env_option_gymnasium_cannot_honour() -> None:
    environments = GymEnvironments("MountainCarContinuous-v0", [])
    with pytest.raises(ValueError, match=r"\[env\] continuous_car_reward, which a Gymnasium environment cannot"):
        environments.shape('[env]\nid = "MountainCarContinuous-v0"\ncontinuous_car_reward = "fu"\n')
    shape = environments.shape('[env]\nid = "MountainCarContinuous-v0"\nmax_episode_steps = 50\n')
    assert shape == {
        "id": "MountainCarContinuous-v0",
        "obs_dim": 2,
        "signal_names": [],
        "discrete_actions": 0,
        "action_low": [-1.0],
        "action_high": [1.0],
    }
    copies = environments.make('[env]\nid = "MountainCarContinuous-v0"\nmax_episode_steps = 50\n', 1, 0)
    steps = 0
    while True:
        steps += 1
        rows, _ = copies.step(np.zeros(1, dtype=np.float32))
        if rows[0, -2] or rows[0, -1]:
            break
    assert (steps, rows[0, -1]) == (50, 1.0), "the run's step limit"


def test_a_factorys_environment_gets_the_runs_step_limit_or_is_refused() -> None:
    run = '[env]\nid = "mine"\nmax_episode_steps = 30\n'
    # Gymnasium's own TimeLimit inside (999 steps) ends later than the run's: the run's limit holds.
    copies = GymEnvironments(lambda: gym.make("MountainCarContinuous-v0"), []).make(run, 1, 0)
    steps, rows = 0, None
    while rows is None or not (rows[0, -2] or rows[0, -1]):
        steps += 1
        rows, _ = copies.step(np.zeros(1, dtype=np.float32))
    assert (steps, rows[0, -1]) == (30, 1.0)
    copies.close()
    # One that ends sooner would make the run's limit a lie.
    sooner = GymEnvironments(lambda: gym.make("CartPole-v1", max_episode_steps=20), [])
    with pytest.raises(ValueError, match=r"ends its episodes at 20 steps .* max_episode_steps = 30"):
        sooner.make(run, 1, 0)
