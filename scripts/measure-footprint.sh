#!/usr/bin/env bash
# Peak resident memory and CPU use of a learner and one worker on a run config, for sizing the
# Kubernetes requests and limits (deploy/k8s). Usage: scripts/measure-footprint.sh [CONFIG] [SECONDS]
set -euo pipefail
config=${1:-configs/default.toml}
seconds=${2:-30}
bin=target/release/rewardmux
dir=$(mktemp -d)
trap 'kill $learner $worker 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$dir"' EXIT
touch "$dir/learner.out"
"$bin" learner --config "$config" --listen 127.0.0.1:0 --run-dir "$dir/run" > "$dir/learner.out" &
learner=$!
until grep -q "listening on" "$dir/learner.out"; do sleep 0.1; done
url="http://$(sed -n 's/^listening on //p' "$dir/learner.out")"
"$bin" worker --learner "$url" > /dev/null 2>&1 &
worker=$!
sleep "$seconds"
ticks=$(getconf CLK_TCK)
for name in learner worker; do
  pid=${!name}
  rss_kib=$(awk '/VmHWM/ {print $2}' /proc/$pid/status)
  cpu_ticks=$(awk '{print $14 + $15}' /proc/$pid/stat)
  echo "$name: peak RSS $((rss_kib / 1024)) MiB, CPU $(awk -v t=$cpu_ticks -v h=$ticks -v s=$seconds 'BEGIN {printf "%.2f", t / h / s}') cores over ${seconds} s"
done
"$bin" status --learner "$url"
