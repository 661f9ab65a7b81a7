//! Reading a run config the way every command does: the file (or the embedded default), then `--set
//! KEY=VALUE` and `--seed` over it, then the checks of acting and of the strategy; and `rewardmux
//! config check`, which prints the result with every default written out.

use std::path::Path;

use anyhow::{Context, Result};
use rewardmux_actor::RunConfig;
use rewardmux_actor::config::located::at_unknown_field;
use rewardmux_actor::config::{ConfigError, layers};

/// `rewardmux run`'s and `config check`'s config when none is given.
const DEFAULT_CONFIG: &str = include_str!("../../../configs/default.toml");

/// Changes to a run config from the command line.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Overrides {
    /// The run's seed (`train.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Set one setting, by its dotted name: `--set agent.lr=0.0005 --set strategy.kind=\"sum\"`
    /// (a TOML value; a bare word is taken as a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// The run config at `path` (the embedded default without one) with `overrides` applied, checked, its
/// strategy written out in full.
pub fn load(path: Option<&Path>, overrides: &Overrides) -> Result<RunConfig> {
    let (text, origin) = match path {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            (text, path.display().to_string())
        }
        None => (DEFAULT_CONFIG.to_owned(), "the default config".to_owned()),
    };
    // Without overrides the file is parsed as written, so that an error points into it.
    if overrides.set.is_empty() && overrides.seed.is_none() {
        return load_text(&text, &origin);
    }
    let mut table: toml::Table = toml::from_str(&text).with_context(|| format!("in {origin}"))?;
    let seed = overrides.seed.map(|seed| format!("train.seed={seed}"));
    for text in overrides.set.iter().chain(&seed) {
        layers::set(&mut table, text)?;
    }
    parse_checked(&table.to_string()).map_err(|error| {
        // A key or value the file itself gets wrong is shown in the file; anything else comes of the
        // overrides, and a caret into the re-serialised text would point at lines the file does not have.
        // (Not a missing key: the overrides may be what supplies it.)
        match parse_checked(&text) {
            Err(in_file @ ConfigError::Located(_)) => {
                return anyhow::Error::new(in_file).context(format!("in {origin}"));
            }
            Err(ConfigError::Parse(e)) if !e.message().starts_with("missing field") => {
                return anyhow::Error::new(ConfigError::Parse(e)).context(format!("in {origin}"));
            }
            _ => {}
        }
        let set: Vec<String> = overrides.set.iter().map(|s| format!("--set {s}")).collect();
        anyhow::anyhow!("in {origin} with {}: {}", set.join(" "), without_snippet(&error.to_string()))
    })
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

/// Parses and checks the run config `text`, its strategy written out in full; errors name `origin`.
fn load_text(text: &str, origin: &str) -> Result<RunConfig> {
    parse_checked(text).with_context(|| format!("in {origin}"))
}

/// The run config `text`, checked, its strategy written out in full.
fn parse_checked(text: &str) -> Result<RunConfig, ConfigError> {
    RunConfig::from_toml(text).and_then(|config| {
        // The agent's and the strategy's tables are parsed apart from the text: an unknown field is
        // found again there.
        rewardmux_learn::normalize(config).map_err(|error| match error {
            ConfigError::Parse(e) => ["agent", "strategy"]
                .iter()
                .find_map(|table| at_unknown_field(text, table, e.message()))
                .map_or(ConfigError::Parse(e), ConfigError::Located),
            other => other,
        })
    })
}

/// `rewardmux config check [FILE]`: the config as a run would use it, every default written out.
pub fn check(path: Option<&Path>, overrides: &Overrides) -> Result<()> {
    if let Some(path) = path
        && looks_like_an_experiment(path)
    {
        anyhow::bail!(
            "{} is an experiment file, not a run config: `rewardmux experiment --config {} --plan` checks it \
             and lists its runs",
            path.display(),
            path.display()
        );
    }
    let config = load(path, overrides)?;
    print!("{}", toml::to_string(&config)?);
    Ok(())
}

/// Whether `path` parses as TOML with an experiment's own keys (`[[cells]]`, `seeds`).
fn looks_like_an_experiment(path: &Path) -> bool {
    let table = std::fs::read_to_string(path).ok().and_then(|text| text.parse::<toml::Table>().ok());
    table.is_some_and(|t| t.contains_key("cells") || t.contains_key("seeds"))
}

/// `rewardmux config defaults --agent KIND`: [`rewardmux_learn::config_template::defaults`].
pub fn defaults(kind: &str) -> Result<String> {
    Ok(rewardmux_learn::config_template::defaults(kind)?)
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let error = load(None, &Overrides { set: vec!["agent.lr".into()], ..Default::default() }).unwrap_err();
        assert!(format!("{error:#}").contains("write KEY=VALUE"), "{error:#}");
        let error = load(None, &Overrides { set: vec!["agent.lrr=1".into()], ..Default::default() }).unwrap_err();
        assert!(format!("{error:#}").contains("unknown field `lrr`"), "{error:#}");
    }

    #[test]
    fn an_override_that_fails_is_named_and_a_files_own_typo_is_still_pointed_at_in_the_file() {
        // Before, the caret pointed into the text re-serialised with the overrides ("line 17 | lrr = 0.1",
        // a line the default config does not have).
        let set = |s: &str| Overrides { set: vec![s.to_owned()], ..Default::default() };
        for assignment in ["agent.lrr=0.1", "strategy.c_epss=1"] {
            let error = format!("{:#}", load(None, &set(assignment)).unwrap_err());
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
        let error = format!("{:#}", load(Some(&path), &set("train.seed=3")).unwrap_err());
        assert!(error.contains("line 6, column 1\n  |\n6 | lrx = 1\n  | ^^^\nunknown field `lrx`"), "{error}");
    }

    #[test]
    fn a_typo_in_a_table_chosen_by_its_kind_is_pointed_at_with_a_caret() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("typo.toml");
        let base = "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\n";
        std::fs::write(&path, format!("{base}epsilon_decy = 0.9\n[strategy]\nkind = \"select\"\n")).unwrap();
        let error = format!("{:#}", load(Some(&path), &Overrides::default()).unwrap_err());
        assert!(
            error.contains("line 6, column 1\n  |\n6 | epsilon_decy = 0.9\n  | ^^^^^^^^^^^^\nunknown field"),
            "{error}"
        );
        std::fs::write(&path, format!("{base}[strategy]\nkind = \"select\"\nc_epss = 1\n")).unwrap();
        let error = format!("{:#}", load(Some(&path), &Overrides::default()).unwrap_err());
        assert!(error.contains("line 8, column 1\n  |\n8 | c_epss = 1\n  | ^^^^^^\nunknown field `c_epss`"), "{error}");
    }
}
