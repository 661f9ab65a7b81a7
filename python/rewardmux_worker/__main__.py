"""``python -m rewardmux_worker --learner URL --env ENV_ID [--num-envs K] [--signals FILE.py] [--token-file F]
[--listen ADDR] [--metrics-listen ADDR]``"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys

from .signals import load_signals
from .status import serve_metrics, serve_status
from .worker import Counters, EnvironmentFailed, Refused, WorkerOptions, run_worker


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m rewardmux_worker", description=__doc__.split("``")[0] or None)
    parser.add_argument("--learner", default="http://127.0.0.1:50051", help="the learner's URL (http:// or https://)")
    parser.add_argument("--env", required=True, help="Gymnasium environment id, e.g. Acrobot-v1")
    parser.add_argument("--num-envs", type=int, help="environment copies stepped together (default: the run's)")
    parser.add_argument("--signals", help="Python file defining SIGNALS = {name: function of the observation}")
    parser.add_argument("--token-file", help="file holding the learner's bearer token (else $REWARDMUX_TOKEN)")
    parser.add_argument("--tls-ca", help="CA certificate (PEM) to trust for an https:// learner")
    parser.add_argument("--name", help="name shown in the learner's status")
    parser.add_argument("--batch-transitions", type=int, default=256, help="transitions per batch")
    parser.add_argument("--listen", help="serve this worker's status and health over gRPC on HOST:PORT")
    parser.add_argument("--metrics-listen", help="serve Prometheus metrics over HTTP at /metrics on HOST:PORT")
    return parser.parse_args(argv)


def load_token(token_file: str | None) -> str | None:
    """As every rewardmux client (``load_token`` in ``crates/service/src/auth.rs``): the file with its
    trailing newline dropped and nothing else (an empty one is an error), else $REWARDMUX_TOKEN, never
    the command line, which other users of the machine can read."""
    if token_file:
        with open(token_file) as file:
            token = file.read().rstrip("\r\n")
        if not token:
            raise ValueError(f"token file {token_file} is empty")
        return token
    return os.environ.get("REWARDMUX_TOKEN") or None


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        signals = load_signals(args.signals) if args.signals else []
        token = load_token(args.token_file)
    except (OSError, ValueError) as error:
        print(f"rewardmux_worker: {error}", file=sys.stderr)
        return 2
    options = WorkerOptions(
        learner=args.learner, env=args.env, signals=signals, num_envs=args.num_envs, token=token,
        tls_ca=args.tls_ca, batch_transitions=args.batch_transitions,
    )
    if args.name:
        options.name = args.name
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: options.stop.set())
    counters, servers = Counters(), []  # the servers stay referenced: a collected grpc.Server stops
    try:
        # The first lines of stdout name the addresses, as the Rust worker's do.
        if args.listen:
            status_server, address = serve_status(args.listen, counters, token)
            servers.append(status_server)
            print(f"worker status on {address}", flush=True)
        if args.metrics_listen:
            metrics_server, url = serve_metrics(args.metrics_listen, counters, token)
            servers.append(metrics_server)
            print(f"metrics on {url}", flush=True)
    except (OSError, RuntimeError, ValueError) as error:
        print(f"rewardmux_worker: {error}", file=sys.stderr)
        return 2
    try:
        run_worker(options, counters)
    except Refused as refused:
        print(f"rewardmux_worker: the learner refused this worker: {refused}", file=sys.stderr)
        return 1
    except EnvironmentFailed as failed:
        print(f"rewardmux_worker: the environment raised, so this worker stopped: {failed}", file=sys.stderr)
        return 1
    steps, episodes, sessions = counters.env_steps, counters.episodes, counters.sessions
    logging.info("stopped: %d steps, %d episodes, %d sessions", steps, episodes, sessions)
    return 0


if __name__ == "__main__":
    sys.exit(main())
