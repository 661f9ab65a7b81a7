//! Reading a run config the way every command does: the file (or the embedded default), then `--set
//! KEY=VALUE` and `--seed` over it, then the checks of acting and of the strategy; and `rewardmux
//! config check`, which prints the result with every default written out.

use std::path::Path;

use anyhow::{Context, Result, bail};
use rewardmux_actor::RunConfig;
use rewardmux_actor::config::located::at_unknown_field;
use rewardmux_actor::config::{AgentConfig, ConfigError};
use rewardmux_learn::strategy::StrategyConfig;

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
    let text = if overrides.set.is_empty() && overrides.seed.is_none() {
        text
    } else {
        let mut table: toml::Table = toml::from_str(&text).with_context(|| format!("in {origin}"))?;
        for assignment in &overrides.set {
            set(&mut table, assignment)?;
        }
        if let Some(seed) = overrides.seed {
            set(&mut table, &format!("train.seed={seed}"))?;
        }
        table.to_string()
    };
    load_text(&text, &format!("{origin}{}", if overrides.set.is_empty() { "" } else { " with --set" }))
}

/// Parses and checks the run config `text`, its strategy written out in full; errors name `origin`.
fn load_text(text: &str, origin: &str) -> Result<RunConfig> {
    let config = RunConfig::from_toml(text).and_then(|config| {
        // The strategy's table is parsed apart from the text: its unknown field is found again there.
        StrategyConfig::normalize(config).map_err(|error| match error {
            ConfigError::Parse(e) => {
                at_unknown_field(text, "strategy", e.message()).map_or(ConfigError::Parse(e), ConfigError::Located)
            }
            other => other,
        })
    });
    config.with_context(|| format!("in {origin}"))
}

/// Applies one `KEY=VALUE` to `table`, making the tables a dotted key passes through.
fn set(table: &mut toml::Table, assignment: &str) -> Result<()> {
    let Some((key, value)) = assignment.split_once('=') else {
        bail!("--set {assignment:?}: write KEY=VALUE, e.g. --set agent.lr=0.0005");
    };
    let value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut parsed) => parsed.remove("v").expect("the key just written"),
        Err(_) => toml::Value::String(value.to_owned()),
    };
    let path: Vec<&str> = key.trim().split('.').collect();
    let (last, parents) = path.split_last().expect("split gives at least one part");
    let mut at = table;
    for part in parents {
        let entry = at.entry((*part).to_owned()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let toml::Value::Table(inner) = entry else { bail!("--set {key}: {part} is not a table") };
        at = inner;
    }
    // Another kind (of strategy, of agent) starts from its own defaults: the old kind's keys go.
    if *last == "kind" && at.get("kind") != Some(&value) {
        at.clear();
    }
    at.insert((*last).to_owned(), value);
    Ok(())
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

/// The smallest CartPole run: what `config defaults` fills in around it.
const MINIMAL: &str = "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\n";

/// `rewardmux config defaults`: every setting with its default, as TOML. First a whole run (CartPole
/// with DQN, given nothing but its signals, `[env] id` and `[agent] kind`), then the `[agent]` of DDPG
/// and the `[strategy]` of every strategy, each a table a config may hold. Settings that are unset by
/// default are not printed (docs/configuration.md lists them).
pub fn defaults() -> Result<String> {
    let mut out = String::from(
        "# Every setting with its default (`rewardmux config defaults`; docs/configuration.md says what each\n\
         # means). A run needs only [env] id and [agent] kind, and signals for a strategy that shapes:\n\
         # `signals = \"paper-cartpole\"`, `[env] id = \"CartPole-v1\"`, `[agent] kind = \"dqn\"` become\n\n",
    );
    out += &toml::to_string(&load_text(MINIMAL, "the minimal config")?)?;
    // Each table under its own name, serialized from its type (an f32 through toml::Value would
    // print widened: 0.0020000000949949026).
    #[derive(serde::Serialize)]
    struct Section<T> {
        agent: Option<AgentConfig>,
        strategy: Option<T>,
    }
    let ddpg = Section::<()> { agent: Some(AgentConfig::Ddpg(Default::default())), strategy: None };
    out += "\n# [agent] with kind = \"ddpg\" (continuous actions) instead:\n\n";
    out += &toml::to_string(&ddpg)?;
    for name in rewardmux_learn::strategy::NAMES {
        let strategy = StrategyConfig::default_named(name).expect("a registered name").to_table();
        out += &format!("\n# [strategy] with kind = {name:?}:\n\n");
        out += &toml::to_string(&Section { agent: None, strategy: Some(strategy) })?;
    }
    Ok(out)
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
