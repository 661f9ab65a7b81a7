"""Python worker throughput against Gymnasium's own vectorised stepping, side by side in one run.

    .native/worker-venv/bin/python scripts/bench/python_worker.py [--steps N] [--copies 1 4 16]

For each number of copies K: (1) Gymnasium's SyncVectorEnv (same-step auto-reset, as the worker uses)
stepping CartPole-v1 with random actions; (2) the Python worker (numpy policy, φ of s and s′ for Fu's
two signals, columnar batches, credits) streaming to a real `rewardmux learner` whose config asks for
few updates (replay_ratio 0.01), so that the learner does not hold the worker back. Rates are
environment steps per second of wall time; a table in Markdown on stdout.
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import subprocess
import tempfile
import time

import gymnasium as gym
import numpy as np

from rewardmux_worker import WorkerOptions, load_signals, run_worker

ROOT = pathlib.Path(__file__).resolve().parents[2]
CONFIG = """signals = "fu-cartpole"
[env]
id = "CartPole-v1"
[agent]
kind = "dqn"
hidden = [64, 64]
[strategy]
kind = "select"
[train]
num_envs = {copies}
replay_ratio = 0.01
budget = {{ steps = {steps} }}
"""


def gymnasium_rate(copies: int, steps: int) -> float:
    envs = gym.vector.SyncVectorEnv(
        [lambda: gym.make("CartPole-v1")] * copies, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(steps // copies):
        envs.step(rng.integers(0, 2, copies))
    elapsed = time.perf_counter() - start
    envs.close()
    return (steps // copies) * copies / elapsed


def worker_rate(binary: pathlib.Path, copies: int, steps: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        config = pathlib.Path(tmp) / "config.toml"
        config.write_text(CONFIG.format(copies=copies, steps=steps))
        learner = subprocess.Popen(
            [binary, "learner", "--listen", "127.0.0.1:0", "--config", config, "--out", pathlib.Path(tmp) / "run"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )
        try:
            address = learner.stdout.readline().strip().removeprefix("listening on ")
            signals = load_signals(ROOT / "python/examples/cartpole_fu_signals.py")
            options = WorkerOptions(learner=f"http://{address}", env="CartPole-v1", signals=signals)
            start = time.perf_counter()
            counters = run_worker(options)
            elapsed = time.perf_counter() - start
        finally:
            learner.wait(timeout=60)
    return counters.env_steps / elapsed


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
    args = parser.parse_args()
    print(f"CPU: {cpu_model()}; Python {platform.python_version()}, Gymnasium {gym.__version__}; {args.steps} steps per row\n")
    print("| copies | Gymnasium SyncVectorEnv (steps/s) | Python worker → learner (steps/s) | ratio |")
    print("|---:|---:|---:|---:|")
    for copies in args.copies:
        baseline = gymnasium_rate(copies, args.steps)
        worker = worker_rate(pathlib.Path(args.binary), copies, args.steps)
        print(f"| {copies} | {baseline:,.0f} | {worker:,.0f} | {worker / baseline:.2f} |", flush=True)


if __name__ == "__main__":
    main()
