# syntax=docker/dockerfile:1
# Two images from one build:
# - rewardmux (the default target): the rewardmux binary with the native libraries it loads (libtorch 2.13
#   CPU, MuJoCo 3.17), fetched by scripts/setup.sh from PyPI wheels, on a slim runtime image, non-root;
#   the learner, experiments and every other command.
#     docker build -f deploy/docker/Dockerfile -t rewardmux:0.1.0 .
# - rewardmux-worker (target `worker`): the lean rollout worker alone, FROM scratch with exactly the
#   libraries it loads (no libtorch, no shell); see scripts/worker-image-root.sh.
#     docker build -f deploy/docker/Dockerfile --target worker -t rewardmux-worker:0.1.0 .
# - rewardmux-python-worker (target `python-worker`): the Python worker package (Gymnasium
#   environments; the sidecar of deploy/k8s/experiment/external-job.yaml), with python/examples: a
#   wheel maturin builds in the build stage (its acting core is Rust, crates/pyworker), which loads
#   the MuJoCo library beside it.
#     docker build -f deploy/docker/Dockerfile --target python-worker -t rewardmux-python-worker:0.1.0 .
# The build stage needs crates.io and PyPI; the runtime image needs nothing from outside. Where no
# registry is reachable, scripts/images.sh builds the same images with podman from a release build on
# the host (its `prebuilt` stage, tagged and passed as ARTIFACTS: the build stage is skipped) and a Debian base made from Debian's
# packages (BASE).
ARG ARTIFACTS=build
ARG BASE=debian:bookworm-slim

FROM rust:1.95-bookworm AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-pip \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN scripts/setup.sh \
 && cargo build --release --locked -p rewardmux -p rewardmux-worker \
 && scripts/image-artifacts.sh target/release/rewardmux target/release/rewardmux-worker /out \
 && python3 -m pip install --break-system-packages --no-cache-dir "maturin>=1.9.4,<2" \
 && (cd python && maturin build --release --locked --auditwheel skip --out /out/wheels)

# The same /out, assembled on the host by scripts/image-artifacts.sh (scripts/images.sh).
FROM scratch AS prebuilt
COPY out/ /out/

FROM ${ARTIFACTS} AS artifacts

FROM scratch AS worker
COPY --from=artifacts /out/worker-root/ /
ENV LD_LIBRARY_PATH=/opt/rewardmux/lib
USER 10001:10001
# Worker status and health, Prometheus metrics.
EXPOSE 50052 9464
ENTRYPOINT ["/usr/local/bin/rewardmux-worker"]
CMD ["--help"]

FROM python:3.11-slim-bookworm AS python-worker
# Signal files are given relative to the repository root (`python/examples/…`), as in the configs'
# `[env.external] worker`; the package's own dependencies only (numpy, gymnasium).
WORKDIR /opt/rewardmux
COPY python/ /opt/rewardmux/python/
COPY --from=build /out/wheels/ /tmp/wheels/
COPY --from=build /out/lib/libmujoco.so.3.17.0 /opt/rewardmux/lib/
ENV LD_LIBRARY_PATH=/opt/rewardmux/lib
RUN pip install --no-cache-dir /tmp/wheels/*.whl \
 && rm -rf /tmp/wheels \
 && useradd --uid 10001 --user-group --no-create-home rewardmux
ENV PYTHONDONTWRITEBYTECODE=1
USER 10001:10001
# Worker status and health, Prometheus metrics.
EXPOSE 50052 9464
ENTRYPOINT ["python", "-m", "rewardmux_worker"]
CMD ["--help"]

FROM ${BASE} AS runtime
# fonts-dejavu-core: the text of `rewardmux report`'s figures (a base made by scripts/images.sh has both
# packages already, and needs no network here).
RUN (dpkg -s ca-certificates fonts-dejavu-core >/dev/null 2>&1 || (apt-get update \
      && apt-get install -y --no-install-recommends ca-certificates fonts-dejavu-core \
      && rm -rf /var/lib/apt/lists/*)) \
 && useradd --uid 10001 --user-group --no-create-home --home-dir /var/lib/rewardmux rewardmux \
 && mkdir -p /var/lib/rewardmux \
 && chown rewardmux:rewardmux /var/lib/rewardmux
COPY --from=artifacts /out/lib/ /opt/rewardmux/lib/
COPY --from=artifacts /out/rewardmux /usr/local/bin/rewardmux
COPY configs/ /etc/rewardmux/configs/
ENV LD_LIBRARY_PATH=/opt/rewardmux/lib
USER 10001:10001
WORKDIR /var/lib/rewardmux
# gRPC (learner), worker status, Prometheus metrics.
EXPOSE 50051 50052 9464
ENTRYPOINT ["rewardmux"]
CMD ["--help"]
