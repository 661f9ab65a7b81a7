"""The Python actor against the Rust actor: the fixture ``fixtures/actor_parity.json`` is written by
``crates/actor/tests/python_parity.rs`` from the Rust code, which also checks that it is current."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from rewardmux_worker.policy import Draws, EpsilonGreedy, OrnsteinUhlenbeck, Policy

FIXTURE = json.loads((pathlib.Path(__file__).parent / "fixtures" / "actor_parity.json").read_text())


@pytest.mark.parametrize("case", ["dqn", "ddpg"])
def test_policy_outputs_match_the_rust_forward(case: str) -> None:
    spec = FIXTURE[case]
    bounds = None
    if spec["bounds"] is not None:
        low, high = np.array(spec["bounds"], dtype=np.float32).T
        bounds = (low, high)
    policy = Policy(spec["widths"], bounds)
    policy.load(spec["params"])
    out = policy.forward(np.array(spec["obs"], dtype=np.float32))
    # numpy's matrix product sums in another order than the Rust loop: float32 rounding apart.
    np.testing.assert_allclose(out, np.array(spec["outputs"], dtype=np.float32), rtol=1e-5, atol=1e-6)
    if bounds is None:
        assert out.argmax(axis=1).tolist() == spec["greedy"]


def test_a_wrong_parameter_count_is_refused_with_both_counts() -> None:
    spec = FIXTURE["dqn"]
    with pytest.raises(ValueError, match=r"has 3 parameters, this worker expects \d+"):
        Policy(spec["widths"]).load([0.0, 1.0, 2.0])


def test_the_epsilon_schedule_matches_episode_by_episode() -> None:
    spec = FIXTURE["epsilon"]
    greedy = EpsilonGreedy(spec["start"], spec["decay"], spec["floor"])
    schedule = []
    for _ in spec["after_each_episode"]:
        greedy.end_episode(0)
        schedule.append(greedy.epsilon)
    assert schedule == spec["after_each_episode"]


def test_the_linear_epsilon_schedule_matches_action_by_action() -> None:
    spec = FIXTURE["linear_epsilon"]
    greedy = EpsilonGreedy(spec["start"], 1.0, spec["floor"], spec["steps"])
    draws = Draws(np.random.default_rng(0))
    schedule = []
    for _ in spec["after_each_action"]:
        greedy.act(np.zeros((1, 2), dtype=np.float32), draws)
        greedy.end_episode(0)  # no decay under a linear schedule
        schedule.append(greedy.epsilon)
    assert schedule == spec["after_each_action"]


def test_a_batch_of_copies_moves_the_linear_schedule_as_copies_acting_one_by_one() -> None:
    one_by_one = EpsilonGreedy(1.0, 1.0, 0.04, 10)
    batched = EpsilonGreedy(1.0, 1.0, 0.04, 10)
    draws = Draws(np.random.default_rng(0))
    for _ in range(4):
        one_by_one.act(np.zeros((1, 2), dtype=np.float32), draws)
    batched.act(np.zeros((4, 2), dtype=np.float32), draws)
    assert (batched.taken, batched.epsilon) == (4, one_by_one.epsilon)


def test_ornstein_uhlenbeck_matches_for_the_same_draws() -> None:
    spec = FIXTURE["ou"]
    ou = OrnsteinUhlenbeck(spec["theta"], spec["sigma"], spec["dt"], copies=1, dim=1)
    states = []
    for normal in spec["normals"]:
        ou.advance(np.array([[normal]]))
        states.append(float(ou.state[0, 0]))
    assert states == spec["states"]
