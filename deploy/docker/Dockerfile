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
#   environments; the sidecar of deploy/k8s/experiment/external-job.yaml), with python/examples.
#     docker build -f deploy/docker/Dockerfile --target python-worker -t rewardmux-python-worker:0.1.0 .
# The build stage needs crates.io and PyPI; the runtime image needs nothing from outside.

FROM rust:1.95-bookworm AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-pip \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN scripts/setup.sh \
 && cargo build --release --locked -p rewardmux -p rewardmux-worker \
 && scripts/worker-image-root.sh target/release/rewardmux-worker /out/worker-root
# The binary's rpath names /src/.native, which the runtime image does not have: the libraries it
# needs (see `ldd target/release/rewardmux`) move to /opt/rewardmux/lib and LD_LIBRARY_PATH finds them.
RUN mkdir -p /out/lib \
 && cp target/release/rewardmux /out/ \
 && cp -L .native/libtorch/lib/libtorch_cpu.so .native/libtorch/lib/libc10.so .native/libtorch/lib/libtorch.so \
          .native/libtorch/lib/libgomp.so.1 .native/libtorch/lib/libcudart.so.13 .native/libtorch/lib/libcupti.so.13 \
          .native/mujoco/libmujoco.so.3.17.0 /out/lib/

FROM scratch AS worker
COPY --from=build /out/worker-root/ /
ENV LD_LIBRARY_PATH=/opt/rewardmux/lib
USER 10001:10001
# Worker status and health, Prometheus metrics.
EXPOSE 50052 9464
ENTRYPOINT ["/usr/local/bin/rewardmux-worker"]
CMD ["--help"]

FROM python:3.11-slim-bookworm AS python-worker
# Signal files are given relative to the repository root (`python/examples/…`), as in the configs'
# `[env.external] worker`; the package's own dependencies only (grpcio, protobuf, numpy, gymnasium).
WORKDIR /opt/rewardmux
COPY python/ /opt/rewardmux/python/
RUN pip install --no-cache-dir /opt/rewardmux/python \
 && useradd --uid 10001 --user-group --no-create-home rewardmux
ENV PYTHONDONTWRITEBYTECODE=1
USER 10001:10001
# Worker status and health, Prometheus metrics.
EXPOSE 50052 9464
ENTRYPOINT ["python", "-m", "rewardmux_worker"]
CMD ["--help"]

FROM debian:bookworm-slim AS runtime
# fonts-dejavu-core: the text of `rewardmux report`'s figures.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates fonts-dejavu-core \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --uid 10001 --user-group --no-create-home --home-dir /var/lib/rewardmux rewardmux \
 && mkdir -p /var/lib/rewardmux \
 && chown rewardmux:rewardmux /var/lib/rewardmux
COPY --from=build /out/lib/ /opt/rewardmux/lib/
COPY --from=build /out/rewardmux /usr/local/bin/rewardmux
COPY configs/ /etc/rewardmux/configs/
ENV LD_LIBRARY_PATH=/opt/rewardmux/lib
USER 10001:10001
WORKDIR /var/lib/rewardmux
# gRPC (learner), worker status, Prometheus metrics.
EXPOSE 50051 50052 9464
ENTRYPOINT ["rewardmux"]
CMD ["--help"]
