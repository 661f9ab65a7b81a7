"""Writes golden trajectories of Gymnasium 1.x (and MuJoCo 3.17) for the Rust environment tests.

Each case sets an exact simulator state, applies a fixed action sequence and records, per step, the
observation, reward, terminated and truncated flags and the simulator state. Run with
`scripts/golden/make_golden.sh` (it makes a private virtual environment under .native/).
"""

import json
import math
import pathlib
import sys

import gymnasium as gym
import numpy as np

OUT = pathlib.Path(sys.argv[1])


def set_state(env, env_id, state):
    u = env.unwrapped
    if env_id == "Reacher-v5":
        u.set_state(np.array(state[:4], dtype=np.float64), np.array(state[4:], dtype=np.float64))
    elif env_id == "MountainCar-v0":
        u.state = np.array(state, dtype=np.float64)
    else:
        # As reset() leaves it: float64 (MountainCarContinuous stores float32 only after a step).
        u.state = np.array(state, dtype=np.float64)


def get_state(env, env_id):
    u = env.unwrapped
    if env_id == "Reacher-v5":
        return [float(v) for v in np.concatenate([u.data.qpos, u.data.qvel])]
    return [float(v) for v in u.state]


def run_case(env_id, state, actions, max_episode_steps=None):
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    set_state(env, env_id, state)
    steps = []
    for a in actions:
        action = int(a) if isinstance(env.action_space, gym.spaces.Discrete) else np.array(a, dtype=np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        steps.append({
            "obs": [float(v) for v in obs],
            "reward": float(reward),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "state": get_state(env, env_id),
        })
        if terminated or truncated:
            break
    return {"env": env_id, "max_episode_steps": max_episode_steps, "state": state, "actions": actions, "steps": steps}


def main():
    rng = np.random.default_rng(12345)
    cases = []
    # CartPole: a balancing controller (long), a push over the edge (terminates), a short time limit.
    def balance(n, state):
        env = gym.make("CartPole-v1")
        env.reset(seed=0)
        env.unwrapped.state = np.array(state, dtype=np.float64)
        acts = []
        for _ in range(n):
            x, xd, th, thd = env.unwrapped.state
            a = int(th + 0.5 * thd + 0.01 * x + 0.05 * xd > 0)
            acts.append(a)
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        return acts
    cases.append(run_case("CartPole-v1", [0.01, -0.02, 0.03, 0.04], balance(120, [0.01, -0.02, 0.03, 0.04])))
    cases.append(run_case("CartPole-v1", [2.3, 1.0, 0.0, 0.0], [1] * 20))
    cases.append(run_case("CartPole-v1", [0.0, 0.0, 0.15, 1.0], [0] * 20))
    cases.append(run_case("CartPole-v1", [0.0, 0.0, 0.0, 0.0], [0, 1] * 10, max_episode_steps=12))
    # Pendulum: hanging down with random torques to the time limit; fast and wrapped angles.
    cases.append(run_case("Pendulum-v1", [math.pi, 0.0], rng.uniform(-2, 2, (200, 1)).tolist()))
    cases.append(run_case("Pendulum-v1", [7.0, 7.9], [[2.0]] * 30))
    cases.append(run_case("Pendulum-v1", [-0.3, -5.0], [[-2.0], [0.0], [1.5]] * 10))
    # MountainCar: into the left wall, to the goal, random to the time limit.
    cases.append(run_case("MountainCar-v0", [-1.15, -0.05], [0] * 30))
    cases.append(run_case("MountainCar-v0", [0.4, 0.06], [2] * 20))
    cases.append(run_case("MountainCar-v0", [-0.5, 0.0], rng.integers(0, 3, 200).tolist()))
    # MountainCarContinuous: pushing, into the left wall, to the goal, random with a short limit.
    cases.append(run_case("MountainCarContinuous-v0", [-0.5, 0.0], rng.uniform(-1, 1, (150, 1)).tolist()))
    cases.append(run_case("MountainCarContinuous-v0", [-1.15, -0.06], [[-1.0]] * 30))
    cases.append(run_case("MountainCarContinuous-v0", [0.35, 0.06], [[1.0]] * 30))
    cases.append(run_case("MountainCarContinuous-v0", [-0.3, 0.01], rng.uniform(-1, 1, (40, 1)).tolist(), max_episode_steps=25))
    # Reacher: from a reset-like state to the time limit; joint 1 against its limit at speed.
    cases.append(run_case("Reacher-v5", [0.05, -0.08, 0.1, -0.12, 0.003, -0.004, 0.0, 0.0], rng.uniform(-1, 1, (50, 2)).tolist()))
    cases.append(run_case("Reacher-v5", [1.0, 2.9, -0.15, 0.05, 2.0, 8.0, 0.0, 0.0], [[1.0, 1.0]] * 25))
    cases.append(run_case("Reacher-v5", [-2.0, -1.0, 0.19, 0.0, -1.0, 0.5, 0.0, 0.0], rng.uniform(-1, 1, (30, 2)).tolist(), max_episode_steps=20))
    by_env = {}
    for c in cases:
        by_env.setdefault(c["env"], []).append(c)
    OUT.mkdir(parents=True, exist_ok=True)
    for env_id, env_cases in by_env.items():
        meta = {"gymnasium": gym.__version__, "numpy": np.__version__}
        if env_id == "Reacher-v5":
            import mujoco
            meta["mujoco"] = mujoco.__version__
        (OUT / f"{env_id}.json").write_text(json.dumps({"generated_by": meta, "cases": env_cases}, separators=(",", ":")) + "\n")
        print(env_id, len(env_cases), "cases", sum(len(c["steps"]) for c in env_cases), "steps")


main()
