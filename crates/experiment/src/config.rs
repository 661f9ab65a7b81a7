//! Experiment grids: (environment × strategy × seed) runs planned from one TOML file.
//!
//! An experiment names cells (an environment with its base run config, e.g. `configs/paper/…`), the
//! strategies to compare on each and the seeds. Every run is the base config with its strategy and seed
//! replaced, so the strategies of a cell differ in nothing else. The paper's reported numbers can be
//! given per cell and strategy for the report to show beside ours.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::hypothesis::{Hypothesis, Role};
use rewardmux_actor::config::{Budget, ConfigError, RunConfig, StrategyTable};
use rewardmux_learn::LearnError;
use rewardmux_learn::metrics::Metric;

use rewardmux_learn::strategy::{NAMES as STRATEGIES, StrategyConfig};

/// One experiment file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// What the experiment reproduces (shown at the top of the report).
    #[serde(default)]
    pub description: String,
    /// Seeds; every (cell, strategy) runs once per seed.
    pub seeds: Vec<u64>,
    /// Runs trained at the same time, one thread (and one libtorch thread) each.
    #[serde(default = "default_parallel")]
    pub parallel: usize,
    /// Wall-clock seconds between two checkpoints of a run: what an interruption can lose.
    #[serde(default = "default_checkpoint_seconds")]
    pub checkpoint_seconds: u64,
    /// Keys set over every cell's base config before the cell's own `overrides` (e.g. evaluation).
    #[serde(default)]
    pub overrides: Option<toml::Table>,
    /// The environments.
    pub cells: Vec<CellConfig>,
    /// The seed-paired comparisons the report tests, every metric of each: together they are the family
    /// the report's Holm adjustment runs over. Absent: `anchor` against every other strategy of its
    /// cell, and every cell with a `reference` against it, strategy by strategy.
    #[serde(default)]
    pub comparisons: Vec<Comparison>,
    /// The strategy the default family compares with every other of its cell (default `select`, the
    /// paper's method): a registered strategy.
    #[serde(default = "default_anchor")]
    pub anchor: String,
}

fn default_anchor() -> String {
    "select".into()
}

/// One seed-paired comparison: arm `a` minus arm `b`, each named `label/strategy`, tested on one
/// metric (the others are shown beside it, unadjusted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// The arm tested (`fu/select`).
    pub a: String,
    /// The arm it is compared with (`fu/none`).
    pub b: String,
    /// The metric tested: `mean_return` (the default: the whole budget's mean, the area under the
    /// learning curve), `last_100`, `peak_return`, `peak_episode`, `eval_return` or `episodes_to:T`
    /// (T one of both cells' thresholds).
    #[serde(default = "default_metric")]
    pub metric: String,
    /// The question it answers, for the report (`selection ≥ base`).
    #[serde(default)]
    pub claim: String,
    /// Family (Holm-adjusted together, the default), gate or secondary ([`Role`]).
    #[serde(default)]
    pub role: Role,
    /// What is tested about a − b ([`Hypothesis`]; two-sided by default).
    #[serde(default)]
    pub test: Hypothesis,
    /// The margin of a non-inferiority or equivalence test, in the metric's units.
    #[serde(default)]
    pub margin: Option<f64>,
    /// A short name that `gates` of other comparisons refer to.
    #[serde(default)]
    pub id: Option<String>,
    /// The ids of the gates this claim needs: where one fails, the claim is untestable.
    #[serde(default)]
    pub gates: Vec<String>,
}

fn default_metric() -> String {
    "mean_return".into()
}

/// One environment of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    /// Short name used in run folders and the report (letters, digits, `-`, `_`).
    pub label: String,
    /// The base run config, relative to the experiment file.
    pub config: PathBuf,
    /// Strategies compared (`none`, `sum`, `select`, `asr`). The base config's own strategy keeps its
    /// settings; any other starts from that strategy's defaults.
    pub strategies: Vec<String>,
    /// Caps the base config's budget at this many episodes (for budgets that do not fit a machine).
    #[serde(default)]
    pub episodes: Option<u64>,
    /// The paper's numbers per strategy, for the report.
    #[serde(default)]
    pub paper: BTreeMap<String, PaperResult>,
    /// Keys set over the base config before anything else, as nested tables
    /// (`overrides = { agent = { epsilon_min = 0.0 } }`): one ablation's change, written where it is read.
    #[serde(default)]
    pub overrides: Option<toml::Table>,
    /// The label of the cell this one is compared with in the report, strategy by strategy and seed by
    /// seed (an ablation against the variant it changes one thing of).
    #[serde(default)]
    pub reference: Option<String>,
    /// Returns whose first crossing by the 50-episode mean the report measures (CartPole: 200, 475).
    #[serde(default)]
    pub thresholds: Vec<f64>,
}

/// A result as the paper reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperResult {
    /// Episodes to convergence.
    pub episodes: u64,
    /// Converged return.
    #[serde(rename = "return")]
    pub env_return: f64,
}

/// One run of the grid, with its full config.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun {
    /// Folder name: `<label>-<strategy>-seed<seed>`.
    pub name: String,
    /// Index into [`ExperimentConfig::cells`].
    pub cell: usize,
    /// Strategy name.
    pub strategy: String,
    /// Seed.
    pub seed: u64,
    /// The run config: the cell's base with strategy, seed and budget applied.
    pub config: RunConfig,
}

fn default_parallel() -> usize {
    2
}

fn default_checkpoint_seconds() -> u64 {
    60
}

impl ExperimentConfig {
    /// Parses and checks an experiment file (the base configs are read by [`ExperimentConfig::plan`]).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text)?;
        let bad = |m: String| Err(ConfigError::Invalid(m));
        if config.seeds.is_empty() || config.cells.is_empty() {
            return bad("an experiment needs at least one seed and one cell".into());
        }
        if has_repeats(&config.seeds) {
            return bad(format!("seeds repeat: {:?}", config.seeds));
        }
        if config.parallel == 0 {
            return bad("parallel must be at least 1".into());
        }
        if !STRATEGIES.contains(&config.anchor.as_str()) {
            return bad(format!("anchor {:?} is not a strategy (known: {})", config.anchor, STRATEGIES.join(", ")));
        }
        let labels: Vec<&str> = config.cells.iter().map(|c| c.label.as_str()).collect();
        if has_repeats(&labels) {
            return bad(format!("cell labels repeat: {labels:?}"));
        }
        for cell in &config.cells {
            let label = &cell.label;
            if label.is_empty() || !label.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
                return bad(format!("cell label {label:?} must be letters, digits, '-' or '_'"));
            }
            if cell.strategies.is_empty() || has_repeats(&cell.strategies) {
                return bad(format!("cell {label}: strategies must be given once each"));
            }
            for name in cell.strategies.iter().chain(cell.paper.keys()) {
                if !STRATEGIES.contains(&name.as_str()) {
                    return bad(format!("cell {label}: unknown strategy {name:?} (known: {})", STRATEGIES.join(", ")));
                }
            }
            if cell.episodes == Some(0) {
                return bad(format!("cell {label}: episodes must be at least 1"));
            }
            if let Some(reference) = &cell.reference
                && (reference == label || !labels.contains(&reference.as_str()))
            {
                return bad(format!("cell {label}: reference {reference:?} must be another cell's label"));
            }
            if cell.thresholds.iter().any(|t| !t.is_finite()) {
                return bad(format!("cell {label}: thresholds must be finite"));
            }
        }
        for comparison in &config.comparisons {
            for arm in [&comparison.a, &comparison.b] {
                if config.arm(arm).is_none() {
                    return bad(format!("comparison {arm:?} names no arm: write label/strategy of a cell"));
                }
            }
            if let Err(e) = config.comparison_metric(comparison) {
                return bad(e);
            }
            if comparison.a == comparison.b {
                return bad(format!("comparison {:?} against itself", comparison.a));
            }
            if let Err(e) = config.check_declaration(comparison) {
                return bad(e);
            }
        }
        Ok(config)
    }

    /// The metric a comparison tests, checked against both arms' cells.
    pub fn comparison_metric(&self, comparison: &Comparison) -> Result<Metric, String> {
        let metric = Metric::parse(&comparison.metric)?;
        if let Metric::EpisodesTo(t) = metric {
            for arm in [&comparison.a, &comparison.b] {
                let (cell, _) = self.arm(arm).ok_or_else(|| format!("{arm:?} names no arm"))?;
                if !self.cells[cell].thresholds.contains(&t) {
                    return Err(format!("comparison {arm:?}: episodes_to:{t} needs {t} in the cell's thresholds"));
                }
            }
        }
        Ok(metric)
    }

    /// A comparison's margin and gates as its test and the experiment's gates allow.
    fn check_declaration(&self, comparison: &Comparison) -> Result<(), String> {
        let name = format!("comparison {} − {}", comparison.a, comparison.b);
        comparison.test.check(comparison.role, comparison.margin).map_err(|e| format!("{name}: {e}"))?;
        for gate in &comparison.gates {
            let known = self.comparisons.iter().any(|c| c.role == Role::Gate && c.id.as_ref() == Some(gate));
            if !known {
                return Err(format!("{name}: no gate has id {gate:?}"));
            }
        }
        Ok(())
    }

    /// The (cell index, strategy) an arm name `label/strategy` stands for.
    pub fn arm(&self, name: &str) -> Option<(usize, &str)> {
        let (label, strategy) = name.split_once('/')?;
        let cell = self.cells.iter().position(|c| c.label == label)?;
        let strategy = self.cells[cell].strategies.iter().find(|s| *s == strategy)?;
        Some((cell, strategy.as_str()))
    }

    /// The folder name of one run.
    pub fn run_name(&self, cell: usize, strategy: &str, seed: u64) -> String {
        format!("{}-{strategy}-seed{seed}", self.cells[cell].label)
    }

    /// Every run of the grid, cell by cell, strategy by strategy, seed by seed; base configs are read
    /// relative to `base_dir` (the experiment file's folder).
    pub fn plan(&self, base_dir: &Path) -> Result<Vec<PlannedRun>, LearnError> {
        let mut runs = Vec::new();
        for (index, cell) in self.cells.iter().enumerate() {
            let path = base_dir.join(&cell.config);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| std::io::Error::new(e.kind(), format!("cell {}: {}: {e}", cell.label, path.display())))?;
            let mut base = with_overrides(&text, self.overrides.as_ref())
                .and_then(|text| with_overrides(&text, cell.overrides.as_ref()))
                .and_then(|text| RunConfig::from_toml(&text))
                .map_err(|e| ConfigError::Invalid(format!("cell {}: {}: {e}", cell.label, path.display())))?;
            base.anchor_worker(&path)?;
            for strategy in &cell.strategies {
                for &seed in &self.seeds {
                    let mut config = base.clone();
                    config.strategy = strategy_named(&base.strategy, strategy)?;
                    config.train.seed = seed;
                    if let Some(cap) = cell.episodes {
                        config.train.budget = Budget::Episodes(cap);
                    }
                    config.validate()?;
                    let config = rewardmux_learn::normalize(config)?;
                    let name = self.run_name(index, strategy, seed);
                    runs.push(PlannedRun { name, cell: index, strategy: strategy.clone(), seed, config });
                }
            }
        }
        Ok(runs)
    }
}

/// The TOML `text` with `overrides` merged in: tables merge key by key, anything else replaces.
fn with_overrides(text: &str, overrides: Option<&toml::Table>) -> Result<String, ConfigError> {
    let Some(overrides) = overrides else { return Ok(text.to_owned()) };
    let mut base: toml::Table = toml::from_str(text)?;
    rewardmux_actor::config::layers::merge(&mut base, overrides);
    Ok(base.to_string())
}

/// `base` when it is the strategy `name`, else `name`'s defaults.
fn strategy_named(base: &StrategyTable, name: &str) -> Result<StrategyTable, ConfigError> {
    if base.kind() == name {
        return Ok(base.clone());
    }
    let named = StrategyConfig::default_named(name);
    named.map(|c| c.to_table()).ok_or_else(|| ConfigError::Invalid(format!("unknown strategy {name:?}")))
}

fn has_repeats<T: PartialEq>(items: &[T]) -> bool {
    items.iter().enumerate().any(|(i, a)| items[..i].contains(a))
}

#[cfg(test)]
mod tests;
