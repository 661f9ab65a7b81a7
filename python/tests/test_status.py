"""The worker's own status server and metrics, over real sockets: what they report is the worker's
counters at request time, the token guards the status, and health answers SERVING to probes that have none."""

from __future__ import annotations

import urllib.request

import grpc
import pytest

from rewardmux_worker.proto import rewardmux_pb2 as v1
from rewardmux_worker.proto import rewardmux_pb2_grpc as v1_grpc
from rewardmux_worker.status import OPENMETRICS, serve_metrics, serve_status
from rewardmux_worker.worker import Counters


def test_status_reports_the_counters_as_they_are_now_behind_the_token() -> None:
    counters = Counters(env_steps=12, episodes=3, worker_id=7, connected=True, weights_version=5)
    server, address = serve_status("127.0.0.1:0", counters, "secret")
    try:
        with grpc.insecure_channel(address) as channel:
            stub = v1_grpc.WorkerStub(channel)
            with pytest.raises(grpc.RpcError) as refused:
                stub.GetStatus(v1.StatusRequest(), timeout=5)
            assert refused.value.code() == grpc.StatusCode.UNAUTHENTICATED
            bearer = [("authorization", "Bearer secret")]
            status = stub.GetStatus(v1.StatusRequest(), metadata=bearer, timeout=5)
            assert (status.worker_id, status.connected, status.env_steps, status.episodes) == (7, True, 12, 3)
            counters.env_steps, counters.connected, counters.skipped_nonfinite = 40, False, 2
            status = stub.GetStatus(v1.StatusRequest(), metadata=bearer, timeout=5)
            assert (status.env_steps, status.connected, status.skipped_nonfinite) == (40, False, 2)
            check = channel.unary_unary("/grpc.health.v1.Health/Check")
            assert check(b"", timeout=5) == b"\x08\x01", "HealthCheckResponse{SERVING}, asked without the token"
    finally:
        server.stop(None)


def test_metrics_are_openmetrics_text_with_the_rust_workers_names() -> None:
    counters = Counters(env_steps=9, episodes=2, connected=True, weights_version=4)
    server, url = serve_metrics("127.0.0.1:0", counters)
    try:
        with urllib.request.urlopen(url, timeout=5) as response:
            assert response.headers["Content-Type"] == OPENMETRICS
            text = response.read().decode()
        samples = dict(line.split(" ") for line in text.splitlines() if line and not line.startswith("#"))
        assert samples == {
            "rewardmux_worker_env_steps_total": "9",
            "rewardmux_worker_episodes_total": "2",
            "rewardmux_worker_skipped_nonfinite_total": "0",
            "rewardmux_worker_connected": "1",
            "rewardmux_worker_weights_version": "4",
        }
        assert text.endswith("# EOF\n")
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(url.replace("/metrics", "/other"), timeout=5)
    finally:
        server.shutdown()


def test_metrics_need_the_token_when_there_is_one_and_others_cannot_reach_them_without() -> None:
    with pytest.raises(ValueError, match="without a token"):
        serve_metrics("0.0.0.0:0", Counters())
    server, url = serve_metrics("127.0.0.1:0", Counters(env_steps=3), token="t0k")
    try:
        with pytest.raises(urllib.error.HTTPError, match="401"):
            urllib.request.urlopen(url, timeout=5)
        wrong = urllib.request.Request(url, headers={"Authorization": "Bearer other"})
        with pytest.raises(urllib.error.HTTPError, match="401"):
            urllib.request.urlopen(wrong, timeout=5)
        right = urllib.request.Request(url, headers={"Authorization": "Bearer t0k"})
        with urllib.request.urlopen(right, timeout=5) as response:
            assert "rewardmux_worker_env_steps_total 3" in response.read().decode()
    finally:
        server.shutdown()
