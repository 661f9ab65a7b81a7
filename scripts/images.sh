#!/usr/bin/env bash
# Builds the two images of deploy/docker/Dockerfile with podman on this machine, no container registry
# needed: the lean worker image (`worker`) and the full runtime image (`runtime`), from the release
# builds here (the `prebuilt` stage, tagged, as ARTIFACTS) and, for the runtime, a Debian 12 base made from Debian's packages
# with mmdebstrap (kept as localhost/rewardmux-base:bookworm). Prints each image's size.
# Usage: scripts/images.sh [TAG]      (default 0.1.0; REWARDMUX_BIN and REWARDMUX_WORKER_BIN name the
#                                      binaries, else target/release's, built first)
# Needs podman, runc and mmdebstrap (Debian: apt-get install podman runc mmdebstrap), run as root. In a
# sandbox that refuses podman's defaults, point CONTAINERS_CONF at a file with
# `[containers] default_ulimits = []` and `[engine] runtime = "runc"` (tests/deploy_podman.rs does).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
tag=${1:-0.1.0}
for tool in podman mmdebstrap; do
  command -v "$tool" >/dev/null || { echo "images: no $tool (apt-get install podman runc mmdebstrap)" >&2; exit 1; }
done
if [ -z "${REWARDMUX_BIN:-}" ]; then
  cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p rewardmux -p rewardmux-worker
fi
bin=${REWARDMUX_BIN:-$root/target/release/rewardmux}
worker=${REWARDMUX_WORKER_BIN:-$root/target/release/rewardmux-worker}
context=$(mktemp -d)
# The artifacts stage is built once, tagged, and removed on exit: left to each target's build, it stayed
# behind as an untagged ~500 MB image per run (a cache no later build hits, the binaries being new),
# and ten runs filled this machine's disk.
artifacts=localhost/rewardmux-artifacts:$tag
trap 'rm -rf "$context"; podman rmi --force "$artifacts" >/dev/null 2>&1 || true' EXIT
"$root/scripts/image-artifacts.sh" "$bin" "$worker" "$context/out"
cp -r "$root/configs" "$context/configs"
base=localhost/rewardmux-base:bookworm
if ! podman image exists "$base"; then
  echo "images: making the Debian base (mmdebstrap, minbase)…" >&2
  mmdebstrap --quiet --variant=minbase --include=ca-certificates,fonts-dejavu-core bookworm "$context/base.tar"
  podman import --quiet "$context/base.tar" "$base" >/dev/null
  rm "$context/base.tar"
fi
podman build --quiet --target prebuilt -f "$root/deploy/docker/Dockerfile" -t "$artifacts" "$context" >/dev/null
for target in worker runtime; do
  name=$([ "$target" = worker ] && echo rewardmux-worker || echo rewardmux)
  podman build --quiet --build-arg ARTIFACTS="$artifacts" --build-arg BASE="$base" --target "$target" \
    -f "$root/deploy/docker/Dockerfile" -t "$name:$tag" "$context" >/dev/null
  echo "$name:$tag $(podman image inspect --format '{{.Size}}' "$name:$tag") bytes"
done
