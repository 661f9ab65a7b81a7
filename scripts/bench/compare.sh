#!/usr/bin/env bash
# Builds rewardmux (release) and runs scripts/bench/compare.py against Gymnasium, EnvPool and PyTorch,
# installed in a private virtual environment under .native/ (tools for this script only).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
venv="$root/.native/pyenv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install --quiet gymnasium==1.4.0 mujoco==3.17.0 numpy imageio packaging torch==2.13.0 envpool stable-baselines3
"$root/scripts/setup.sh"
cargo build --release --manifest-path "$root/Cargo.toml" -p rewardmux
"$venv/bin/python" "$root/scripts/bench/compare.py" "$root/target/release/rewardmux" "${1:-3}"
