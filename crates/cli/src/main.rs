//! `rewardmux`: the one binary, thin over the library crates.

mod bench_cmd;
mod env_cmd;
mod train_cmd;

use std::process::ExitCode;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Reinforcement learning with dynamically selected reward-shaping signals.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect the environments.
    Env {
        #[command(subcommand)]
        command: EnvCommand,
    },
    /// Train one config in this process (learner and actor together).
    Train {
        /// Run config (TOML); see configs/.
        #[arg(long)]
        config: PathBuf,
        /// Run folder for metrics and checkpoints.
        #[arg(long, default_value = "runs/train")]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Benchmarks (timings are noisy: compare rows of one run).
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Gradient updates per second per agent and strategy (batch 64, one libtorch thread).
    Updates {
        /// Seconds spent on each row.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Print one JSON list instead of a Markdown table.
        #[arg(long)]
        json: bool,
    },
    /// Single-core environment steps per second, and raw MuJoCo stepping of the Reacher model.
    Envs {
        /// Seconds spent on each row.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Print one JSON list instead of a Markdown table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum EnvCommand {
    /// List environment ids with their spaces, state layout, features, and the signal presets.
    List,
    /// Set an environment to an exact state, apply actions and print one JSON object per step.
    Trace {
        /// Gymnasium id, e.g. CartPole-v1.
        #[arg(long)]
        env: String,
        /// Simulator state as a JSON list (see `env list` for each id's layout).
        #[arg(long)]
        state: String,
        /// Actions as a JSON list: integers for Discrete, lists of floats for Box.
        #[arg(long)]
        actions: String,
        /// A signal preset name, or a TOML file with `[[signals]]` name/expr tables.
        #[arg(long)]
        signals: Option<String>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rewardmux_learn::threads::init_torch_threads(Default::default());
    let mut stdout = std::io::stdout().lock();
    let result = match cli.command {
        Command::Env { command: EnvCommand::List } => env_cmd::list(&mut stdout),
        Command::Env { command: EnvCommand::Trace { env, state, actions, signals } } => {
            env_cmd::trace(&env, &state, &actions, signals.as_deref(), &mut stdout)
        }
        Command::Train { config, out, quiet } => {
            train_cmd::load_config(&config).and_then(|c| train_cmd::train(c, &out, quiet))
        }
        Command::Bench { command: BenchCommand::Envs { seconds, json } } => bench_cmd::envs(seconds, json, &mut stdout),
        Command::Bench { command: BenchCommand::Updates { seconds, json } } => {
            bench_cmd::updates(seconds, json, &mut stdout)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
