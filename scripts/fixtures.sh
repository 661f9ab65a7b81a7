#!/usr/bin/env bash
# Retrains the portable-arithmetic fixtures (tests/fixtures/portable/*) with this checkout's binary and
# records what trained them. Run on a clean checkout of main: the commit is part of the record.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
[ -z "$(git status --porcelain -uno)" ] || { echo "fixtures: commit first (the record names the commit)" >&2; exit 1; }
cargo build -p rewardmux  # the profile the test retrains with
commit="$(git rev-parse --short=12 HEAD)"
cpu="$(sed -n 's/^model name[[:space:]]*: //p' /proc/cpuinfo | head -1)"
vector=AVX2; grep -qw avx512f /proc/cpuinfo && vector=AVX-512
for fixture in tests/fixtures/portable/*/; do
  out="$(mktemp -d)"
  env -u REWARDMUX_ARITHMETIC -u MKL_CBWR -u ATEN_CPU_CAPABILITY -u ONEDNN_MAX_CPU_ISA \
    ./target/debug/rewardmux train --config "$fixture/config.toml" --out "$out/run" >/dev/null
  cp "$out/run/episodes.csv" "$out/run/updates.jsonl" "$fixture"
  printf '{"commit": "%s", "cpu": "%s (%s)", "arithmetic": "portable"}\n' "$commit" "$cpu" "$vector" > "$fixture/trained-by.json"
  rm -rf "$out"
  echo "fixtures: $fixture trained by $commit on $cpu ($vector)"
done
