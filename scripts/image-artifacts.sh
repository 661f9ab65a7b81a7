#!/usr/bin/env bash
# Assembles what the images copy, from release builds: OUT/rewardmux (the binary), OUT/lib/ (every
# library it loads from .native/ as ldd resolves them: libtorch, MuJoCo, their CUDA-runtime stubs) and
# OUT/worker-root/ (the lean worker image's root, scripts/worker-image-root.sh). The Dockerfile's build
# stage runs it, and so does scripts/images.sh on a machine that built the binaries itself.
# Usage: scripts/image-artifacts.sh REWARDMUX_BINARY WORKER_BINARY OUT
set -euo pipefail
bin=$1
worker=$2
out=$3
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
mkdir -p "$out/lib"
# Stripped: the images need no symbols, and a debug build's would be most of the image.
strip -o "$out/rewardmux" "$bin"
# The binary's rpath names .native/, which no image has: the libraries go to /opt/rewardmux/lib, where
# the image's LD_LIBRARY_PATH finds them.
ldd "$bin" | awk '$2 == "=>" && $3 ~ /\/\.native\// { print $3 }' | while read -r lib; do
  cp -L "$lib" "$out/lib/"
done
"$here/worker-image-root.sh" "$worker" "$out/worker-root" >/dev/null
