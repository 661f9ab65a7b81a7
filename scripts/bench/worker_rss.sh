#!/usr/bin/env bash
# Resident memory of lean worker binaries while they stream CartPole to a fresh learner: for each
# binary given (default: target/release/rewardmux-worker), a learner on configs/default.toml (with an
# endless budget), the
# worker for SECONDS (8), then its VmRSS and the env steps and updates the learner counted.
#   scripts/bench/worker_rss.sh [--seconds N] [WORKER_BINARY...]
set -euo pipefail
seconds=8
if [[ "${1:-}" == --seconds ]]; then seconds=$2; shift 2; fi
binary=${REWARDMUX:-target/release/rewardmux}
workers=("$@")
[[ ${#workers[@]} -gt 0 ]] || workers=(target/release/rewardmux-worker)
for worker in "${workers[@]}"; do
  scratch=$(mktemp -d)
  # A budget no measurement reaches, so the worker is still streaming when it is read.
  sed 's/budget = { episodes = 300 }/budget = { steps = 100000000 }/' configs/default.toml >"$scratch/config.toml"
  "$binary" learner --listen 127.0.0.1:0 --config "$scratch/config.toml" --out "$scratch/run" >"$scratch/learner.out" 2>/dev/null &
  learner=$!
  for _ in $(seq 50); do [[ -s "$scratch/learner.out" ]] && break; sleep 0.1; done
  url=http://$(head -1 "$scratch/learner.out" | sed 's/listening on //')
  "$worker" --learner "$url" --name rss >/dev/null 2>&1 &
  pid=$!
  sleep "$seconds"
  rss=$(awk '/VmRSS/ {print $2}' "/proc/$pid/status")
  counts=$("$binary" status --json --learner "$url" | python3 -c \
    'import json, sys; s = json.load(sys.stdin); print(s["workers"][0]["env_steps"], "env steps,", s["updates"], "updates")')
  echo "$worker: $rss KiB resident after ${seconds} s; $(stat -c %s "$worker") bytes; $counts"
  kill "$pid" "$learner" 2>/dev/null || true
  wait 2>/dev/null || true
  rm -rf "$scratch"
done
