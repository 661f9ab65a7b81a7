//! [`ExperimentError`]: everything the runner, the supervision of its processes and the report refuse
//! or fail at.

use std::path::PathBuf;
use std::process::ExitStatus;

/// What can go wrong running or reporting an experiment.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A run's training, checkpoint or folder failed.
    #[error(transparent)]
    Learn(#[from] rewardmux_learn::LearnError),
    /// A learner's final checkpoint could not be read.
    #[error(transparent)]
    Learner(#[from] rewardmux_learner::LearnerError),
    /// An environment could not be made or set to a state.
    #[error(transparent)]
    Env(#[from] rewardmux_envs::EnvError),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A progress or summary file does not parse.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A run's config could not be written out.
    #[error(transparent)]
    Toml(#[from] toml::ser::Error),
    /// The report's text could not be formatted.
    #[error(transparent)]
    Format(#[from] std::fmt::Error),
    /// A progress bar's template is invalid.
    #[error(transparent)]
    Template(#[from] indicatif::style::TemplateError),
    /// A figure could not be drawn.
    #[error("{0}")]
    Draw(String),
    /// A file could not be read.
    #[error("reading {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A folder could not be made.
    #[error("creating {}", path.display())]
    Create {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// An experiment file or a run's config does not parse or check.
    #[error("in {}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// Why.
        source: rewardmux_actor::ConfigError,
    },
    /// A line of `invocations.jsonl` does not parse.
    #[error("invocations.jsonl")]
    Invocations(#[source] serde_json::Error),
    /// A comparison of the experiment file names an unknown metric.
    #[error("{0}")]
    Comparison(String),
    /// The output folder already holds another experiment.
    #[error(
        "{} holds a different experiment (its experiment.toml differs from {}); choose another --out",
        out.display(),
        config.display()
    )]
    DifferentExperiment {
        /// The output folder.
        out: PathBuf,
        /// The experiment file given.
        config: PathBuf,
    },
    /// The output folder holds a plain run.
    #[error("{} holds a run (config.toml, episodes.csv), not an experiment; choose another --out", .0.display())]
    HoldsARun(PathBuf),
    /// The folder given to the report is not an experiment's.
    #[error("{} is not an experiment folder (it has no experiment.toml): {hint}", dir.display())]
    NotAnExperiment {
        /// The folder.
        dir: PathBuf,
        /// What to give instead.
        hint: &'static str,
    },
    /// `--only` names a run past the plan's end.
    #[error("--only {index}: the plan has {runs} runs")]
    NotInPlan {
        /// The index asked for.
        index: usize,
        /// Runs in the plan.
        runs: usize,
    },
    /// A process of an external run could not be started.
    #[error("starting {what}")]
    Spawn {
        /// Which process.
        what: String,
        /// Why.
        source: std::io::Error,
    },
    /// The learner process ended before it said where it listens.
    #[error("the learner exited before it listened ({0})")]
    LearnerSilent(ExitStatus),
    /// The learner process's first line was not its address.
    #[error("the learner said {0:?} instead of its address")]
    LearnerSaid(String),
    /// An external environment's config says nothing of how to start its worker.
    #[error(
        "{0} is an external environment: say how to start its worker in the config, e.g. [env.external] \
         worker = [\"python\", \"-m\", \"rewardmux_worker\", \"--env\", \"{0}\", \"--signals\", \"my_signals.py\"], \
         or start rewardmux learner and the workers by hand (docs/operations.md)"
    )]
    NoWorkerCommand(String),
    /// Every worker process exited (the last lines of the first failed one's log).
    #[error("{0}")]
    WorkersGone(String),
    /// An external run's worker command could not play its evaluation (why, and its log's last lines).
    #[error("{0}")]
    ExternalEvaluation(String),
    /// A learner asked to stop did not exit within the grace period, and was killed.
    #[error("the learner did not stop within {seconds} s of being asked, and was killed (its run folder: {}): {why}", dir.display())]
    LearnerStuck {
        /// Why it was asked to stop.
        why: String,
        /// The grace period.
        seconds: u64,
        /// Its run folder.
        dir: PathBuf,
    },
    /// An external run's learner failed.
    #[error("the learner exited with {status} (its run folder: {})", dir.display())]
    LearnerFailed {
        /// How it exited.
        status: ExitStatus,
        /// The run folder.
        dir: PathBuf,
    },
    /// A local run's learner could not be reached.
    #[error(transparent)]
    Service(#[from] rewardmux_service::ServiceError),
    /// A local run's learner answered an RPC with an error.
    #[error(transparent)]
    Rpc(#[from] tonic::Status),
    /// A new local run failed before anything was trained; what it wrote is gone but its worker logs.
    #[error("nothing was trained: {} keeps only the worker logs", out.display())]
    Untrained {
        /// The run folder.
        out: PathBuf,
        /// Why the run failed.
        source: Box<ExperimentError>,
    },
    /// An external run's learner stopped short of its budget.
    #[error("the learner stopped before its budget (run it again to continue)")]
    BeforeBudget,
}

impl<E: std::error::Error + Send + Sync> From<plotters::drawing::DrawingAreaErrorKind<E>> for ExperimentError {
    fn from(error: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        Self::Draw(error.to_string())
    }
}

/// The error and every cause under it, as `anyhow`'s `{:#}` writes them: `outer: inner: …`.
pub(crate) fn chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(e) = cause {
        text = format!("{text}: {e}");
        cause = e.source();
    }
    text
}

/// The crate's results.
pub type Result<T, E = ExperimentError> = std::result::Result<T, E>;
