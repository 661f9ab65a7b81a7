"""A rollout worker for the Rust learner: register with the environment it brings, act with the pushed
weights, stream columnar batches under the learner's flow control, reconnect with backoff, stop when
the learner says the run is finished. The same protocol and choices as ``crates/service/src/worker.rs``.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import queue
import socket
import threading
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import grpc

from .environment import EnvironmentLoop, Signal, environment_shape, make_vector_env
from .policy import Actor
from .proto import rewardmux_pb2 as v1
from .proto import rewardmux_pb2_grpc as v1_grpc

log = logging.getLogger("rewardmux_worker")

#: Batches sent and not yet acknowledged: the learner acks a batch once its rate limiter admitted it.
BATCHES_IN_FLIGHT = 2
#: The metadata key carrying the registration secret on the worker's streams (as in crates/service/src/auth.rs).
WORKER_SECRET_HEADER = "x-rewardmux-worker-secret"
#: The metadata key naming the worker of a transition stream, checked before any batch is read.
WORKER_ID_HEADER = "x-rewardmux-worker-id"
#: The learner's message limit (``MAX_MESSAGE_BYTES`` in ``crates/service/src/transport.rs``).
MAX_MESSAGE_BYTES = 16 << 20
#: Codes a retry cannot fix, as the Rust worker reads them: at registration a wrong token or an
#: environment the run cannot use or a name it refuses (INVALID_ARGUMENT); on a stream a batch the
#: learner found invalid, which is retried once with a fresh session before the worker gives up. On a
#: stream FAILED_PRECONDITION means the learner restarted and forgot this worker: register again.
FATAL_AT_REGISTRATION = {
    grpc.StatusCode.UNAUTHENTICATED,
    grpc.StatusCode.FAILED_PRECONDITION,
    grpc.StatusCode.INVALID_ARGUMENT,
}
FATAL_ON_STREAM = {grpc.StatusCode.INVALID_ARGUMENT}
#: HTTP/2 pings on an idle connection, as the Rust client sends them (``KEEPALIVE_*`` in
#: ``crates/service/src/transport.rs``): a learner whose machine died is seen within 40 s.
KEEPALIVE = [
    ("grpc.keepalive_time_ms", 30_000),
    ("grpc.keepalive_timeout_ms", 10_000),
    ("grpc.keepalive_permit_without_calls", 1),
    ("grpc.http2.max_pings_without_data", 0),
]


class Refused(RuntimeError):
    """The learner refused this worker for a reason that retrying cannot fix."""


class StreamRefused(Refused):
    """The learner refused a batch of this worker: retried once with a fresh session, then fatal."""


class EnvironmentFailed(RuntimeError):
    """The environment or a signal raised; the worker gave its registration back and stopped."""


@dataclass
class WorkerOptions:
    """What a worker needs; ``env`` is a Gymnasium id or a factory of one environment."""

    learner: str
    env: str | Callable
    signals: list[Signal]
    env_id: str | None = None
    num_envs: int | None = None
    token: str | None = None
    tls_ca: str | None = None
    name: str = field(default_factory=lambda: f"python-{socket.gethostname()}-{os.getpid()}")
    batch_transitions: int = 256
    backoff: tuple[float, float] = (0.1, 5.0)
    stop: threading.Event = field(default_factory=threading.Event)

    @property
    def label(self) -> str:
        return self.env_id or (self.env if isinstance(self.env, str) else getattr(self.env, "__name__", "custom"))


@dataclass
class Counters:
    """What this worker did, over all its sessions."""

    env_steps: int = 0
    episodes: int = 0
    sessions: int = 0
    skipped_nonfinite: int = 0
    weights_version: int = 0
    worker_id: int = 0
    connected: bool = False
    #: The registration's secret: a reconnect presents it with ``worker_id`` and keeps the slot.
    secret: str = field(default="", repr=False)


def run_worker(options: WorkerOptions, counters: Counters | None = None) -> Counters:
    """Runs sessions until the learner finishes the run or ``options.stop`` is set; raises
    :class:`Refused` when the learner refuses the worker for good. ``counters`` (new ones unless
    given) are kept current as it goes: a status server may read them meanwhile."""
    counters = Counters() if counters is None else counters
    backoff = options.backoff[0]
    refused_before = False
    while not options.stop.is_set():
        try:
            outcome, joined = _session(options, counters)
        except StreamRefused as refused:
            # One bad batch may be a passing thing (a value at the edge of the bound); two in a row are not.
            if refused_before:
                raise
            refused_before, outcome, joined = True, str(refused), False
            log.error("the learner refused a batch of this worker (%s): retrying once with a fresh session; "
                      "a second refusal in a row stops it", refused)
        if outcome == "finished":
            log.info("the learner finished the run after %d steps here", counters.env_steps)
            break
        if joined:
            backoff, refused_before = options.backoff[0], False
        if options.stop.is_set():
            break
        # A worker that never registered has lost nothing: it is still waiting for its learner.
        what = "learner connection lost" if counters.sessions else "no learner yet"
        log.warning("%s (%s); retrying in %.1f s", what, outcome, backoff)
        options.stop.wait(backoff)
        backoff = min(2 * backoff, options.backoff[1])
    return counters


def _channel(url: str, tls_ca: str | None, token: str | None = None) -> grpc.Channel:
    """A channel to ``url``: TLS for https:// (verified against ``tls_ca``), as the Rust client decides.
    A CA with an http:// URL is refused rather than silently ignored; a token sent in plaintext to a
    host that is not this machine is warned about."""
    parsed = urlparse(url if "://" in url else f"http://{url}")
    target = parsed.netloc or parsed.path
    limits = [
        ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
        ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
        *KEEPALIVE,
    ]
    if tls_ca and parsed.scheme != "https":
        raise Refused(f"--tls-ca is given but {url} is not https://: write https://HOST:PORT to connect with TLS")
    if token and parsed.scheme != "https" and not _is_loopback(parsed.hostname or ""):
        log.warning("the token goes to %s in plaintext: serve TLS and connect with https:// and --tls-ca", url)
    if parsed.scheme == "https":
        root = Path(tls_ca).read_bytes() if tls_ca else None
        return grpc.secure_channel(target, grpc.ssl_channel_credentials(root_certificates=root), options=limits)
    return grpc.insecure_channel(target, options=limits)


def _is_loopback(host: str) -> bool:
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _fatal_or(error: grpc.RpcError, fatal: set = FATAL_ON_STREAM, refusal: type[Refused] = StreamRefused) -> str:
    """Why ``error`` ended the call; raises ``refusal`` instead when its code is one of ``fatal``."""
    why = f"{error.code().name}: {error.details()}"
    if error.code() in fatal:
        raise refusal(why)
    return why


def _session(options: WorkerOptions, counters: Counters) -> tuple[str, bool]:
    """One registration and everything after it; returns how it ended and whether it registered."""
    metadata = [("authorization", f"Bearer {options.token}")] if options.token else []
    probe = make_vector_env(options.env, 1, None)
    shape = environment_shape(options.label, probe, options.signals)
    probe.close()
    with _channel(options.learner, options.tls_ca, options.token) as channel:
        stub = v1_grpc.LearnerStub(channel)
        request = v1.RegisterRequest(
            name=options.name, num_envs=options.num_envs or 0, environment=shape, worker_id=counters.worker_id
        )
        held = [(WORKER_SECRET_HEADER, counters.secret)] if counters.secret else []
        try:
            registration = stub.Register(request, metadata=[*metadata, *held], timeout=10)
        except grpc.RpcError as error:
            why = _fatal_or(error, FATAL_AT_REGISTRATION, Refused)
            if error.code() == grpc.StatusCode.UNAVAILABLE:
                why = (f"no learner answers at {options.learner}: {why}; start one (`rewardmux learner --config FILE`)"
                       " or give this worker its address with --learner URL")
            return why, False
        counters.sessions += 1
        counters.worker_id, counters.connected = registration.worker_id, True
        counters.secret = registration.worker_secret
        try:
            return _act(options, counters, stub, metadata, registration), True
        finally:
            counters.connected = False


class _Weights:
    """The newest pushed policy, followed on a thread until the stream ends."""

    def __init__(self, stream):
        self.stream, self.latest, self.lock = stream, next(stream), threading.Lock()
        self.ended = threading.Event()
        self.thread = threading.Thread(target=self._follow, daemon=True)
        self.thread.start()

    def _follow(self) -> None:
        try:
            for weights in self.stream:
                with self.lock:
                    self.latest = weights
                if weights.finished:
                    break
        except grpc.RpcError:
            pass
        self.ended.set()

    def newest(self):
        with self.lock:
            return self.latest


class _Outbox:
    """The transition stream: batches go out only with a credit, and each ack returns one."""

    def __init__(self, stub, metadata, in_flight: int = BATCHES_IN_FLIGHT):
        self.queue: queue.Queue = queue.Queue()
        self.credits = threading.Semaphore(in_flight)
        #: The policy version the last ack named (in lockstep: the one to act the next batch with).
        self.acked_version = 0
        self.over = threading.Event()
        self.outcome = "stopped"
        self.refused: Refused | None = None
        self.acks = stub.StreamTransitions(self._requests(), metadata=metadata)
        self.thread = threading.Thread(target=self._read_acks, daemon=True)
        self.thread.start()

    def _requests(self):
        while (batch := self.queue.get()) is not None:
            yield batch

    def _read_acks(self) -> None:
        try:
            for ack in self.acks:
                self.acked_version = ack.weights_version
                self.credits.release()
            self.outcome = "transition stream closed"
        except grpc.RpcError as error:
            try:
                self.outcome = _fatal_or(error)
            except Refused as refused:
                self.refused, self.outcome = refused, str(refused)
        self.over.set()

    def send(self, batch, stop: threading.Event) -> bool:
        """Waits for a credit and queues ``batch``; false when the stream or the worker is over."""
        while not self.credits.acquire(timeout=0.05):
            if self.over.is_set() or stop.is_set():
                return False
        self.queue.put(batch)
        return True

    def await_policy(self, weights: _Weights, stop: threading.Event) -> bool:
        """Lockstep: waits for the last batch's ack, then for the policy it names; false when over."""
        while not self.credits.acquire(timeout=0.05):
            if self.over.is_set() or stop.is_set():
                return False
        self.credits.release()
        while weights.newest().version < self.acked_version and not weights.newest().finished:
            if weights.ended.wait(0.0002) or stop.is_set():
                return False
        return True

    def close(self) -> None:
        self.queue.put(None)
        self.acks.cancel()


def _act(options: WorkerOptions, counters: Counters, stub, metadata, registration) -> str:
    """Builds the environments and actor from the run config, then steps until the session ends."""
    config = tomllib.loads(registration.run_config_toml)
    copies = options.num_envs or config.get("train", {}).get("num_envs", 1)
    envs = make_vector_env(options.env, copies, config["env"].get("max_episode_steps"))
    actor = Actor(config["agent"], registration.obs_dim, envs.single_action_space, copies)
    # The registration's secret proves on each stream that this worker is the one that registered.
    metadata = [
        *metadata,
        (WORKER_SECRET_HEADER, registration.worker_secret),
        (WORKER_ID_HEADER, str(registration.worker_id)),
    ]
    try:
        request = v1.WatchWeightsRequest(worker_id=registration.worker_id)
        weights = _Weights(stub.WatchWeights(request, metadata=metadata))
    except (grpc.RpcError, StopIteration) as error:
        envs.close()
        return _fatal_or(error) if isinstance(error, grpc.RpcError) else "weights stream closed"
    if weights.latest.finished:
        envs.close()
        return "finished"
    version = weights.latest.version
    actor.policy.load(weights.latest.params)
    loop = EnvironmentLoop(envs, options.signals, actor, registration.seed, registration.max_abs_value or float("inf"))
    # Lockstep: one batch in flight, each acted with the policy trained on the one before.
    lockstep = bool(config.get("train", {}).get("lockstep", False))
    outbox = _Outbox(stub, metadata, 1 if lockstep else BATCHES_IN_FLIGHT)
    # As the Rust worker: as asked, but one more step of every copy never takes a batch past the limit.
    limit = max(1, min(options.batch_transitions, registration.max_batch_transitions - (copies - 1)))
    columns = loop.columns(limit)
    try:
        while not (outbox.over.is_set() or weights.ended.is_set() or options.stop.is_set()):
            newest = weights.newest()
            if newest.version != version and not newest.finished:
                actor.policy.load(newest.params)
                version = newest.version
            before = len(columns.episodes)
            counters.env_steps += loop.step(columns, version)
            counters.episodes += len(columns.episodes) - before
            counters.weights_version = version
            if columns.length >= limit:
                skipped = columns.skipped
                batch = columns.take(registration.worker_id)
                counters.skipped_nonfinite += columns.skipped - skipped
                if not outbox.send(batch, options.stop):
                    break
                if lockstep and not outbox.await_policy(weights, options.stop):
                    break
    except Exception as error:  # the environment or a user's signal function raised
        outbox.close()
        weights.stream.cancel()
        envs.close()
        _deregister(stub, metadata, registration.worker_id)
        raise EnvironmentFailed(f"{type(error).__name__}: {error}") from error
    # The learner may close the transition stream just before the final weights message says
    # `finished`: give it a moment, so the worker stops instead of reconnecting.
    weights.ended.wait(2.0)
    outbox.close()
    weights.stream.cancel()
    envs.close()
    if weights.newest().finished:
        return "finished"
    if options.stop.is_set():
        _deregister(stub, metadata, registration.worker_id)
    if outbox.refused is not None:
        raise outbox.refused
    return outbox.outcome if outbox.over.is_set() else "weights stream closed"


def _deregister(stub, metadata, worker_id: int) -> None:
    """A worker that stops gives its slot back, so the learner need not wait out the idle time."""
    try:
        stub.Deregister(v1.DeregisterRequest(worker_id=worker_id), metadata=metadata, timeout=1)
        log.info("deregistered worker %d", worker_id)
    except grpc.RpcError as error:
        log.warning("deregistering worker %d: %s", worker_id, error.details())
