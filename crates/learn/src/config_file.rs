//! A run config as every command reads it: the file (or the embedded default), then `--set KEY=VALUE`
//! and `--seed` over it, then the checks of acting and of the strategy, the strategy written out in
//! full. An error points into the file when the file is at fault and names the override when that is.

use std::path::{Path, PathBuf};

use rewardmux_actor::RunConfig;
use rewardmux_actor::config::located::{at_setting, at_unknown_field, did_you_mean};
use rewardmux_actor::config::{ConfigError, layers};

use crate::run_dir::CONFIG_FILE;

/// The config `rewardmux run`, `train` and `config check` use when none is given.
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/default.toml");

/// Changes to a run config from the command line.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// The run's seed (`train.seed`).
    pub seed: Option<u64>,
    /// `KEY=VALUE` settings by dotted name, applied in order ([`layers::set`]).
    pub set: Vec<String>,
}

/// Why a run config could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file could not be read.
    #[error("reading {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What reading it gave.
        #[source]
        source: std::io::Error,
    },
    /// The file itself is wrong (the error points into it).
    #[error("in {origin}")]
    Invalid {
        /// The file, or "the default config".
        origin: String,
        /// What is wrong.
        #[source]
        source: ConfigError,
    },
    /// The config is wrong only with the overrides.
    #[error("in {origin} with {overrides}: {message}")]
    WithOverrides {
        /// The file, or "the default config".
        origin: String,
        /// The overrides as they were written (`--set K=V …`).
        overrides: String,
        /// What is wrong, without a snippet of the re-serialised text.
        message: String,
    },
    /// An experiment file was given where a run config was wanted.
    #[error(
        "{path} is an experiment file, not a run config: `rewardmux experiment --config {path} --plan` checks it \
         and lists its runs",
        path = .0.display()
    )]
    Experiment(PathBuf),
    /// The folder to resume holds no run.
    #[error("{} holds no run to resume (no {CONFIG_FILE})", .0.display())]
    NoRun(PathBuf),
    /// A resumed run was given a config that differs from its own but for the budget.
    #[error(
        "{} was trained with another config ({} differ; only train.budget may change on --resume): \
         resume with the run folder's own config.toml",
        dir.display(), fields.join(", ")
    )]
    ChangedOnResume {
        /// The run folder.
        dir: PathBuf,
        /// The settings that differ.
        fields: Vec<String>,
    },
}

/// The run config at `path` (the embedded default without one) with `overrides` applied, checked, its
/// strategy written out in full, an external environment's worker folder anchored to the file's.
pub fn load(path: Option<&Path>, overrides: &Overrides) -> Result<RunConfig, ConfigFileError> {
    let mut config = load_unanchored(path, overrides)?;
    if let Some(path) = path {
        config.anchor_worker(path).map_err(|source| ConfigFileError::Read { path: path.to_owned(), source })?;
    }
    Ok(config)
}

fn load_unanchored(path: Option<&Path>, overrides: &Overrides) -> Result<RunConfig, ConfigFileError> {
    let (text, origin) = match path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|source| ConfigFileError::Read { path: path.to_owned(), source })?;
            (text, path.display().to_string())
        }
        None => (DEFAULT_CONFIG.to_owned(), "the default config".to_owned()),
    };
    let invalid = |source| ConfigFileError::Invalid { origin: origin.clone(), source };
    // Without overrides the file is parsed as written, so that an error points into it.
    if overrides.set.is_empty() && overrides.seed.is_none() {
        return parse_checked(&text).map_err(invalid);
    }
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| invalid(ConfigError::Parse(e)))?;
    let seed = overrides.seed.map(|seed| format!("train.seed={seed}"));
    for assignment in overrides.set.iter().chain(&seed) {
        layers::set(&mut table, assignment).map_err(invalid)?;
    }
    parse_checked(&table.to_string()).map_err(|error| {
        // A key or value the file itself gets wrong is shown in the file; anything else comes of the
        // overrides, and a caret into the re-serialised text would point at lines the file does not have.
        // (Not a missing key: the overrides may be what supplies it.)
        match parse_checked(&text) {
            Err(in_file @ ConfigError::Located(_)) => return invalid(in_file),
            Err(ConfigError::Parse(e)) if !e.message().starts_with("missing field") => {
                return invalid(ConfigError::Parse(e));
            }
            _ => {}
        }
        let set: Vec<String> = overrides.set.iter().map(|s| format!("--set {s}")).collect();
        let message = without_snippet(&error.to_string()).to_owned();
        ConfigFileError::WithOverrides { origin: origin.clone(), overrides: set.join(" "), message }
    })
}

/// [`load`] of a file that is meant to be a run config: an experiment file is refused by name.
pub fn load_run_config(path: Option<&Path>, overrides: &Overrides) -> Result<RunConfig, ConfigFileError> {
    if let Some(path) = path
        && looks_like_an_experiment(path)
    {
        return Err(ConfigFileError::Experiment(path.to_owned()));
    }
    load(path, overrides)
}

/// The config to resume the run in `dir` with: `given` (a command's --config), else the run's own
/// `config.toml`, with `overrides` over it; only the budget may differ from the run's, as for
/// `learner --resume`.
pub fn resumed(dir: &Path, given: Option<&Path>, overrides: &Overrides) -> Result<RunConfig, ConfigFileError> {
    let own = dir.join(CONFIG_FILE);
    if !own.exists() {
        return Err(ConfigFileError::NoRun(dir.to_owned()));
    }
    let config = load(Some(given.unwrap_or(&own)), overrides)?;
    check_resumable(dir, &config)?;
    Ok(config)
}

/// Refuses `config` for the run in `dir` when it differs from the run's own `config.toml` in more than
/// [`RunConfig::changed_on_resume`] allows; returns the run's own config.
pub fn check_resumable(dir: &Path, config: &RunConfig) -> Result<RunConfig, ConfigFileError> {
    let own = load(Some(&dir.join(CONFIG_FILE)), &Overrides::default())?;
    let fields = own.changed_on_resume(config);
    if !fields.is_empty() {
        return Err(ConfigFileError::ChangedOnResume { dir: dir.to_owned(), fields });
    }
    Ok(own)
}

/// A TOML error's message without the located snippet (`TOML parse error at line …`, the gutter, the
/// line and the caret) that comes before it.
fn without_snippet(message: &str) -> &str {
    if !message.starts_with("TOML parse error at line") {
        return message;
    }
    let mut lines = message.splitn(5, '\n');
    lines.nth(4).map_or(message, str::trim)
}

/// The run config `text`, checked, its strategy written out in full.
fn parse_checked(text: &str) -> Result<RunConfig, ConfigError> {
    let checked = RunConfig::from_toml(text).and_then(|config| {
        // The agent's and the strategy's tables are parsed apart from the text: an unknown field is
        // found again there.
        crate::normalize(config).map_err(|error| match error {
            ConfigError::Parse(e) => ["agent", "strategy"]
                .iter()
                .find_map(|table| at_unknown_field(text, table, e.message()))
                .map_or(ConfigError::Parse(e), ConfigError::Located),
            other => other,
        })
    });
    checked.map_err(|error| explained(text, error))
}

/// `error` with a caret under the setting a range check refuses, where the text writes it, and "did
/// you mean" under an unknown field that is a typo of a known one.
fn explained(text: &str, error: ConfigError) -> ConfigError {
    let error = match error {
        ConfigError::Invalid(message) => {
            at_setting(text, &message).map_or(ConfigError::Invalid(message), ConfigError::Located)
        }
        other => other,
    };
    match did_you_mean(&error.to_string()) {
        Some(hint) => ConfigError::Located(format!("{error}\n{hint}")),
        None => error,
    }
}

/// Whether `path` parses as TOML with an experiment's own keys (`[[cells]]`, `seeds`).
fn looks_like_an_experiment(path: &Path) -> bool {
    let table = std::fs::read_to_string(path).ok().and_then(|text| text.parse::<toml::Table>().ok());
    table.is_some_and(|t| t.contains_key("cells") || t.contains_key("seeds"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error as a command prints it: each cause after its context.
    fn shown(error: ConfigFileError) -> String {
        let mut text = error.to_string();
        let mut source = std::error::Error::source(&error);
        while let Some(cause) = source {
            text.push_str(&format!(": {cause}"));
            source = cause.source();
        }
        text
    }

    #[test]
    fn an_external_workers_folder_is_the_config_files_and_a_run_folders_copy_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("configs");
        std::fs::create_dir_all(folder.join("env")).unwrap();
        let shipped = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/external/acrobot-select.toml"),
        )
        .unwrap();
        let unset: String =
            shipped.lines().filter(|l| !l.starts_with("worker_dir")).map(|l| format!("{l}\n")).collect();
        std::fs::write(folder.join("unset.toml"), &unset).unwrap();
        let relative = unset.replace("[env.external]\n", "[env.external]\nworker_dir = \"env\"\n");
        std::fs::write(folder.join("relative.toml"), relative).unwrap();
        let worker_dir = |file: &Path| {
            let config = load(Some(file), &Overrides::default()).unwrap();
            (config.env.external.clone().unwrap().worker_dir.unwrap(), config)
        };
        let (at, config) = worker_dir(&folder.join("unset.toml"));
        assert_eq!(at, folder.canonicalize().unwrap());
        assert_eq!(worker_dir(&folder.join("relative.toml")).0, folder.join("env").canonicalize().unwrap());
        // A run folder's copy starts its workers where the original did, and never tells the workers.
        let run = dir.path().join("run");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(run.join(CONFIG_FILE), toml::to_string(&config).unwrap()).unwrap();
        assert_eq!(worker_dir(&run.join(CONFIG_FILE)).0, at);
        assert!(!config.acting_toml().contains("worker"), "{}", config.acting_toml());
        // The same config from another folder (a moved checkout) resumes the run.
        let moved = resumed(&run, Some(&folder.join("relative.toml")), &Overrides::default()).unwrap();
        assert_ne!(moved.env.external.unwrap().worker_dir.unwrap(), at);
    }

    #[test]
    fn overrides_set_dotted_keys_and_the_seed_over_the_file() {
        let overrides = Overrides {
            seed: Some(7),
            set: vec!["agent.lr=0.0005".into(), "strategy.kind=sum".into(), "train.budget.episodes=12".into()],
        };
        let config = load(None, &overrides).unwrap();
        assert_eq!((config.train.seed, config.strategy.kind()), (7, "sum"));
        assert_eq!(config.train.budget, rewardmux_actor::config::Budget::Episodes(12));
        let text = toml::to_string(&config).unwrap();
        assert!(text.contains("lr = 0.0005"), "{text}");
        let error = shown(load(None, &Overrides { set: vec!["agent.lr".into()], ..Default::default() }).unwrap_err());
        assert!(error.contains("write KEY=VALUE"), "{error}");
        let error =
            shown(load(None, &Overrides { set: vec!["agent.lrr=1".into()], ..Default::default() }).unwrap_err());
        assert!(error.contains("unknown field `lrr`"), "{error}");
    }

    #[test]
    fn an_override_that_fails_is_named_and_a_files_own_typo_is_still_pointed_at_in_the_file() {
        // Before, the caret pointed into the text re-serialised with the overrides ("line 17 | lrr = 0.1",
        // a line the default config does not have).
        let set = |s: &str| Overrides { set: vec![s.to_owned()], ..Default::default() };
        for assignment in ["agent.lrr=0.1", "strategy.c_epss=1"] {
            let error = shown(load(None, &set(assignment)).unwrap_err());
            assert!(
                error.starts_with(&format!("in the default config with --set {assignment}: unknown field")),
                "{error}"
            );
            assert!(!error.contains("TOML parse error") && !error.contains(" | "), "{error}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("typo.toml");
        let base = "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\n";
        std::fs::write(&path, format!("{base}lrx = 1\n")).unwrap();
        let error = shown(load(Some(&path), &set("train.seed=3")).unwrap_err());
        assert!(error.contains("line 6, column 1\n  |\n6 | lrx = 1\n  | ^^^\nunknown field `lrx`"), "{error}");
    }

    #[test]
    fn a_typo_in_a_table_chosen_by_its_kind_is_pointed_at_with_a_caret() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("typo.toml");
        let base = "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\n";
        std::fs::write(&path, format!("{base}epsilon_decy = 0.9\n[strategy]\nkind = \"select\"\n")).unwrap();
        let error = shown(load(Some(&path), &Overrides::default()).unwrap_err());
        assert!(
            error.contains("line 6, column 1\n  |\n6 | epsilon_decy = 0.9\n  | ^^^^^^^^^^^^\nunknown field"),
            "{error}"
        );
        std::fs::write(&path, format!("{base}[strategy]\nkind = \"select\"\nc_epss = 1\n")).unwrap();
        let error = shown(load(Some(&path), &Overrides::default()).unwrap_err());
        assert!(error.contains("line 8, column 1\n  |\n8 | c_epss = 1\n  | ^^^^^^\nunknown field `c_epss`"), "{error}");
    }
}
