"""The environment side of a Python worker: K copies of a Gymnasium environment stepped together with
same-step auto-reset (a finished copy's true last observation is the transition's s′, and the reset
observation is the next s, as in ``crates/envs/src/vector.rs``), the shaping potentials φ of s and s′,
and the episode bookkeeping the learner's ``episodes.csv`` needs.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

from .policy import Draws
from .proto import rewardmux_pb2 as v1

log = logging.getLogger("rewardmux_worker")

#: A named shaping potential φ of one observation (a float32 array of the observation's width).
Signal = tuple[str, Callable[[np.ndarray], float]]


def make_vector_env(
    env: str | Callable[[], gym.Env], copies: int, max_episode_steps: int | None
) -> gym.vector.VectorEnv:
    """``copies`` copies of a Gymnasium id (with the run's step limit) or of a factory the user gives,
    their observations flat (see :func:`flat_observations`)."""
    if isinstance(env, str):
        def make() -> gym.Env:
            if max_episode_steps is None:
                return gym.make(env)
            return gym.make(env, max_episode_steps=max_episode_steps)
    else:
        make = env
    first = flat_observations(make())
    factories = [lambda: first] + [lambda: flat_observations(make())] * (copies - 1)
    return gym.vector.SyncVectorEnv(factories, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def flat_observations(env: gym.Env) -> gym.Env:
    """The learner's networks take one vector of floats: a ``Box`` passes as it is (flattened by the
    loop), a ``Discrete`` observation becomes its one-hot vector and ``Dict``, ``Tuple``,
    ``MultiDiscrete`` and ``MultiBinary`` ones are flattened, all by ``gymnasium.spaces.flatten``
    (so ``[env.external] obs_dim`` is the flattened width, and signals see the flattened observation).
    A space without a fixed flat width (``Graph``, ``Sequence``) is refused by name."""
    space = env.observation_space
    if isinstance(space, gym.spaces.Box):
        return env
    try:
        gym.spaces.flatdim(space)
    except (NotImplementedError, ValueError, TypeError) as error:
        env.close()
        raise ValueError(f"observation space {space} has no flat form for the learner's networks ({error})") from error
    return gym.wrappers.FlattenObservation(env)


def environment_shape(env_id: str, envs: gym.vector.VectorEnv, signals: Sequence[Signal]) -> v1.EnvironmentShape:
    """What the learner checks at registration: observation width, action space, signal names."""
    obs_space, action_space = envs.single_observation_space, envs.single_action_space
    obs_dim = int(np.prod(obs_space.shape or ()))
    shape = v1.EnvironmentShape(id=env_id, obs_dim=obs_dim, signal_names=[n for n, _ in signals])
    if isinstance(action_space, gym.spaces.Discrete):
        shape.discrete_actions = int(action_space.n)
    elif isinstance(action_space, gym.spaces.Box):
        shape.action_low.extend(np.asarray(action_space.low, dtype=np.float32).ravel().tolist())
        shape.action_high.extend(np.asarray(action_space.high, dtype=np.float32).ravel().tolist())
    else:
        raise ValueError(f"{env_id}: action space {action_space} is neither Discrete nor Box")
    return shape


def potentials(signals: Sequence[Signal], obs: np.ndarray) -> np.ndarray:
    """φ of every signal at each of the K observations, ``K × n`` float32. A signal that raises gives
    NaN there (logged once per signal), so that transition is dropped and counted, and the worker lives."""
    out = np.empty((len(obs), len(signals)), dtype=np.float32)
    for k, o in enumerate(obs):
        for i, (name, phi) in enumerate(signals):
            try:
                out[k, i] = phi(o)
            except Exception as error:
                if name not in _FAILED_SIGNALS:
                    _FAILED_SIGNALS.add(name)
                    log.warning("signal %r raised %r; its transitions are dropped", name, error)
                out[k, i] = np.nan
    return out


_FAILED_SIGNALS: set[str] = set()


def _incomplete(copy: int) -> v1.EpisodeSummary:
    """The summary of an episode the learner is not to count: one of its transitions was dropped, or its
    return is not a number (every episode-ending transition the learner receives has a summary)."""
    return v1.EpisodeSummary(env_index=copy, incomplete=True)


class Columns:
    """Transitions collected since the last batch, column by column, in arrays allocated once, and the
    episodes that ended (a batch is cut once ``length`` reaches the limit, so ``capacity`` is the limit
    plus one step of every copy). Values are checked a batch at a time, when it is taken: a row with a
    value that is not finite or beyond ``max_abs_value`` is dropped there (and counted in ``skipped``),
    and so is the summary of the episode it belonged to: the learner counts every copy's episodes from
    the transitions it receives (``env_index`` says whose each is) and refuses a summary that disagrees.
    Checking per step cost about 25 numpy calls a step."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, num_signals: int, max_abs_value: float):
        self.obs = np.empty((capacity, obs_dim), dtype=np.float32)
        self.action = np.empty((capacity, action_dim), dtype=np.float32)
        self.reward = np.empty(capacity, dtype=np.float32)
        self.next_obs = np.empty((capacity, obs_dim), dtype=np.float32)
        self.terminated = np.empty(capacity, dtype=bool)
        self.truncated = np.empty(capacity, dtype=bool)
        self.phi = np.empty((capacity, num_signals), dtype=np.float32)
        self.next_phi = np.empty((capacity, num_signals), dtype=np.float32)
        self.versions = np.empty(capacity, dtype=np.uint64)
        self.copies = np.empty(capacity, dtype=np.uint32)
        #: Per copy, whether a transition of its episode in progress was dropped (in this batch or one before).
        self.broken: set[int] = set()
        self.max_abs_value = np.float32(max_abs_value)
        self.episodes: list = []
        #: The row of each episode's last transition, beside ``episodes``.
        self.episode_rows: list[int] = []
        self.length = 0
        self.skipped = 0

    def take(self, worker_id: int) -> v1.TransitionBatch:
        """The collected transitions within bounds as one batch; empties the columns."""
        n = self.length
        keep = self._in_bounds(n)
        rows: slice | np.ndarray = slice(0, n)
        kept, episodes = n, self.episodes
        if not keep.all() or self.broken:
            rows = np.flatnonzero(keep)
            kept = len(rows)
            self.skipped += n - kept
            episodes = self._whole_episodes(keep)
        batch = v1.TransitionBatch(
            worker_id=worker_id,
            len=kept,
            obs=self.obs[rows].ravel().tolist(),
            action=self.action[rows].ravel().tolist(),
            reward=self.reward[rows].tolist(),
            next_obs=self.next_obs[rows].ravel().tolist(),
            terminated=self.terminated[rows].tolist(),
            truncated=self.truncated[rows].tolist(),
            phi=self.phi[rows].ravel().tolist(),
            next_phi=self.next_phi[rows].ravel().tolist(),
            weights_version=self.versions[rows].tolist(),
            episodes=episodes,
            env_index=self.copies[rows].tolist(),
        )
        self.episodes, self.episode_rows, self.length = [], [], 0
        return batch

    def _whole_episodes(self, keep: np.ndarray) -> list:
        """The summaries of episodes none of whose transitions was dropped, row by row in order."""
        ends = dict(zip(self.episode_rows, self.episodes, strict=True))
        whole = []
        for row in range(self.length):
            copy = int(self.copies[row])
            if not keep[row]:
                self.broken.add(copy)
            if keep[row] and bool(self.terminated[row] or self.truncated[row]):
                whole.append(ends[row] if copy not in self.broken else _incomplete(copy))
                self.broken.discard(copy)
            # A dropped last transition hides the episode's end from the learner, which then counts it
            # and the next one as one: the copy stays broken through the next end it receives.
        return whole

    def _in_bounds(self, n: int) -> np.ndarray:
        """Per row, whether every value is within the bound (NaN is not)."""
        keep = np.abs(self.reward[:n]) <= self.max_abs_value
        for column in (self.obs, self.action, self.next_obs, self.phi, self.next_phi):
            keep &= (np.abs(column[:n]) <= self.max_abs_value).all(axis=1)
        return keep

    def add(self, obs, action, reward, next_obs, terminated, truncated, phi, next_phi, version) -> None:
        """Appends one step of every copy."""
        at = self.length
        end = at + len(obs)
        self.obs[at:end] = obs
        self.action[at:end] = action
        self.reward[at:end] = reward
        self.next_obs[at:end] = next_obs
        self.terminated[at:end] = terminated
        self.truncated[at:end] = truncated
        self.phi[at:end] = phi
        self.next_phi[at:end] = next_phi
        self.versions[at:end] = version
        self.copies[at:end] = np.arange(len(obs), dtype=np.uint32)
        self.length = end


class EnvironmentLoop:
    """Act → step K copies → columns → episode ends (the columns drop what is out of bounds when a
    batch is taken, as the Rust loop drops it when it steps)."""

    def __init__(
        self,
        envs: gym.vector.VectorEnv,
        signals: Sequence[Signal],
        actor,
        seed: int,
        max_abs_value: float = float("inf"),
    ):
        self.envs, self.signals, self.actor = envs, list(signals), actor
        self.max_abs_value = np.float32(max_abs_value)
        self.draws = Draws(np.random.default_rng(seed ^ 0xAC70))
        obs, _ = envs.reset(seed=seed)  # copy k starts from seed + k, as the Rust copies
        self.obs = self._flat(obs)
        self.phi = potentials(self.signals, self.obs)
        self.returns = np.zeros(envs.num_envs)
        self.lengths = np.zeros(envs.num_envs, dtype=np.int64)

    def _flat(self, obs) -> np.ndarray:
        return np.asarray(obs, dtype=np.float32).reshape(self.envs.num_envs, -1)

    def columns(self, limit: int) -> Columns:
        """Columns for batches of ``limit`` transitions from this loop's copies."""
        copies = self.envs.num_envs
        action_dim = 1 if self.actor.discrete else self.actor.bounds[0].size
        return Columns(limit + copies, self.obs.shape[1], action_dim, len(self.signals), float(self.max_abs_value))

    def step(self, columns: Columns, version: int) -> int:
        """One step of every copy into ``columns``; returns K."""
        actions = self.actor.act(self.obs, self.draws)
        obs, reward, terminated, truncated, info = self.envs.step(actions)
        obs = self._flat(obs)
        done = terminated | truncated
        any_done = done.any()
        next_obs = obs
        if any_done:
            next_obs = obs.copy()
            final = info["final_obs"]
            for k in np.flatnonzero(done):
                next_obs[k] = np.asarray(final[k], dtype=np.float32).ravel()
        next_phi = potentials(self.signals, next_obs)
        wire_actions = np.asarray(actions, dtype=np.float32).reshape(len(obs), -1)
        columns.add(self.obs, wire_actions, reward, next_obs, terminated, truncated, self.phi, next_phi, version)
        self.returns += reward
        self.lengths += 1
        # φ(s) of the next step is this step's φ(s′), except where a copy was reset.
        self.obs, self.phi = obs, next_phi
        if any_done:
            self._end_episodes(done, columns, version)
        return len(obs)

    def _end_episodes(self, done: np.ndarray, columns: Columns, version: int) -> None:
        first_row = columns.length - len(done)
        for k in np.flatnonzero(done):
            # An episode whose return is not a number is not counted (its transitions are dropped).
            summary = _incomplete(int(k))
            if np.isfinite(self.returns[k]):
                summary = v1.EpisodeSummary(
                    env_return=float(self.returns[k]),
                    length=int(self.lengths[k]),
                    weights_version=version,
                    exploration=float(self.actor.exploration.level),
                    env_index=int(k),
                )
            columns.episodes.append(summary)
            columns.episode_rows.append(first_row + int(k))
            self.actor.exploration.end_episode(int(k))
            self.returns[k], self.lengths[k] = 0.0, 0
        self.phi = self.phi.copy()
        self.phi[done] = potentials(self.signals, self.obs[done])
