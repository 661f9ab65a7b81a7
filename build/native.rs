//! Shared build script of every crate that links libtorch or MuJoCo.
//!
//! Crates outside [`TORCH_PACKAGES`] link MuJoCo only (through `rewardmux-envs`): the lean worker is
//! built from them, so it neither needs nor loads libtorch.
//!
//! torch-sys and mujoco-rs only add link *search* paths, and `cargo:rustc-link-arg` does not pass to
//! dependents, so each linking crate embeds the rpath itself: binaries, tests and benches then run
//! without `LD_LIBRARY_PATH`. The paths come from `.cargo/config.toml` (filled by `scripts/setup.sh`).

use std::path::Path;

/// The packages whose dependencies include tch.
const TORCH_PACKAGES: [&str; 3] = ["rewardmux-learn", "rewardmux-learner", "rewardmux"];

fn main() {
    let package = std::env::var("CARGO_PKG_NAME").unwrap_or_default();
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
