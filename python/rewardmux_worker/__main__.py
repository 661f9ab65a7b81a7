"""``python -m rewardmux_worker --learner URL --env ENV_ID [--num-envs K] [--signals FILE.py] [--token-file F]
[--listen ADDR] [--metrics-listen ADDR]``, or ``python -m rewardmux_worker check --env ENV_ID [--signals FILE.py]``
to step the environment offline first and print the config block it needs."""

from __future__ import annotations

import argparse
import logging
import sys

import gymnasium as gym

from .signals import load_signals
from .worker import EnvironmentFailed, Refused, _core, run_worker


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m rewardmux_worker", description=__doc__.split("``")[0] or None)
    parser.add_argument("--learner", default="http://127.0.0.1:50051", help="the learner's URL (http:// or https://)")
    parser.add_argument("--env", required=True, help="Gymnasium environment id, e.g. Acrobot-v1")
    parser.add_argument("--num-envs", type=int, help="environment copies stepped together (default: the run's)")
    parser.add_argument("--signals", help="Python file defining SIGNALS = {name: function of the observation}")
    parser.add_argument("--token-file", help="file holding the learner's bearer token (else $REWARDMUX_TOKEN)")
    parser.add_argument("--tls-ca", help="CA certificate (PEM) to trust for an https:// learner")
    parser.add_argument("--name", help="name shown in the learner's status")
    parser.add_argument("--listen", help="serve this worker's status and health over gRPC on HOST:PORT")
    parser.add_argument("--metrics-listen", help="serve Prometheus metrics over HTTP at /metrics on HOST:PORT")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["check"]:
        return check(argv[1:])
    args = parse(argv)
    _core.init_logging()
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        signals = load_signals(args.signals) if args.signals else []
    except (OSError, ValueError) as error:
        print(f"rewardmux_worker: {error}", file=sys.stderr)
        return 2
    try:
        run_worker(
            args.env, signals, args.learner, num_envs=args.num_envs, name=args.name, token_file=args.token_file,
            tls_ca=args.tls_ca, listen=args.listen, metrics_listen=args.metrics_listen,
        )
    except Refused as refused:
        print(f"rewardmux_worker: the learner refused this worker: {refused}", file=sys.stderr)
        return 1
    except EnvironmentFailed as failed:
        print(f"rewardmux_worker: the environment raised, so this worker stopped: {failed}", file=sys.stderr)
        return 1
    except ValueError as error:
        print(f"rewardmux_worker: {error}", file=sys.stderr)
        return 2
    return 0


def check(argv: list[str]) -> int:
    from .check import parse as parse_check
    from .check import report

    args = parse_check(argv)
    try:
        signals = load_signals(args.signals) if args.signals else []
        return report(args.env, args.signals, signals, args.steps, args.seed)
    except (OSError, ValueError, gym.error.Error) as error:
        print(f"rewardmux_worker check: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
