"""The worker's own status, as the Rust worker serves it: ``rewardmux.v1.Worker/GetStatus`` and
``grpc.health.v1.Health/Check`` over gRPC (the status behind the token, when there is one), and Prometheus
metrics (``rewardmux_worker_*``, OpenMetrics text) over HTTP at ``/metrics``. Both read the worker's
:class:`Counters` at request time."""

from __future__ import annotations

import hmac
import threading
from concurrent import futures
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import grpc

from .proto import rewardmux_pb2 as v1
from .proto import rewardmux_pb2_grpc as v1_grpc
from .worker import Counters, _is_loopback

METRICS_PATH = "/metrics"
OPENMETRICS = "application/openmetrics-text; version=1.0.0; charset=utf-8"
# grpc.health.v1.HealthCheckResponse{status: SERVING}, written out: the one message of the health
# protocol this server sends, so the worker needs no grpcio-health-checking package for it.
HEALTH_SERVING = b"\x08\x01"


def snapshot(counters: Counters) -> v1.WorkerStatus:
    return v1.WorkerStatus(
        worker_id=counters.worker_id, connected=counters.connected, env_steps=counters.env_steps,
        episodes=counters.episodes, weights_version=counters.weights_version,
        skipped_nonfinite=counters.skipped_nonfinite,
    )


class _Status(v1_grpc.WorkerServicer):
    def __init__(self, counters: Counters) -> None:
        self.counters = counters

    def GetStatus(self, request, context):
        return snapshot(self.counters)


class _RequireToken(grpc.ServerInterceptor):
    """Refuses every call without ``authorization: Bearer TOKEN`` (compared in constant time), but for
    health, which probes (Kubernetes') ask without one, as the Rust worker's server has it."""

    def __init__(self, token: str) -> None:
        self.expected = f"Bearer {token}".encode()

        def refuse(request, context):
            context.abort(grpc.StatusCode.UNAUTHENTICATED, "missing or wrong bearer token")

        self.refusal = grpc.unary_unary_rpc_method_handler(refuse)

    def intercept_service(self, continuation, handler_call_details):
        if handler_call_details.method.startswith("/grpc.health.v1.Health/"):
            return continuation(handler_call_details)
        sent = dict(handler_call_details.invocation_metadata or ()).get("authorization", "")
        if hmac.compare_digest(sent.encode(), self.expected):
            return continuation(handler_call_details)
        return self.refusal


def _health() -> grpc.GenericRpcHandler:
    def check(request: bytes, context) -> bytes:
        return HEALTH_SERVING

    method = grpc.unary_unary_rpc_method_handler(check, lambda b: b, lambda b: b)
    return grpc.method_handlers_generic_handler("grpc.health.v1.Health", {"Check": method})


def serve_status(address: str, counters: Counters, token: str | None) -> tuple[grpc.Server, str]:
    """Starts the gRPC status server on ``address`` (``HOST:PORT``, port 0 for a free one); returns it
    and the address it listens on."""
    interceptors = [_RequireToken(token)] if token else []
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=2), interceptors=interceptors)
    v1_grpc.add_WorkerServicer_to_server(_Status(counters), server)
    server.add_generic_rpc_handlers((_health(),))
    host = address.rsplit(":", 1)[0]
    port = server.add_insecure_port(address)
    if port == 0:
        raise OSError(f"cannot listen on {address}")
    server.start()
    return server, f"{host}:{port}"


def metrics_text(counters: Counters) -> str:
    """The Rust worker's metrics, by the same names."""
    families = [
        ("env_steps", "counter", "Environment steps taken by this worker", counters.env_steps),
        ("episodes", "counter", "Episodes finished by this worker", counters.episodes),
        ("skipped_nonfinite", "counter", "Transitions not sent because a shaping potential was not finite",
         counters.skipped_nonfinite),
        ("connected", "gauge", "1 while registered with the learner", int(counters.connected)),
        ("weights_version", "gauge", "Version of the policy weights the worker acts with", counters.weights_version),
    ]
    lines = []
    for name, kind, text, value in families:
        full = f"rewardmux_worker_{name}"
        sample = f"{full}_total" if kind == "counter" else full
        lines += [f"# HELP {full} {text}.", f"# TYPE {full} {kind}", f"{sample} {value}"]
    return "\n".join([*lines, "# EOF", ""])


def serve_metrics(address: str, counters: Counters, token: str | None = None) -> tuple[ThreadingHTTPServer, str]:
    """Serves ``GET /metrics`` on ``address`` from a daemon thread; returns the server and its URL. As
    the Rust worker: with ``token`` a scrape must carry it as a bearer token; without, only a loopback
    address is served (the metrics show the run to whoever reaches them)."""
    host, port = address.rsplit(":", 1)
    if token is None and not _is_loopback(host.strip("[]")):
        raise ValueError(
            f"refusing to serve /metrics on {address}: without a token it would show the run to anyone who reaches it: "
            "give the worker a token (--token-file) or --metrics-listen on 127.0.0.1"
        )

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            if self.path != METRICS_PATH:
                self.send_error(404)
                return
            presented = (self.headers.get("Authorization") or "").removeprefix("Bearer ")
            if token is not None and not hmac.compare_digest(presented.encode(), token.encode()):
                self.send_error(401)
                return
            body = metrics_text(counters).encode()
            self.send_response(200)
            self.send_header("Content-Type", OPENMETRICS)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args) -> None:  # scrapes are not news
            pass

    server = ThreadingHTTPServer((host, int(port)), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://{host}:{server.server_address[1]}{METRICS_PATH}"
