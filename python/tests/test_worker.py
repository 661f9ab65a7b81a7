"""The worker's connection rules, without a learner and without any traffic: TLS, the token's sources,
which hosts count as this machine (a token to any other over http:// is warned about)."""

from __future__ import annotations

import pytest

from rewardmux_worker.__main__ import load_token
from rewardmux_worker.worker import Refused, _channel, _is_loopback


def test_a_ca_with_a_plaintext_url_is_refused_not_ignored(tmp_path) -> None:
    ca = tmp_path / "ca.pem"
    ca.write_text("not read")
    with pytest.raises(Refused, match=r"is not https://: write https://HOST:PORT"):
        _channel("http://127.0.0.1:9", str(ca))


@pytest.mark.parametrize(
    ("host", "loopback"),
    [("localhost", True), ("127.0.0.1", True), ("127.8.9.10", True), ("::1", True), ("10.0.0.1", False),
     ("example.org", False)],
)
def test_loopback_hosts(host: str, loopback: bool) -> None:
    assert _is_loopback(host) is loopback


def test_the_token_comes_from_the_file_else_the_environment(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("REWARDMUX_TOKEN", "from-env")
    assert load_token(None) == "from-env"
    file = tmp_path / "token"
    file.write_text("from-file\n")
    assert load_token(str(file)) == "from-file"
    monkeypatch.delenv("REWARDMUX_TOKEN")
    assert load_token(None) is None
    # As the Rust clients read it: only the trailing line break goes, and an empty file is an error.
    file.write_text("  spaced token\r\n")
    assert load_token(str(file)) == "  spaced token"
    file.write_text("\n")
    with pytest.raises(ValueError, match="is empty"):
        load_token(str(file))


def test_a_worker_with_no_learner_says_what_to_do(caplog) -> None:
    import threading

    from rewardmux_worker.worker import WorkerOptions, run_worker

    options = WorkerOptions(learner="http://127.0.0.1:9", env="CartPole-v1", signals=[])
    threading.Timer(0.5, options.stop.set).start()
    run_worker(options)
    assert "no learner answers at http://127.0.0.1:9" in caplog.text
    assert "no learner yet" in caplog.text and "connection lost" not in caplog.text
    assert "start one (`rewardmux learner --config FILE`)" in caplog.text
