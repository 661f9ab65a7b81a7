//! `rewardmux`: the one binary, thin over the library crates.

/// `println!` for command output: when the reader has gone away (`rewardmux … | head`), the command ends
/// quietly with success instead of panicking on the closed pipe.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($arg)*) {
            crate::end_if_broken_pipe(&e);
            panic!("writing to stdout: {e}");
        }
    }};
}

mod config_cmd;
mod config_template;
mod ending;
mod env_cmd;
mod eval_cmd;
mod experiment_cmd;
mod learner_cmd;
mod service_cmd;
mod status_cmd;
mod tls_cmd;
mod train_cmd;

use std::process::ExitCode;

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::builder::PossibleValuesParser;
use clap::{Args, Parser, Subcommand};
use rewardmux_service::transport as learner;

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
    /// Start a learner and workers as separate processes on loopback and train to the budget.
    Run {
        /// Run config (TOML); default: the embedded configs/default.toml (CartPole, selection).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Worker processes.
        #[arg(long, default_value_t = 1)]
        workers: usize,
        /// Run folder (default: a new `runs/run-<unix seconds>`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Address of the learner it starts (a free loopback port unless given); printed at the start.
        #[arg(long, default_value = "127.0.0.1:0")]
        listen: SocketAddr,
        /// Continue the run in this folder (stopped by Ctrl-C, or to a larger budget with --set).
        #[arg(long, conflicts_with = "out")]
        resume: Option<PathBuf>,
        /// End with one JSON object (counts, peak, greedy evaluation, files) instead of the lines.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        overrides: config_cmd::Overrides,
    },
    /// Serve a learner: replay, training, weights push, status (gRPC).
    Learner(learner_cmd::LearnerFlags),
    /// Run a rollout worker for a learner (the lean `rewardmux-worker` binary takes the same flags).
    Worker(rewardmux_worker::WorkerArgs),
    /// Show a learner's status.
    Status {
        #[command(flatten)]
        target: TargetArgs,
        /// Keep printing, once a second.
        #[arg(long)]
        watch: bool,
        /// One JSON object per status.
        #[arg(long)]
        json: bool,
    },
    /// Ask a learner to write a checkpoint now (the operator token if it has one).
    Checkpoint(TargetArgs),
    /// Ask a learner to stop: a final checkpoint, then it exits (the operator token if it has one).
    Shutdown(TargetArgs),
    /// Train one config in this process (learner and actor together).
    Train {
        /// Run config (TOML); default: the embedded configs/default.toml (CartPole, selection), as for
        /// `run`.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run folder for metrics and checkpoints (default: a new `runs/train-<unix seconds>`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Continue the run in this folder from its newest checkpoint (written every minute and on
        /// Ctrl-C), with its own config.toml unless --config is given.
        #[arg(long, conflicts_with = "out")]
        resume: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// End with one JSON object (counts, peak, greedy evaluation, files) instead of the lines.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        overrides: config_cmd::Overrides,
    },
    /// Run configs: check one and print it as a run would use it, every default written out.
    Config {
        #[command(subcommand)]
        command: ConfigCommand,
    },
    /// Run an experiment grid (environment × strategy × seed), resuming what an earlier invocation left.
    Experiment {
        /// Experiment file (TOML); see configs/experiments/.
        #[arg(long)]
        config: PathBuf,
        /// Experiment folder (default: `runs/<file stem>`, so the same command resumes).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs trained at the same time (default: the file's `parallel`).
        #[arg(long)]
        parallel: Option<usize>,
        /// Print the plan (one line per run: its index and name) and stop.
        #[arg(long, conflicts_with = "only")]
        plan: bool,
        /// Run only the run of this index of the plan, and write no report (one pod of an Indexed Job).
        #[arg(long)]
        only: Option<usize>,
        /// With --only, for a run over an external environment: its learner listens here and waits for
        /// workers started apart (the pod's second container), instead of starting the config's worker.
        #[arg(long, requires = "only")]
        learner_listen: Option<SocketAddr>,
    },
    /// Play a run's greedy policy (its latest checkpoint, else its trained networks) and print the returns.
    Eval {
        /// The run folder (of train, run, learner or an experiment's run).
        dir: PathBuf,
        /// Episodes to play.
        #[arg(long, default_value_t = 10)]
        episodes: u64,
        /// One JSON object (each episode's return and length, their mean, the policy's file).
        #[arg(long)]
        json: bool,
        /// Play nothing: write the policy and the run's acting config into this folder for a worker you
        /// run yourself to play (`rewardmux_worker.evaluate`; what `rewardmux_worker.train` does).
        #[arg(long, value_name = "DIR")]
        hand_off: Option<PathBuf>,
    },
    /// Write an experiment folder's report and figures from its saved runs (no training).
    Report {
        /// The experiment folder.
        dir: PathBuf,
    },
    /// Make TLS certificates that every client accepts.
    Tls {
        #[command(subcommand)]
        command: TlsCommand,
    },
    /// Benchmarks (timings are noisy: compare rows of one run).
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
}

/// `rewardmux config`'s commands.
#[derive(Subcommand)]
enum ConfigCommand {
    /// Print a whole run config with every setting: defaults written out, settings unset by default
    /// commented, the other strategies' tables commented (a valid config: `config check` reads it).
    Defaults {
        /// The agent kind, one of the registered learners: a CartPole run for one of discrete actions, a
        /// Pendulum run otherwise.
        #[arg(long, default_value = "dqn", value_parser = PossibleValuesParser::new(rewardmux_learn::agent::NAMES.iter().copied()))]
        agent: String,
    },
    /// Parse, check and print a run config (default: the one `rewardmux run` uses without --config).
    Check {
        /// The run config (TOML).
        file: Option<PathBuf>,
        #[command(flatten)]
        overrides: config_cmd::Overrides,
    },
}

/// How a command reaches a learner.
#[derive(Args)]
struct TargetArgs {
    /// The learner's URL: http://HOST:PORT, https://HOST:PORT with --tls-ca (HOST:PORT alone is http://).
    #[arg(long, default_value = learner::DEFAULT_URL)]
    learner: String,
    /// File holding the bearer token (else $REWARDMUX_TOKEN).
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// PEM certificate authority of a TLS learner (use an https:// URL).
    #[arg(long)]
    tls_ca: Option<PathBuf>,
}

impl TargetArgs {
    fn target(&self) -> service_cmd::Target<'_> {
        service_cmd::Target {
            url: &self.learner,
            token_file: self.token_file.as_deref(),
            tls_ca: self.tls_ca.as_deref(),
        }
    }
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Transitions per second streamed into a real learner's replay over loopback.
    Ingest {
        /// Transitions to send.
        #[arg(long, default_value_t = 2_000_000)]
        total: usize,
        /// Transitions per batch.
        #[arg(long, default_value_t = 4096)]
        batch: usize,
        /// Print one JSON list instead of a Markdown table.
        #[arg(long)]
        json: bool,
    },
    /// Gradient updates per second per agent and strategy (batch 64, one libtorch thread), and the
    /// fraction of the rate this machine's matrix products allow.
    Updates {
        /// Seconds spent on each row.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Time only the rows whose name contains this (and their agent's `none` row, their baseline),
        /// e.g. "4-64-64-2 select" (to profile one row).
        #[arg(long)]
        only: Option<String>,
        /// Print one JSON list instead of a Markdown table.
        #[arg(long)]
        json: bool,
    },
    /// `updates` in native, portable and compatible arithmetic (REWARDMUX_ARITHMETIC), side by side:
    /// what runs that repeat on every x86-64 CPU cost.
    Arithmetic {
        /// Seconds spent on each row, in each of the six child processes.
        #[arg(long, default_value_t = 1.0)]
        seconds: f64,
        /// Print one JSON list instead of a Markdown table.
        #[arg(long)]
        json: bool,
    },
    /// Updates per second of the in-process trainer on the paper configs, beside the update alone.
    Train {
        /// Seconds spent on each row.
        #[arg(long, default_value_t = 5.0)]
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
enum TlsCommand {
    /// Write a CA (ca.pem, ca-key.pem) and a server certificate signed by it (server.pem, server-key.pem).
    Init {
        /// Folder to write into.
        dir: PathBuf,
        /// A name the learner is reached by (DNS name or IP address); repeat for several.
        #[arg(long = "name", default_values_t = ["localhost".to_owned(), "127.0.0.1".to_owned()])]
        names: Vec<String>,
        /// Days the certificates are valid from now.
        #[arg(long, default_value_t = 365)]
        days: u32,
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

/// Ends the process with success when `e` is a closed pipe: nobody reads the output any more.
fn end_if_broken_pipe(e: &std::io::Error) {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
}

fn main() -> ExitCode {
    // Before anything else runs: libtorch reads these switches once, at its first use.
    if let Err(e) = rewardmux_learn::arithmetic::fix_before_libtorch() {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let cli = Cli::parse();
    rewardmux_worker::init_logging();
    rewardmux_learn::threads::init_torch_threads(Default::default());
    let mut stdout = std::io::stdout().lock();
    let result = match cli.command {
        Command::Env { command: EnvCommand::List } => env_cmd::list(&mut stdout),
        Command::Env { command: EnvCommand::Trace { env, state, actions, signals } } => {
            env_cmd::trace(&env, &state, &actions, signals.as_deref(), &mut stdout)
        }
        Command::Run { config, workers, listen, resume: Some(dir), json, overrides, .. } => {
            config_cmd::resumed(&dir, config.as_deref(), &overrides)
                .and_then(|c| service_cmd::run(&c, workers, &dir, listen, true, json))
        }
        Command::Run { config, workers, out, listen, resume: None, json, overrides } => {
            let out = out.unwrap_or_else(|| rewardmux_learn::run_dir::fresh("run"));
            config_cmd::load(config.as_deref(), &overrides)
                .and_then(|c| service_cmd::run(&c, workers, &out, listen, false, json))
        }
        Command::Eval { dir, episodes, hand_off: Some(to), .. } => eval_cmd::hand_off(&dir, episodes, &to),
        Command::Eval { dir, episodes, json, hand_off: None } => eval_cmd::eval(&dir, episodes, json),
        Command::Config { command: ConfigCommand::Defaults { agent } } => {
            config_cmd::defaults(&agent).map(|text| print!("{text}"))
        }
        Command::Config { command: ConfigCommand::Check { file, overrides } } => {
            config_cmd::check(file.as_deref(), &overrides)
        }
        Command::Learner(flags) => learner_cmd::learner(flags),
        Command::Worker(args) => rewardmux_worker::run(args),
        Command::Status { target, watch, json } => status_cmd::status(&target.target(), watch, json),
        Command::Checkpoint(target) => service_cmd::checkpoint(&target.target()),
        Command::Shutdown(target) => service_cmd::shutdown(&target.target()),
        Command::Train { config, resume: Some(dir), quiet, json, overrides, .. } => {
            config_cmd::resumed(&dir, config.as_deref(), &overrides)
                .and_then(|c| train_cmd::train(c, &dir, true, quiet, json))
        }
        Command::Train { config, out, resume: None, quiet, json, overrides } => {
            let out = out.unwrap_or_else(|| rewardmux_learn::run_dir::fresh("train"));
            config_cmd::load(config.as_deref(), &overrides).and_then(|c| train_cmd::train(c, &out, false, quiet, json))
        }
        Command::Experiment { config, plan: true, .. } => experiment_cmd::plan(&config),
        Command::Experiment { config, out, parallel, only, learner_listen, .. } => {
            let out = out.unwrap_or_else(|| rewardmux_experiment::folder::default_out(&config));
            experiment_cmd::experiment(&config, &out, parallel, only, learner_listen)
        }
        Command::Tls { command: TlsCommand::Init { dir, names, days } } => tls_cmd::init(&dir, &names, days),
        Command::Report { dir } => experiment_cmd::report(&dir),
        Command::Bench { command: BenchCommand::Envs { seconds, json } } => {
            rewardmux_bench::envs(seconds, json, &mut stdout).map_err(anyhow::Error::from_boxed)
        }
        Command::Bench { command: BenchCommand::Ingest { total, batch, json } } => {
            rewardmux_bench::ingest(total, batch, json, &mut stdout).map_err(anyhow::Error::from_boxed)
        }
        Command::Bench { command: BenchCommand::Train { seconds, json } } => {
            rewardmux_bench::train(seconds, json, &mut stdout).map_err(anyhow::Error::from_boxed)
        }
        Command::Bench { command: BenchCommand::Arithmetic { seconds, json } } => {
            rewardmux_bench::arithmetic(seconds, json, &mut stdout).map_err(anyhow::Error::from_boxed)
        }
        Command::Bench { command: BenchCommand::Updates { seconds, only, json } } => {
            rewardmux_bench::updates(seconds, only.as_deref(), json, &mut stdout).map_err(anyhow::Error::from_boxed)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(io) = e.downcast_ref::<std::io::Error>() {
                end_if_broken_pipe(io);
            }
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
