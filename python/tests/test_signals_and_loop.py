"""Signals loaded from a file (and what is wrong with a bad one), and the environment loop's same-step
auto-reset with φ of the true last observation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rewardmux_worker.environment import EnvironmentLoop, make_vector_env
from rewardmux_worker.policy import Actor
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


def test_the_loop_resets_on_the_same_step_and_takes_phi_of_the_true_last_observation() -> None:
    signals = load_signals(EXAMPLES / "cartpole_fu_signals.py")
    envs = make_vector_env("CartPole-v1", 1, None)
    actor = Actor({"kind": "dqn", "hidden": [8], "epsilon_start": 1.0}, 4, envs.single_action_space, 1)
    actor.policy.load(np.zeros(actor.policy.num_params, dtype=np.float32))
    loop = EnvironmentLoop(envs, signals, actor, seed=3)
    columns = loop.columns(1000)
    while not columns.episodes:
        loop.step(columns, version=1)
    n = columns.length
    end = n - 1
    assert columns.terminated[end] or columns.truncated[end]
    # φ(s′) of the ending transition is φ of the observation the episode ended in, not of the reset one.
    expected = [phi(columns.next_obs[end]) for _, phi in signals]
    assert np.allclose(columns.next_phi[end], expected)
    # Within the episode, each s is the previous s′, and φ(s) the previous φ(s′).
    assert np.array_equal(columns.obs[1:n], columns.next_obs[: n - 1])
    assert np.array_equal(columns.phi[1:n], columns.next_phi[: n - 1])
    # The next step starts from the reset observation, with its own φ.
    loop.step(columns, version=1)
    assert not np.array_equal(columns.obs[n], columns.next_obs[end])
    assert np.allclose(columns.phi[n], [phi(columns.obs[n]) for _, phi in signals])
    assert columns.episodes[0].length == n
    envs.close()
