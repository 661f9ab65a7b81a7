//! Shared build script of every crate that links libtorch or MuJoCo.
//!
//! Crates outside [`TORCH_PACKAGES`] link MuJoCo only (through `rewardmux-envs`): the lean worker is
//! built from them, so it neither needs nor loads libtorch.
//!
//! torch-sys and mujoco-rs only add link *search* paths, and `cargo:rustc-link-arg` does not pass to
//! dependents, so each linking crate embeds the rpath itself: binaries, tests and benches then run
//! without `LD_LIBRARY_PATH`. The paths come from `.cargo/config.toml` (filled by `scripts/setup.sh`).
//!
//! The command-line package also gets `REWARDMUX_COMMIT`, the commit it was built from (`-dirty` with
//! uncommitted changes to tracked files, `unknown` outside a git checkout), which experiments record
//! beside the CPU that trained them.

use std::path::Path;

/// The packages whose dependencies include tch.
const TORCH_PACKAGES: [&str; 5] =
    ["rewardmux-learn", "rewardmux-learner", "rewardmux-experiment", "rewardmux-bench", "rewardmux"];

fn main() {
    let package = std::env::var("CARGO_PKG_NAME").unwrap_or_default();
    if package == "rewardmux" {
        stamp_commit();
    }
    let libraries = [
        ("LIBTORCH", "lib/libtorch_cpu.so", "libtorch 2.13.0"),
        ("MUJOCO_DYNAMIC_LINK_DIR", "libmujoco.so", "MuJoCo 3.17.0"),
    ];
    let needed =
        libraries.into_iter().filter(|(var, _, _)| *var != "LIBTORCH" || TORCH_PACKAGES.contains(&package.as_str()));
    for (var, marker, what) in needed {
        println!("cargo:rerun-if-env-changed={var}");
        let dir = std::env::var(var).unwrap_or_default();
        if !Path::new(&dir).join(marker).exists() {
            panic!("{what} not found in {var}={dir:?}: run `scripts/setup.sh` once to install it");
        }
        let lib_dir = if var == "LIBTORCH" { format!("{dir}/lib") } else { dir };
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib_dir}");
    }
}

/// Emits `REWARDMUX_COMMIT` and reruns when the checkout's HEAD, index or any crate's sources change.
fn stamp_commit() {
    let root = Path::new(&std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default()).join("../..");
    for watched in [".git/HEAD", ".git/index", "crates", "build"] {
        println!("cargo:rerun-if-changed={}", root.join(watched).display());
    }
    // `--no-optional-locks`: git status would otherwise refresh the index, which would rerun this script.
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .arg("-C")
            .arg(&root)
            .args(["--no-optional-locks"])
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    let commit = match (git(&["rev-parse", "--short=12", "HEAD"]), git(&["status", "--porcelain", "-uno"])) {
        (Some(commit), Some(changes)) if changes.is_empty() => commit,
        (Some(commit), Some(_)) => format!("{commit}-dirty"),
        _ => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=REWARDMUX_COMMIT={commit}");
}
