"""Python worker throughput against Gymnasium's own vectorised stepping, side by side in one run.

    .native/worker-venv/bin/python scripts/bench/python_worker.py [--steps N] [--copies 1 4 16] [--env ID]

For each number of copies K: (1) Gymnasium's SyncVectorEnv (same-step auto-reset, as the worker uses)
stepping the environment with random actions; (2) the Python worker (the Rust acting core: policy,
exploration, batches, credits; φ of s and s′ for the example signals in Python) streaming to a real
`rewardmux learner` whose config asks for few updates (replay_ratio 0.01), so that the learner does not
hold the worker back. Rates are environment steps per second of wall time, with the process's peak
resident memory after each row (the worker runs in it); a table in Markdown on stdout.
`--env HalfCheetah-v5` (DDPG 2×256, MuJoCo: `pip install "gymnasium[mujoco]"`) measures an environment
whose step costs what real ones do; CartPole-v1 (DQN 64×64, Fu's signals) is the default. `--expressions`
gives the same signals as `[[signals]]` expressions of the run's config, which the worker's Rust core
evaluates (no Python call per step for φ); CartPole then runs as an external environment (Gymnasium's).
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import resource
import subprocess
import tempfile
import time

import gymnasium as gym
from rewardmux_worker import load_signals, run_worker

ROOT = pathlib.Path(__file__).resolve().parents[2]
TRAIN = """[train]
num_envs = {copies}
replay_ratio = 0.01
budget = {{ steps = {steps} }}
"""
CARTPOLE = """signals = "fu-cartpole"
[env]
id = "CartPole-v1"
[agent]
kind = "dqn"
hidden = [64, 64]
[strategy]
kind = "select"
"""
HALF_CHEETAH = """[env]
id = "HalfCheetah-v5"
[env.external]
obs_dim = 17
action = { low = [-1.0, -1.0, -1.0, -1.0, -1.0, -1.0], high = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0] }
signals = ["forward_speed", "upright"]
[agent]
kind = "ddpg"
hidden = [256, 256]
[strategy]
kind = "select"
"""
#: The same signals as expressions of the observation (`--expressions`), for an external environment.
EXPRESSIONS = {
    "CartPole-v1": """[env]
id = "CartPole-v1"
[env.external]
obs_dim = 4
action = { discrete = 2 }
[[signals]]
name = "cart_position"
expr = "-abs(obs_0)"
[[signals]]
name = "pole_angle"
expr = "-abs(obs_2)"
[agent]
kind = "dqn"
hidden = [64, 64]
[strategy]
kind = "select"
""",
    "HalfCheetah-v5": HALF_CHEETAH.replace('signals = ["forward_speed", "upright"]\n', "")
    + """[[signals]]
name = "forward_speed"
expr = "obs_8"
[[signals]]
name = "upright"
expr = "-abs(obs_1)"
""",
}
#: Per environment: the learner's config and the worker's signals file.
SETUPS = {
    "CartPole-v1": (CARTPOLE, "cartpole_fu_signals.py"),
    "HalfCheetah-v5": (HALF_CHEETAH, "half_cheetah_signals.py"),
}


def gymnasium_rate(env: str, copies: int, steps: int) -> float:
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(env)] * copies, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(64)]
    start = time.perf_counter()
    for i in range(steps // copies):
        envs.step(actions[i % 64])
    elapsed = time.perf_counter() - start
    envs.close()
    return (steps // copies) * copies / elapsed


def worker_rate(binary: pathlib.Path, env: str, copies: int, steps: int, expressions: bool) -> float:
    config_text, signals_file = SETUPS[env]
    if expressions:
        config_text = EXPRESSIONS[env]
    with tempfile.TemporaryDirectory() as tmp:
        config = pathlib.Path(tmp) / "config.toml"
        config.write_text(config_text + TRAIN.format(copies=copies, steps=steps))
        learner = subprocess.Popen(
            [binary, "learner", "--listen", "127.0.0.1:0", "--config", config, "--out", pathlib.Path(tmp) / "run"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )
        try:
            address = learner.stdout.readline().strip().removeprefix("listening on ")
            signals = [] if expressions else load_signals(ROOT / "python/examples" / signals_file)
            start = time.perf_counter()
            done = run_worker(env, signals, f"http://{address}")
            elapsed = time.perf_counter() - start
        finally:
            learner.wait(timeout=60)
    return done["env_steps"] / elapsed


def cpu_model() -> str:
    for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--copies", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--binary", default=str(ROOT / "target/release/rewardmux"))
    parser.add_argument("--env", choices=sorted(SETUPS), default="CartPole-v1")
    parser.add_argument("--expressions", action="store_true", help="the signals as [[signals]] expressions")
    args = parser.parse_args()
    signals = "expressions evaluated in Rust" if args.expressions else "Python functions"
    print(
        f"{args.env}; signals: {signals}; CPU: {cpu_model()}; Python {platform.python_version()}, "
        f"Gymnasium {gym.__version__}; {args.steps} steps per row\n"
    )
    print("| copies | Gymnasium SyncVectorEnv (steps/s) | Python worker → learner (steps/s) | ratio | peak RSS (MiB) |")
    print("|---:|---:|---:|---:|---:|")
    for copies in args.copies:
        baseline = gymnasium_rate(args.env, copies, args.steps)
        worker = worker_rate(pathlib.Path(args.binary), args.env, copies, args.steps, args.expressions)
        # The worker runs in this process: its peak resident memory so far (Linux reports KiB).
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"| {copies} | {baseline:,.0f} | {worker:,.0f} | {worker / baseline:.2f} | {peak:.1f} |", flush=True)


if __name__ == "__main__":
    main()
