"""The acting side of the agents in numpy: the learner's policy network from its PyTorch-layout flat
weights, and the exploration the run config asks for (ε-greedy decayed per episode or linearly for DQN,
Ornstein–Uhlenbeck noise for DDPG). It mirrors ``crates/actor/src/policy.rs`` operation for operation
(float32, ReLU hidden layers, tanh scaled to the action bounds) so a Python worker acts as a Rust one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class Policy:
    """A ReLU MLP of ``widths`` (input first); with ``bounds`` (low, high arrays) its output goes
    through tanh scaled to them (a DDPG actor), else it is the Q values."""

    def __init__(self, widths: list[int], bounds: tuple[np.ndarray, np.ndarray] | None = None):
        self.widths = list(widths)
        self.bounds = bounds
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []

    @property
    def num_params(self) -> int:
        return sum(i * o + o for i, o in zip(self.widths, self.widths[1:], strict=False))

    def load(self, params) -> None:
        """Takes the flat weights: per layer the weight (out × in, row-major) then the bias."""
        flat = np.asarray(params, dtype=np.float32)
        if flat.size != self.num_params:
            raise ValueError(f"the learner's policy has {flat.size} parameters, this worker expects {self.num_params}")
        self.layers, at = [], 0
        for n_in, n_out in zip(self.widths, self.widths[1:], strict=False):
            weight = flat[at : at + n_in * n_out].reshape(n_out, n_in)
            bias = flat[at + n_in * n_out : at + n_in * n_out + n_out]
            # Kept transposed and contiguous: the forward is obs @ Wᵀ.
            self.layers.append((np.ascontiguousarray(weight.T), bias))
            at += n_in * n_out + n_out

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """Outputs for a ``K × obs_dim`` batch of observations, ``K × outputs``."""
        h = np.asarray(obs, dtype=np.float32)
        for i, (weight_t, bias) in enumerate(self.layers):
            h = h @ weight_t + bias
            if i + 1 < len(self.layers):
                np.maximum(h, 0.0, out=h)
        if self.bounds is None:
            return h
        low, high = self.bounds
        return low + (np.tanh(h) + 1.0) * 0.5 * (high - low)


class Draws:
    """Uniform draws from a generator, taken a block at a time: one numpy call per draw costs more than
    the draw, and a worker step needs a few."""

    BLOCK = 4096

    def __init__(self, rng: np.random.Generator):
        self.rng, self.block, self.at = rng, np.empty(0), 0

    def take(self, n: int) -> np.ndarray:
        if self.at + n > len(self.block):
            self.block, self.at = self.rng.random(max(self.BLOCK, n)), 0
        self.at += n
        return self.block[self.at - n : self.at]


@dataclass
class EpsilonGreedy:
    """ε-greedy with ε multiplied by ``decay`` after every episode of any copy, down to ``floor``; or,
    with ``linear_steps``, falling linearly from its start to ``floor`` over that many actions (every
    copy's action counted), as the Rust ``EpsilonGreedy::linear``."""

    epsilon: float
    decay: float
    floor: float
    linear_steps: int | None = None
    taken: int = 0

    def __post_init__(self) -> None:
        self.start = self.epsilon

    def _linear(self, taken: np.ndarray) -> np.ndarray:
        assert self.linear_steps is not None
        falling = self.start + (self.floor - self.start) * (taken / self.linear_steps)
        return np.where(taken >= self.linear_steps, self.floor, falling)

    def act(self, q: np.ndarray, draws: Draws) -> np.ndarray:
        actions = q.argmax(axis=1)  # the first maximum on ties, as the Rust actor
        u = draws.take(2 * len(q))
        thresholds: float | np.ndarray = self.epsilon
        if self.linear_steps is not None:
            # Copy k acts with ε after the k actions before it, as the Rust actor goes copy by copy.
            thresholds = np.concatenate(([self.epsilon], self._linear(self.taken + np.arange(1, len(q)))))
            self.taken += len(q)
            self.epsilon = float(self._linear(np.array(self.taken)))
        explore = u[: len(q)] < thresholds
        if explore.any():
            actions[explore] = (u[len(q) :][explore] * q.shape[1]).astype(np.int64)
        return actions

    def end_episode(self, _copy: int) -> None:
        if self.linear_steps is None:
            self.epsilon = max(self.epsilon * self.decay, self.floor)

    @property
    def level(self) -> float:
        return self.epsilon


class OrnsteinUhlenbeck:
    """x ← x − θx·dt + σ√dt·N(0, 1) per copy and action dimension, added to the action and clipped."""

    def __init__(self, theta: float, sigma: float, dt: float, copies: int, dim: int):
        self.theta, self.sigma, self.dt = theta, sigma, dt
        self.state = np.zeros((copies, dim))

    def perturb(self, actions: np.ndarray, low: np.ndarray, high: np.ndarray, draws: Draws) -> np.ndarray:
        self.advance(draws.rng.standard_normal(self.state.shape))
        return np.clip(actions + self.state.astype(np.float32), low, high)

    def advance(self, noise: np.ndarray) -> None:
        """One step of every process with these N(0, 1) draws (in float64, as the Rust process)."""
        self.state += -self.theta * self.state * self.dt + self.sigma * np.sqrt(self.dt) * noise

    def end_episode(self, copy: int) -> None:
        self.state[copy] = 0.0

    @property
    def level(self) -> float:
        return self.sigma


class Actor:
    """The policy and its exploration for K copies, built from the run config's ``[agent]`` table."""

    def __init__(self, agent: dict, obs_dim: int, action_space, copies: int):
        self.discrete = agent["kind"] == "dqn"
        self.exploration: EpsilonGreedy | OrnsteinUhlenbeck
        if self.discrete:
            hidden = agent.get("hidden", [64, 64])
            self.policy = Policy([obs_dim, *hidden, int(action_space.n)])
            self.exploration = EpsilonGreedy(
                agent.get("epsilon_start", 0.9),
                agent.get("epsilon_decay", 0.95),
                agent.get("epsilon_min", 0.01),
                agent.get("epsilon_decay_steps"),
            )
        else:
            low = np.asarray(action_space.low, dtype=np.float32).ravel()
            high = np.asarray(action_space.high, dtype=np.float32).ravel()
            self.bounds = (low, high)
            hidden = agent.get("hidden", [256, 256])
            self.policy = Policy([obs_dim, *hidden, low.size], self.bounds)
            self.exploration = OrnsteinUhlenbeck(
                agent.get("ou_theta", 0.15), agent.get("ou_sigma", 0.2), agent.get("ou_dt", 0.01), copies, low.size
            )

    def act(self, obs: np.ndarray, draws: Draws) -> np.ndarray:
        """Actions for a ``K × obs_dim`` batch: ``K`` integers (DQN) or ``K × action_dim`` floats."""
        out = self.policy.forward(obs)
        if isinstance(self.exploration, EpsilonGreedy):
            return self.exploration.act(out, draws)
        return self.exploration.perturb(out, *self.bounds, draws)
