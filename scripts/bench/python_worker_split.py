"""Where a Python worker's step goes: Gymnasium's own step, GymCopies.step's Python around it, and the
Rust acting core (the rest), timed inside a real worker run against a real learner, beside the baseline
loop of python_worker.py (SyncVectorEnv stepping random actions).

    .native/worker-venv/bin/python scripts/bench/python_worker_split.py [--steps N] [--env ID] [--expressions]

The timers wrap SyncVectorEnv.step and GymCopies.step (perf_counter around each call, about 0.1 µs
each); the acting thread's CPU time over the run says whether it waited. One run; microseconds a step.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import gymnasium as gym
import rewardmux_worker.environment as environment

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import python_worker as bench

SPENT = {"env": 0.0, "copies": 0.0, "calls": 0, "cpu": None, "wall": None}


def timed_env_step(step):
    def wrapper(self, actions):
        start = time.perf_counter()
        if SPENT["cpu"] is None:
            SPENT["cpu"], SPENT["wall"] = time.thread_time(), start
        out = step(self, actions)
        SPENT["env"] += time.perf_counter() - start
        SPENT["calls"] += 1
        SPENT["cpu_end"], SPENT["wall_end"] = time.thread_time(), time.perf_counter()
        return out

    return wrapper


def timed_copies_step(step):
    def wrapper(self, actions):
        start = time.perf_counter()
        out = step(self, actions)
        SPENT["copies"] += time.perf_counter() - start
        return out

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--env", choices=sorted(bench.SETUPS), default="HalfCheetah-v5")
    parser.add_argument("--expressions", action="store_true")
    parser.add_argument("--binary", default=str(bench.ROOT / "target/release/rewardmux"))
    args = parser.parse_args()
    plain_env_step = gym.vector.SyncVectorEnv.step
    gym.vector.SyncVectorEnv.step = timed_env_step(plain_env_step)
    environment.GymCopies.step = timed_copies_step(environment.GymCopies.step)
    rate = bench.worker_rate(pathlib.Path(args.binary), args.env, 1, args.steps, args.expressions)
    gym.vector.SyncVectorEnv.step = plain_env_step
    calls = SPENT["calls"]
    step, env, copies = 1e6 / rate, 1e6 * SPENT["env"] / calls, 1e6 * SPENT["copies"] / calls
    cpu = (SPENT["cpu_end"] - SPENT["cpu"]) / (SPENT["wall_end"] - SPENT["wall"])
    baseline = 1e6 / bench.gymnasium_rate(args.env, 1, args.steps)
    print(f"{args.env}, {'expressions' if args.expressions else 'Python signals'}, one copy, {args.steps} steps")
    print(f"worker: {step:.1f} µs a step; Gymnasium's step inside it {env:.1f} µs; GymCopies.step's own "
          f"Python {copies - env:.1f} µs; the Rust core and the rest {step - copies:.1f} µs")
    print(f"the acting thread on the CPU {cpu:.0%} of the time; the baseline loop: {baseline:.1f} µs a step")


main()
