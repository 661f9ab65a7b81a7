#!/usr/bin/env bash
# Regenerates crates/envs/tests/golden/*.json from Gymnasium 1.4.0 and MuJoCo 3.17.0, installed in a
# private virtual environment under .native/ (never needed to run the tests).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
venv="$root/.native/pyenv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install --quiet gymnasium==1.4.0 mujoco==3.17.0 numpy imageio packaging
"$venv/bin/python" "$root/scripts/golden/make_golden.py" "$root/crates/envs/tests/golden"
