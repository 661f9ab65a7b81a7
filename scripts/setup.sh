#!/usr/bin/env bash
# Installs rewardmux's native dependencies into .native/ (ignored by git), from PyPI wheels only:
#   .native/libtorch/{include,lib}   libtorch 2.13.0, CPU part of the torch==2.13.0 wheel (what tch 0.26 expects)
#   .native/mujoco/libmujoco.so      MuJoCo 3.17.0 from the mujoco==3.17.0 wheel (what mujoco-rs =7.0.0 expects)
#   .native/k8s-validate/            kubernetes-validate 1.37.0 in a venv, for the deploy/k8s tests
#   .native/tensorboard/             tensorboard 2.22.0 in a venv, whose reader checks the event files
#   .native/worker-venv/             the Python worker's venv (numpy, gymnasium, pytest, ruff, mypy)
# libtorch and MuJoCo wheels are downloaded with `pip download` (no install) and only the needed members
# are unpacked; Python tools go into venvs in .native/. Outside the repository it installs only
# podman, runc and mmdebstrap with apt-get, and only when it runs as root (as CI does). Idempotent: a
# finished step leaves a stamp file and is skipped.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
native="$root/.native"
wheels="$native/wheels"
python="${PYTHON:-python3}"

# What setup cannot install itself, said before anything is downloaded.
need() { echo "setup: $1" >&2; exit 1; }
[ "$(uname -sm)" = "Linux x86_64" ] || need "the native libraries are Linux x86_64 wheels; this is $(uname -sm)"
command -v cargo >/dev/null || need "no cargo: install Rust 1.95 or later with rustup (https://rustup.rs)"
rust_version="$(rustc --version | cut -d' ' -f2)"
[ "$(printf '1.95.0\n%s\n' "$rust_version" | sort -V | head -1)" = "1.95.0" ] ||
  need "rustc $rust_version is older than 1.95: rustup update stable (Debian's rustc is too old)"
"$python" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info < (3, 11))' 2>/dev/null ||
  need "$python must be 3.11 or later with venv and pip (Debian: apt install python3-venv python3-pip)"

torch_version=2.13.0
mujoco_version=3.17.0
# The CUDA runtime pieces that libtorch_cpu.so needs at load time (the versions torch 2.13 pins).
cudart_spec='nvidia-cuda-runtime==13.0.96.*'
cupti_spec='nvidia-cuda-cupti==13.0.85.*'

# Wheel tags are fixed so the same files come down whatever Python runs pip; only C++ libraries are used.
pip_download() {
  "$python" -m pip download --quiet --no-deps --only-binary=:all: \
    --python-version 3.11 \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_25_x86_64 \
    --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d "$wheels" "$@"
}

# unpack WHEEL DEST MEMBER...: extract members (a trailing / takes a whole folder) flat under DEST,
# keeping paths relative to the member's parent folder.
unpack() {
  "$python" - "$@" <<'PY'
import sys, zipfile, pathlib, shutil
wheel, dest, members = sys.argv[1], pathlib.Path(sys.argv[2]), sys.argv[3:]
with zipfile.ZipFile(wheel) as z:
    for info in z.infolist():
        for m in members:
            if info.filename == m or (m.endswith("/") and info.filename.startswith(m)):
                rel = info.filename[len(m.rstrip("/").rsplit("/", 1)[0]) + 1:] if "/" in m.rstrip("/") else info.filename
                out = dest / rel
                if info.is_dir():
                    out.mkdir(parents=True, exist_ok=True)
                    continue
                out.parent.mkdir(parents=True, exist_ok=True)
                with z.open(info) as src, open(out, "wb") as dst:
                    shutil.copyfileobj(src, dst)
PY
}

mkdir -p "$wheels"

if [ ! -f "$native/libtorch/.done-$torch_version" ]; then
  echo "setup: libtorch $torch_version (≈540 MB download with the CUDA runtime pieces, ≈490 MB on disk)…"
  pip_download "torch==$torch_version" "$cudart_spec" "$cupti_spec"
  rm -rf "$native/libtorch" && mkdir -p "$native/libtorch/lib"
  torch_wheel=$(ls "$wheels"/torch-"$torch_version"-*.whl | head -n 1)
  unpack "$torch_wheel" "$native/libtorch" torch/include/
  unpack "$torch_wheel" "$native/libtorch/lib" \
    torch/lib/libtorch_cpu.so torch/lib/libc10.so torch/lib/libtorch.so torch/lib/libgomp.so.1
  unpack "$(ls "$wheels"/nvidia_cuda_runtime-*.whl | head -n 1)" "$native/libtorch/lib" nvidia/cu13/lib/libcudart.so.13
  unpack "$(ls "$wheels"/nvidia_cuda_cupti-*.whl | head -n 1)" "$native/libtorch/lib" nvidia/cu13/lib/libcupti.so.13
  echo "$torch_version" > "$native/libtorch/build-version"
  # The wheels are only needed to unpack; drop the big one to keep disk use at the unpacked size.
  rm -f "$wheels"/torch-*.whl "$wheels"/nvidia_*.whl
  touch "$native/libtorch/.done-$torch_version"
fi

if [ ! -f "$native/mujoco/.done-$mujoco_version" ]; then
  echo "setup: MuJoCo $mujoco_version (≈26 MB download)…"
  pip_download "mujoco==$mujoco_version"
  rm -rf "$native/mujoco" && mkdir -p "$native/mujoco"
  unpack "$(ls "$wheels"/mujoco-"$mujoco_version"-*.whl | head -n 1)" "$native/mujoco" "mujoco/libmujoco.so.$mujoco_version"
  # mujoco-rs links `-lmujoco`, so the linker needs the unversioned name.
  ln -sf "libmujoco.so.$mujoco_version" "$native/mujoco/libmujoco.so"
  rm -f "$wheels"/mujoco-*.whl
  touch "$native/mujoco/.done-$mujoco_version"
fi

# A test tool in a venv of its own: tool_venv FOLDER PACKAGE VERSION SIZES (pip installs PACKAGE==VERSION).
tool_venv() {
  local folder="$native/$1" package="$2" version="$3" sizes="$4"
  [ -f "$folder/.done-$version" ] && return
  echo "setup: $package $version ($sizes, a virtual environment)…"
  rm -rf "$folder"
  "$python" -m venv "$folder"
  "$folder/bin/pip" install --quiet "$package==$version"
  touch "$folder/.done-$version"
}

# kubernetes-validate (with the Kubernetes JSON schemas it ships) checks deploy/k8s offline in the tests.
tool_venv k8s-validate kubernetes-validate 1.37.0 "≈25 MB download, ≈145 MB on disk"
# TensorBoard's own reader (EventAccumulator) reads the run folders' event files back in the tests.
tool_venv tensorboard tensorboard 2.22.0 "≈44 MB download, ≈180 MB on disk"

# The Python worker package (python/) for the tests and for runs with external environments: its
# dependencies (numpy, gymnasium), pytest for its own tests (python/tests), ruff and mypy for its lint
# and type check (all run by tests/python_worker.rs). The package is python/ itself (a .pth file: a
# change needs no reinstall), and its acting core, rewardmux_worker._core, is the extension that
# `cargo build -p rewardmux-pyworker --example _core` builds into target/debug/examples (below): the
# link points there. `pip install ./python` builds a wheel of both
# with maturin instead.
worker_venv_version="4:numpy==2.4.6:gymnasium==1.4.0:pytest==8.4.2:ruff==0.14.0:mypy==1.18.2"
worker_venv_stamp="$native/worker-venv/.done-$(echo "$worker_venv_version" | cksum | cut -d' ' -f1)"
if [ ! -f "$worker_venv_stamp" ]; then
  echo "setup: Python worker venv (numpy, gymnasium, pytest, ruff, mypy; ≈44 MB download, ≈210 MB on disk)…"
  rm -rf "$native/worker-venv"
  "$python" -m venv "$native/worker-venv"
  IFS=: read -r _ numpy gymnasium pytest ruff mypy <<< "$worker_venv_version"
  "$native/worker-venv/bin/pip" install --quiet "$numpy" "$gymnasium" "$pytest" "$ruff" "$mypy"
  site="$("$native/worker-venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
  echo "$root/python" > "$site/rewardmux-worker.pth"
  touch "$worker_venv_stamp"
fi
ln -sfn ../../target/debug/examples/lib_core.so "$root/python/rewardmux_worker/_core.so"
# Built here, not only by the test suite: a user who runs the main job and then their own environment
# (python -m rewardmux_worker) needs it, and a fresh build of it alone takes a couple of minutes once
# (a no-op after that; the test command reuses it).
if [ ! -e "$root/target/debug/examples/lib_core.so" ]; then
  echo "setup: the Python worker's acting core (cargo build -p rewardmux-pyworker --example _core, once)…"
fi
(cd "$root" && cargo build --quiet -p rewardmux-pyworker --example _core)

# The deploy test builds the images and plays the Kubernetes manifests with podman
# (tests/deploy_podman.rs): podman, runc and mmdebstrap from Debian's packages, installed here when
# setup runs as root with apt-get (as CI does); otherwise it says what the test will miss.
if ! command -v podman >/dev/null || ! command -v runc >/dev/null || ! command -v mmdebstrap >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: podman, runc, mmdebstrap (Debian packages, for the deploy test)…"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q podman runc mmdebstrap >/dev/null 2>&1 ||
      { apt-get update -q >/dev/null && apt-get install -y -q podman runc mmdebstrap >/dev/null; }
  else
    echo "setup: podman, runc and mmdebstrap are missing; tests/deploy_podman.rs needs them" \
      "(as root: apt-get install podman runc mmdebstrap)" >&2
  fi
fi
