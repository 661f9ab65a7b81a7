#!/usr/bin/env bash
# Assembles the root filesystem of the lean worker image (the `worker` target of deploy/docker/Dockerfile,
# which is `FROM scratch` plus this folder): the rewardmux-worker binary, stripped, and exactly the shared
# libraries it loads as ldd lists them — the C library and MuJoCo, no libtorch, no shell, nothing else.
# Libraries from .native/ go to /opt/rewardmux/lib (the image's LD_LIBRARY_PATH); the system ones keep
# their paths. Prints the folder's size in bytes.
# Usage: scripts/worker-image-root.sh BINARY DEST
set -euo pipefail
bin=$1
dest=$2
mkdir -p "$dest/usr/local/bin" "$dest/opt/rewardmux/lib"
strip -o "$dest/usr/local/bin/rewardmux-worker" "$bin"
# "name => /path (addr)" lines, and the loader's "/path (addr)" line; the vDSO has no file.
ldd "$bin" | awk '$2 == "=>" && $3 ~ /^\// { print $3 } $1 ~ /^\// { print $1 }' | while read -r lib; do
  case "$lib" in
    */.native/*) cp -L "$lib" "$dest/opt/rewardmux/lib/" ;;
    *) mkdir -p "$dest$(dirname "$lib")" && cp -L "$lib" "$dest$lib" ;;
  esac
done
du -sb "$dest" | cut -f1
