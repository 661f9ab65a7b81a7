"""The environment side of a Python worker, all that is Python in it: K copies of a Gymnasium
environment stepped together with same-step auto-reset (a finished copy's true last observation is the
transition's s′, and the reset observation is the next s, as in ``crates/envs/src/vector.rs``) and the
shaping potentials φ of s and s′. The acting, the bounds, the batching, the episode books and the
session are the Rust worker's own code (``rewardmux_worker._core``).
"""

from __future__ import annotations

import logging
import tomllib
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

log = logging.getLogger("rewardmux_worker")

#: A named shaping potential φ of one observation (a float32 array of the observation's width).
Signal = tuple[str, Callable[[np.ndarray], float]]


def make_vector_env(
    env: str | Callable[[], gym.Env], copies: int, max_episode_steps: int | None
) -> gym.vector.VectorEnv:
    """``copies`` copies of a Gymnasium id or of a factory the user gives, with the run's step limit
    (see :func:`with_step_limit`), their observations flat (see :func:`flat_observations`)."""
    if isinstance(env, str):
        def make() -> gym.Env:
            if max_episode_steps is None:
                return gym.make(env)
            return gym.make(env, max_episode_steps=max_episode_steps)
    else:
        def make() -> gym.Env:
            return with_step_limit(env(), max_episode_steps)
    first = flat_observations(make())
    factories = [lambda: first] + [lambda: flat_observations(make())] * (copies - 1)
    return gym.vector.SyncVectorEnv(factories, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def with_step_limit(env: gym.Env, max_episode_steps: int | None) -> gym.Env:
    """A factory's environment with the run's step limit, a ``TimeLimit`` around it (a registered id gets
    it from ``gym.make``). A ``TimeLimit`` the factory put inside that ends episodes sooner would make the
    run's limit a lie: refused, never dropped."""
    if max_episode_steps is None:
        return env
    inner = env
    while isinstance(inner, gym.Wrapper):
        sooner = getattr(inner, "_max_episode_steps", None) if isinstance(inner, gym.wrappers.TimeLimit) else None
        if sooner is not None and sooner < max_episode_steps:
            env.close()
            raise ValueError(
                f"the factory's environment ends its episodes at {sooner} steps (a TimeLimit inside it), but "
                f"the run sets [env] max_episode_steps = {max_episode_steps}: raise the factory's limit to at "
                f"least that, or set the run's to {sooner}"
            )
        inner = inner.env
    return gym.wrappers.TimeLimit(env, max_episode_steps)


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


def environment_shape(env_id: str, envs: gym.vector.VectorEnv, signals: Sequence[Signal]) -> dict:
    """What the learner checks at registration: observation width, action space, signal names."""
    obs_space, action_space = envs.single_observation_space, envs.single_action_space
    shape: dict = {
        "id": env_id,
        "obs_dim": int(np.prod(obs_space.shape or ())),
        "signal_names": [n for n, _ in signals],
        "discrete_actions": 0,
    }
    if isinstance(action_space, gym.spaces.Discrete):
        shape["discrete_actions"] = int(action_space.n)
    elif isinstance(action_space, gym.spaces.Box):
        shape["action_low"] = np.asarray(action_space.low, dtype=np.float32).ravel().tolist()
        shape["action_high"] = np.asarray(action_space.high, dtype=np.float32).ravel().tolist()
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


class GymCopies:
    """K copies stepped for the Rust acting core (``rewardmux_worker._core``), which acts, checks
    bounds, batches and keeps the episode books: this class only steps Gymnasium with same-step
    auto-reset and evaluates the signals. A step's numbers go back in one float32 array it owns, a row
    per copy, and the rewards in float64 as Gymnasium returned them, so that a return is summed from the
    environment's own numbers (see :meth:`step`): two arrays cross into Rust per step, not seven."""

    def __init__(self, envs: gym.vector.VectorEnv, signals: Sequence[Signal], seed: int):
        self.envs, self.signals = envs, list(signals)
        self.copies = envs.num_envs
        self.discrete = isinstance(envs.single_action_space, gym.spaces.Discrete)
        self.action_shape = (self.copies, *(envs.single_action_space.shape or ()))
        obs, _ = envs.reset(seed=seed)  # copy k starts from seed + k, as the Rust copies
        self.obs = self._flat(obs)
        self.obs_dim = self.obs.shape[1]
        self.num_signals = len(self.signals)
        self.phi = potentials(self.signals, self.obs)
        d, n = self.obs_dim, self.num_signals
        self.out = np.empty((self.copies, 2 * d + 2 * n + 2), dtype=np.float32)
        self.rewards = np.empty(self.copies, dtype=np.float64)
        # Views of `out`: s′, φ(s′), the next s, its φ, terminated, truncated.
        self.columns = (
            self.out[:, :d],
            self.out[:, d : d + n],
            self.out[:, d + n : 2 * d + n],
            self.out[:, 2 * d + n : 2 * d + 2 * n],
            self.out[:, -2],
            self.out[:, -1],
        )

    def _flat(self, obs) -> np.ndarray:
        return np.asarray(obs, dtype=np.float32).reshape(self.copies, -1)

    def close(self) -> None:
        """Closes the copies (the Rust core calls it when its session ends)."""
        self.envs.close()

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        """The states to act on and their φ (``K × obs_dim``, ``K × n``)."""
        return np.ascontiguousarray(self.obs), np.ascontiguousarray(self.phi)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Steps every copy with ``actions`` (flat float32, as the Rust actor writes them). Returns, a row
        per copy: s′ and φ(s′) of the state reached (a finished copy's last observation), the state to
        act on next and its φ (a finished copy's reset state), terminated and truncated (0 or 1); and the
        ``K`` rewards, float64."""
        chosen = actions.astype(np.int64) if self.discrete else actions.reshape(self.action_shape)
        obs, reward, terminated, truncated, info = self.envs.step(chosen)
        next_obs, next_phi, obs_out, phi_out, terminated_out, truncated_out = self.columns
        obs = self._flat(obs)
        next_obs[:] = obs
        finished = np.flatnonzero(terminated | truncated) if terminated.any() or truncated.any() else ()
        for k in finished:
            next_obs[k] = np.asarray(info["final_obs"][k], dtype=np.float32).ravel()
        obs_out[:] = obs
        # Without Python signals (expressions the Rust core evaluates) there are no φ columns to fill.
        if self.num_signals:
            next_phi[:] = potentials(self.signals, next_obs)
            phi_out[:] = next_phi
            if len(finished):
                phi_out[finished] = potentials(self.signals, obs[finished])
        self.rewards[:], terminated_out[:], truncated_out[:] = reward, terminated, truncated
        self.obs, self.phi = obs_out, phi_out
        return self.out, self.rewards


class GymEnvironments:
    """Makes the copies a session of the Rust core asks for: ``env`` is a Gymnasium id or a factory of
    one environment, ``signals`` the φ functions. ``label`` names the environment to the learner
    (default: the id)."""

    def __init__(self, env: str | Callable[[], gym.Env], signals: Sequence[Signal], label: str | None = None):
        self.env, self.signals = env, list(signals)
        self.label = label or (env if isinstance(env, str) else getattr(env, "__name__", "custom"))

    #: The ``[env]`` keys this worker honours; any other (``continuous_car_reward``) changes what a
    #: built-in environment returns, which Gymnasium's would not do: refused, never dropped.
    HONOURED = frozenset({"id", "max_episode_steps", "external", "aliases"})

    def _max_episode_steps(self, acting_toml: str) -> int | None:
        table = tomllib.loads(acting_toml).get("env", {})
        unknown = sorted(set(table) - self.HONOURED)
        if unknown:
            raise ValueError(
                f"the run sets [env] {', '.join(unknown)}, which a Gymnasium environment cannot honour: "
                "run the Rust worker (`rewardmux worker`) for a built-in environment with its options"
            )
        steps = table.get("max_episode_steps")
        return int(steps) if steps is not None else None

    def shape(self, acting_toml: str) -> dict:
        """The shape of what :meth:`make` will make, for the learner to check at registration."""
        self._max_episode_steps(acting_toml)
        probe = make_vector_env(self.env, 1, None)
        try:
            return environment_shape(self.label, probe, self.signals)
        finally:
            probe.close()

    def make(self, acting_toml: str, copies: int, seed: int) -> GymCopies:
        """``copies`` copies with the run's step limit, reset with seeds ``seed, seed + 1, …``."""
        limit = self._max_episode_steps(acting_toml)
        return GymCopies(make_vector_env(self.env, copies, limit), self.signals, seed)
