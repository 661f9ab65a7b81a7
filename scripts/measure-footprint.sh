#!/usr/bin/env bash
# Peak resident memory and CPU use of a learner and two workers on a run config, side by side: the
# `rewardmux worker` subcommand and the lean `rewardmux-worker` binary (no libtorch), for sizing the
# Kubernetes requests and limits (deploy/k8s); then the learner's status (ingest and update rates).
# Usage: scripts/measure-footprint.sh [CONFIG] [SECONDS]
# With REPLAY_RATIO=0.002 the rate limiter lets the worker run 500x ahead of training, so the ingest
# rate shows what one worker can produce (the config's [train] table, with its budget, must come last).
set -euo pipefail
config=${1:-configs/default.toml}
seconds=${2:-30}
bin=target/release/rewardmux
dir=$(mktemp -d)
trap 'kill $learner $worker $lean_worker 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$dir"' EXIT
touch "$dir/learner.out"
if [ -n "${REPLAY_RATIO:-}" ]; then
  # An endless budget: at that ratio the config's own budget would end within seconds.
  sed -E 's/^budget = .*/budget = { steps = 1000000000000 }/' "$config" > "$dir/config.toml"
  echo "replay_ratio = $REPLAY_RATIO" >> "$dir/config.toml"
  config="$dir/config.toml"
fi
"$bin" learner --config "$config" --listen 127.0.0.1:0 --out "$dir/run" > "$dir/learner.out" &
learner=$!
until grep -q "listening on" "$dir/learner.out"; do kill -0 $learner || exit 1; sleep 0.1; done
url="http://$(sed -n 's/^listening on //p' "$dir/learner.out")"
"$bin" worker --learner "$url" --name worker > /dev/null 2>&1 &
worker=$!
target/release/rewardmux-worker --learner "$url" --name lean_worker > /dev/null 2>&1 &
lean_worker=$!
sleep "$seconds"
ticks=$(getconf CLK_TCK)
for name in learner worker lean_worker; do
  pid=${!name}
  rss_kib=$(awk '/VmHWM/ {print $2}' /proc/$pid/status)
  cpu_ticks=$(awk '{print $14 + $15}' /proc/$pid/stat)
  echo "$name: peak RSS $((rss_kib / 1024)) MiB, CPU $(awk -v t=$cpu_ticks -v h=$ticks -v s=$seconds 'BEGIN {printf "%.2f", t / h / s}') cores over ${seconds} s"
done
"$bin" status --learner "$url"
