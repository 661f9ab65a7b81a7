//! `rewardmux-worker`: the rollout worker alone, without libtorch (the same flags as `rewardmux worker`).

use std::process::ExitCode;

use clap::Parser;
use rewardmux_worker::WorkerArgs;

/// A rewardmux rollout worker: steps environments and streams transitions to a learner.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(flatten)]
    args: WorkerArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rewardmux_worker::init_logging();
    match rewardmux_worker::run(cli.args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
