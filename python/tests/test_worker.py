"""The worker process as a user starts it, without a learner: what it says while it waits for one, and
the settings it refuses at once instead of retrying (the Rust worker's own rules, through the module)."""

from __future__ import annotations

import inspect
import os
import signal
import subprocess
import sys
import time

import pytest

from rewardmux_worker import run_worker
from rewardmux_worker.__main__ import parse
from rewardmux_worker.worker import _core


def test_a_worker_with_no_learner_says_what_to_do_and_stops_on_sigterm() -> None:
    worker = subprocess.Popen(
        [sys.executable, "-m", "rewardmux_worker", "--learner", "http://127.0.0.1:9", "--env", "CartPole-v1"],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "NO_COLOR": "1"},
    )
    time.sleep(1.5)
    worker.send_signal(signal.SIGTERM)
    _, stderr = worker.communicate(timeout=20)
    assert worker.returncode == 0, stderr
    assert "no learner yet" in stderr and "connection lost" not in stderr, stderr
    assert "no learner answers at http://127.0.0.1:9" in stderr, stderr
    assert "start one (`rewardmux learner --config FILE`)" in stderr, stderr
    assert "\x1b[" not in stderr, "no colours into a pipe"


def test_an_empty_token_file_is_refused_by_name(tmp_path) -> None:
    token = tmp_path / "token"
    token.write_text("\n")
    with pytest.raises(ValueError, match=r"token.*is empty|empty.*token"):
        run_worker("CartPole-v1", [], "http://127.0.0.1:9", token_file=token)


def test_a_listen_address_that_is_not_one_is_refused() -> None:
    with pytest.raises(ValueError, match=r"--listen nowhere: .*want HOST:PORT"):
        run_worker("CartPole-v1", [], "http://127.0.0.1:9", listen="nowhere")


def test_a_ca_with_a_plaintext_url_is_refused_not_retried(tmp_path) -> None:
    ca = tmp_path / "ca.pem"
    ca.write_text("not read")
    with pytest.raises(ValueError, match=r"is not https://: write https://HOST:PORT"):
        run_worker("CartPole-v1", [], "http://127.0.0.1:9", tls_ca=ca)


def test_the_command_line_takes_the_rust_workers_own_flags() -> None:
    args, flags = parse(["--env", "CartPole-v1", "--num-envs", "3", "--listen", "127.0.0.1:0", "--name", "w"])
    assert args.env == "CartPole-v1" and args.signals is None
    assert flags == {
        "learner": _core.DEFAULT_URL,
        "num_envs": 3,
        "listen": "127.0.0.1:0",
        "metrics_listen": None,
        "token_file": None,
        "tls_ca": None,
        "name": "w",
    }
    # Every flag is a keyword of the library call, which the command line runs.
    assert set(flags) < set(inspect.signature(run_worker).parameters)
    with pytest.raises(ValueError, match="unexpected argument '--num-env'"):
        parse(["--env", "CartPole-v1", "--num-env", "3"])
    with pytest.raises(ValueError, match="invalid value 'three' for '--num-envs"):
        parse(["--env", "CartPole-v1", "--num-envs", "three"])
