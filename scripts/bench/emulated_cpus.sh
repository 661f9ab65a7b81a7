#!/usr/bin/env bash
# Which arithmetic repeats across CPU kinds, checked on one machine: the CartPole fixture
# (tests/fixtures/portable/cartpole-dqn) trained here and under QEMU's user-mode emulation of other x86-64
# CPUs (Debian's qemu-user: `apt-get install qemu-user`), in each arithmetic: portable (the default: the
# fixed-order product kernel), compatible (MKL's compatible branch), MKL's AVX2 branch (MKL_CBWR=AVX2,
# ATen and oneDNN still held to AVX2) and native.
# QEMU's TCG runs AVX2 and FMA but no AVX-512, and each model reports its vendor, so MKL takes the code
# path it takes on that CPU: EPYC-Rome is an AMD with AVX2, Haswell an Intel with AVX2. Prints one line
# per CPU and arithmetic: the first 12 hex digits of episodes.csv's and updates.jsonl's MD5, and whether
# they are the committed fixture's bytes. An emulated CartPole run takes about a minute.
#
#   scripts/bench/emulated_cpus.sh [target/release/rewardmux] [CPU models...]
#   FIXTURE=pendulum-ddpg ARITHMETICS=portable scripts/bench/emulated_cpus.sh   # another fixture, one mode
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bin="${1:-$root/target/release/rewardmux}"
shift || true
models=(host EPYC-Rome Haswell)
[ $# -eq 0 ] || models=("$@")
command -v qemu-x86_64 >/dev/null || { echo "no qemu-x86_64: apt-get install qemu-user" >&2; exit 1; }
fixture="$root/tests/fixtures/portable/${FIXTURE:-cartpole-dqn}"
read -r -a arithmetics <<<"${ARITHMETICS:-portable compatible mkl-avx2 native}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
digest() { md5sum <"$1" | cut -c1-12; }
echo "host: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); fixture trained by $(cat "$fixture/trained-by.json")"
for model in "${models[@]}"; do
  emulate=()
  [ "$model" = host ] || emulate=(qemu-x86_64 -cpu "$model")
  for arithmetic in "${arithmetics[@]}"; do
    case "$arithmetic" in
      portable) vars=(REWARDMUX_ARITHMETIC=portable) ;;
      compatible) vars=(REWARDMUX_ARITHMETIC=compatible) ;;
      mkl-avx2) vars=(REWARDMUX_ARITHMETIC=native MKL_CBWR=AVX2 ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2) ;;
      native) vars=(REWARDMUX_ARITHMETIC=native) ;;
    esac
    out="$work/$model-$arithmetic"
    env -u MKL_CBWR -u ATEN_CPU_CAPABILITY -u ONEDNN_MAX_CPU_ISA "${vars[@]}" "${emulate[@]}" "$bin" train \
      --config "$fixture/config.toml" --out "$out" >"$out.log" 2>&1 || { tail -5 "$out.log" >&2; exit 1; }
    same=no
    cmp -s "$out/episodes.csv" "$fixture/episodes.csv" && cmp -s "$out/updates.jsonl" "$fixture/updates.jsonl" && same=yes
    printf '%-10s %-10s episodes %s updates %s fixture %s\n' "$model" "$arithmetic" \
      "$(digest "$out/episodes.csv")" "$(digest "$out/updates.jsonl")" "$same"
  done
done
