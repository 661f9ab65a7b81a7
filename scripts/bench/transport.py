"""The learner's transport, side by side for several `rewardmux` binaries in one run.

    .native/worker-venv/bin/python scripts/bench/transport.py --binary OLD --binary target/release/rewardmux

It needs grpcio and grpcio-tools beside the worker package (`pip install grpcio grpcio-tools`): the
client is a stock gRPC stack, compiled from proto/ for this run, as a user of another language has it.

For each binary: the median latency of 50 `Register` calls, 50 `GetStatus` calls and 20 `WatchWeights`
calls (call to first pushed weights) from a stock grpcio client on one channel; the Rust path's
transitions per second into replay (`rewardmux bench ingest`); and the Python worker's environment
steps per second into the learner (`python_worker.worker_rate`, one CartPole copy). A Markdown table
on stdout, with the CPU.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import grpc

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from python_worker import cpu_model, worker_rate  # noqa: E402



def compiled_stubs():
    """rewardmux.proto compiled by grpcio-tools into a temporary folder, imported from there."""
    from grpc_tools import protoc

    root = pathlib.Path(__file__).resolve().parents[2]
    out = tempfile.mkdtemp(prefix="rewardmux-stubs-")
    include = pathlib.Path(protoc.__file__).parent / "_proto"
    args = [f"-I{root / 'proto'}", f"-I{include}", f"--python_out={out}", f"--grpc_python_out={out}"]
    if protoc.main(["protoc", *args, "rewardmux/v1/rewardmux.proto"]) != 0:
        raise SystemExit("protoc failed")
    sys.path.insert(0, out)
    from rewardmux.v1 import rewardmux_pb2, rewardmux_pb2_grpc

    return rewardmux_pb2, rewardmux_pb2_grpc


v1, v1_grpc = compiled_stubs()

CONFIG = """signals = "fu-cartpole"
[env]
id = "CartPole-v1"
[agent]
kind = "dqn"
[strategy]
kind = "select"
[train]
budget = { steps = 100000000 }
"""


def median_ms(call, times: int) -> float:
    samples = []
    for _ in range(times):
        start = time.perf_counter()
        call()
        samples.append((time.perf_counter() - start) * 1000)
    return statistics.median(samples)


def latencies(binary: pathlib.Path) -> tuple[float, float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        config = pathlib.Path(tmp) / "config.toml"
        config.write_text(CONFIG)
        learner = subprocess.Popen(
            [binary, "learner", "--listen", "127.0.0.1:0", "--config", config, "--out", pathlib.Path(tmp) / "run"],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            address = learner.stdout.readline().strip().removeprefix("listening on ")
            with grpc.insecure_channel(address) as channel:
                stub = v1_grpc.LearnerStub(channel)
                stub.GetStatus(v1.StatusRequest(), timeout=10)
                register = median_ms(lambda: stub.Register(v1.RegisterRequest(name="probe", num_envs=1)), 50)
                status = median_ms(lambda: stub.GetStatus(v1.StatusRequest()), 50)
                r = stub.Register(v1.RegisterRequest(name="watcher", num_envs=1))
                metadata = [("x-rewardmux-worker-secret", r.worker_secret)] if r.worker_secret else []

                def first_weights():
                    stream = stub.WatchWeights(v1.WatchWeightsRequest(worker_id=r.worker_id), metadata=metadata)
                    next(stream)
                    stream.cancel()

                weights = median_ms(first_weights, 20)
            return register, status, weights
        finally:
            learner.terminate()
            learner.wait()


def ingest_rate(binary: pathlib.Path) -> float:
    out = subprocess.run([binary, "bench", "ingest", "--total", "500000", "--json"], capture_output=True, text=True)
    rows = json.loads(out.stdout)
    return next(row["steps_per_s"] for row in rows if row["name"].startswith("CartPole"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--binary", type=pathlib.Path, action="append", required=True)
    parser.add_argument("--steps", type=int, default=20000, help="Python worker steps per measurement")
    args = parser.parse_args()
    print(f"CPU: {cpu_model()} ({platform.machine()}), one run, binaries in the order given\n")
    print("| binary | Register (ms, median of 50) | GetStatus (ms) | WatchWeights to first weights (ms) | "
          "Rust batches into replay (transitions/s) | Python worker, 1 copy (steps/s) |")
    print("|---|---|---|---|---|---|")
    for binary in args.binary:
        register, status, weights = latencies(binary)
        python = worker_rate(binary.resolve(), 1, args.steps)
        print(f"| `{binary}` | {register:.2f} | {status:.2f} | {weights:.2f} | {ingest_rate(binary):,.0f} | {python:,.0f} |")


if __name__ == "__main__":
    main()
