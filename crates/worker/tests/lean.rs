//! The lean worker binary: it loads no libtorch, and it takes every flag of `rewardmux worker`.

use std::process::Command;

use clap::Args;

fn lean_worker() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rewardmux-worker"))
}

#[test]
fn the_lean_worker_loads_mujoco_and_no_libtorch() {
    let out = Command::new("ldd").arg(env!("CARGO_BIN_EXE_rewardmux-worker")).output().unwrap();
    assert!(out.status.success());
    let ldd = String::from_utf8(out.stdout).unwrap();
    assert!(ldd.contains("libmujoco.so"), "Reacher needs MuJoCo: {ldd}");
    for torch in ["libtorch", "libc10", "libgomp", "libcudart"] {
        assert!(!ldd.contains(torch), "{torch} is linked: {ldd}");
    }
}

#[test]
fn the_lean_worker_takes_every_flag_of_rewardmux_worker() {
    let out = lean_worker().arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    let flags = rewardmux_worker::WorkerArgs::augment_args(clap::Command::new("worker"));
    let mut names: Vec<String> = flags.get_arguments().filter_map(|a| a.get_long()).map(|l| format!("--{l}")).collect();
    names.sort();
    assert_eq!(
        names,
        ["--learner", "--listen", "--metrics-listen", "--name", "--num-envs", "--tls-ca", "--token-file"]
    );
    for name in &names {
        assert!(help.contains(name.as_str()), "{name} missing from:\n{help}");
    }
    let refused = lean_worker().args(["--learner", "http://127.0.0.1:1", "--num-envs", "zero"]).output().unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("invalid value 'zero' for '--num-envs <NUM_ENVS>'"));
}
