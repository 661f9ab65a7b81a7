//! `rewardmux report DIR`: the tables and figures of an experiment, from its saved runs only.
//!
//! Per (environment, strategy): the paper's convergence measure for every complete seed (the episode
//! at which the 50-episode moving average of the environment's own return peaks, and that peak), their
//! median and interquartile range, and the best seed — the paper reports one number per cell, which we
//! read as the best of its runs — beside the paper's numbers where the experiment file gives them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rewardmux_actor::RunConfig;
use rewardmux_envs::Env;
use rewardmux_learn::Trainer;
use rewardmux_learn::evaluation::{EVALUATION_FILE, read_evaluation_means};
use rewardmux_learn::experiment::ExperimentConfig;
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, Convergence, RunMetrics, Spread, moving_average};

use rewardmux_learn::run_dir::{EPISODES_FILE, NETWORKS_FILE};

use crate::experiment_dir::{CompletedRun, completed, load_experiment, read_invocations, run_dir};
use crate::plot_cmd::{CurveBand, SelectorMap, learning_curve_panels, read_returns, selector_map_figure};

/// One complete run of a (cell, strategy).
pub(crate) struct SeedResult {
    pub(crate) seed: u64,
    returns: Vec<f64>,
    pub(crate) metrics: RunMetrics,
    run: CompletedRun,
}

/// The complete runs of one (cell, strategy) and how many seeds are missing.
pub(crate) struct StrategyResult {
    pub(crate) strategy: String,
    pub(crate) seeds: Vec<SeedResult>,
    pub(crate) missing: usize,
}

/// Results of every (cell, strategy), in the experiment file's order.
pub(crate) type Cells = Vec<Vec<StrategyResult>>;

/// Writes `report.md`, `learning-curves.png` and the selector maps into `dir`; returns the report's path.
pub fn report(dir: &Path) -> Result<PathBuf> {
    let (_, experiment) = load_experiment(&dir.join("experiment.toml"))?;
    let cells = load_results(dir, &experiment)?;
    let mut md = String::new();
    convergence_table(&mut md, &experiment, &cells)?;
    crate::report_compare::paired_section(&mut md, &experiment, &cells)?;
    crate::report_compare::metrics_section(&mut md, &experiment, &cells)?;
    curves_section(&mut md, dir, &experiment, &cells)?;
    selector_maps_section(&mut md, dir, &experiment, &cells)?;
    runs_section(&mut md, &experiment, &cells)?;
    invocations_section(&mut md, dir)?;
    let path = dir.join("report.md");
    std::fs::write(&path, md)?;
    Ok(path)
}

/// The complete runs of every (cell, strategy, seed) under `dir`.
fn load_results(dir: &Path, experiment: &ExperimentConfig) -> Result<Cells> {
    let mut cells = Vec::new();
    for (index, cell) in experiment.cells.iter().enumerate() {
        let mut strategies = Vec::new();
        for strategy in &cell.strategies {
            let mut result = StrategyResult { strategy: strategy.clone(), seeds: Vec::new(), missing: 0 };
            for &seed in &experiment.seeds {
                let folder = run_dir(dir, &experiment.run_name(index, strategy, seed));
                let Some(run) = completed(&folder) else {
                    result.missing += 1;
                    continue;
                };
                let returns = read_returns(&folder.join(EPISODES_FILE))?;
                let evaluations = read_evaluation_means(&folder.join(EVALUATION_FILE))?;
                let metrics = RunMetrics::of(&returns, &evaluations, &cell.thresholds);
                result.seeds.push(SeedResult { seed, returns, metrics, run });
            }
            strategies.push(result);
        }
        cells.push(strategies);
    }

    Ok(cells)
}

/// The introduction and the paper's convergence table.
fn convergence_table(md: &mut String, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    writeln!(md, "# Experiment report\n")?;
    if !experiment.description.is_empty() {
        writeln!(md, "{}\n", experiment.description.trim())?;
    }
    writeln!(
        md,
        "Written by `rewardmux report` from the saved runs (no retraining). *Episodes to convergence* is the \
         paper's measure: the first episode at which the {CONVERGENCE_WINDOW}-episode moving average of the \
         environment's own return (never the shaped one) peaks; *converged return* is that peak. Medians and \
         interquartile ranges (linear interpolation, NumPy's default) are over the complete seeds; *best* is \
         the seed with the highest converged return (fewer episodes on ties), the paper's one number per cell.\n"
    )?;
    writeln!(
        md,
        "| Environment | Strategy | Seeds | Budget (episodes) | Episodes to convergence: median [IQR] | \
         Converged return: median [IQR] | Best seed: episodes, return | Paper: episodes, return |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    for (cell, strategies) in experiment.cells.iter().zip(cells) {
        for s in strategies {
            let converged: Vec<Convergence> = s.seeds.iter().filter_map(|r| r.metrics.peak).collect();
            let episodes: Vec<f64> = converged.iter().map(|c| c.episode as f64).collect();
            let values: Vec<f64> = converged.iter().map(|c| c.value).collect();
            let best = converged.iter().max_by(|a, b| a.value.total_cmp(&b.value).then(b.episode.cmp(&a.episode)));
            let budget = s.seeds.iter().map(|r| r.run.episodes).max().map_or("–".into(), |e| e.to_string());
            let seeds = if s.missing > 0 {
                format!("{} ({} missing)", s.seeds.len(), s.missing)
            } else {
                s.seeds.len().to_string()
            };
            let paper =
                cell.paper.get(&s.strategy).map_or("–".into(), |p| format!("{}, {:.2}", p.episodes, p.env_return));
            writeln!(
                md,
                "| {} | {} | {seeds} | {budget} | {} | {} | {} | {paper} |",
                cell.label,
                s.strategy,
                spread_text(&episodes, 0),
                spread_text(&values, 2),
                best.map_or("–".into(), |c| format!("{}, {:.2}", c.episode, c.value)),
            )?;
        }
    }

    Ok(())
}

/// The learning-curve figure and its section.
fn curves_section(md: &mut String, dir: &Path, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    let curves = dir.join("learning-curves.png");
    let panels: Vec<(String, Vec<CurveBand>)> = experiment
        .cells
        .iter()
        .zip(cells)
        .map(|(cell, strategies)| (cell.label.clone(), strategies.iter().filter_map(curve_band).collect()))
        .collect();
    learning_curve_panels(&panels, &curves)?;
    writeln!(md, "\n## Learning curves\n")?;
    writeln!(
        md,
        "{CONVERGENCE_WINDOW}-episode moving average of the return; line: median over seeds, band: interquartile \
         range (over the episodes every complete seed has).\n\n![learning curves](learning-curves.png)"
    )?;

    Ok(())
}

/// One selector-map figure and share table per cell with a 2-D state picture and `select` runs.
fn selector_maps_section(md: &mut String, dir: &Path, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    for (index, (cell, strategies)) in experiment.cells.iter().zip(cells).enumerate() {
        let Some(select) = strategies.iter().find(|s| s.strategy == "select") else { continue };
        let mut maps = Vec::new();
        for seed in &select.seeds {
            let folder = run_dir(dir, &experiment.run_name(index, "select", seed.seed));
            if let Some(map) = trained_selector_map(&folder, seed.seed)? {
                maps.push(map);
            }
        }
        let Some(first) = maps.first() else { continue };
        let file = format!("selector-map-{}.png", cell.label);
        selector_map_figure(&maps, &cell.label, &dir.join(&file))?;
        writeln!(md, "\n## What the selector learned: {}\n", cell.label)?;
        writeln!(
            md,
            "The signal the trained selector picks, Σ(s, π(s)) with π the greedy policy, over {} × {} \
             ({}), one panel per seed. Share of the map per signal:\n",
            first.x_label, first.y_label, first.fixed
        )?;
        let mut columns: Vec<String> = first.signals.clone();
        for (region, _) in &first.regions {
            columns.extend(first.signals.iter().map(|s| format!("{s} where {region}")));
        }
        writeln!(md, "| Seed | {} |", columns.join(" | "))?;
        writeln!(md, "|---|{}", "---|".repeat(columns.len()))?;
        for map in &maps {
            let all: Vec<usize> = (0..map.choices.len()).collect();
            let parts = std::iter::once(&all).chain(map.regions.iter().map(|(_, cells)| cells));
            let shares: Vec<String> = parts
                .flat_map(|cells| {
                    (0..map.signals.len()).map(move |k| {
                        let count = cells.iter().filter(|&&c| map.choices[c] == k).count();
                        format!("{:.0} %", 100.0 * count as f64 / cells.len().max(1) as f64)
                    })
                })
                .collect();
            writeln!(md, "| {} | {} |", map.seed, shares.join(" | "))?;
        }
        writeln!(md, "\n![selector map]({file})")?;
    }

    Ok(())
}

/// One row per complete run.
fn runs_section(md: &mut String, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    writeln!(md, "\n## Runs\n")?;
    writeln!(md, "| Run | Episodes | Env steps | Updates | Training wall time (s) | Resumed | Converged at, return |")?;
    writeln!(md, "|---|---|---|---|---|---|---|")?;
    for (index, strategies) in cells.iter().enumerate() {
        for s in strategies {
            for r in &s.seeds {
                let c = r.metrics.peak.map_or("–".into(), |c| format!("{}, {:.2}", c.episode, c.value));
                writeln!(
                    md,
                    "| {} | {} | {} | {} | {:.0} | {} | {c} |",
                    experiment.run_name(index, &s.strategy, r.seed),
                    r.run.episodes,
                    r.run.env_steps,
                    r.run.updates,
                    r.run.wall_seconds,
                    r.run.resumes
                )?;
            }
        }
    }
    Ok(())
}

/// What each invocation of the experiment ran, and the total wall time.
fn invocations_section(md: &mut String, dir: &Path) -> Result<()> {
    let invocations = read_invocations(dir)?;
    if !invocations.is_empty() {
        writeln!(md, "\n## Invocations\n")?;
        writeln!(md, "| Command | Cores | Runs at a time | Runs trained | Wall time (min) |")?;
        writeln!(md, "|---|---|---|---|---|")?;
        for i in &invocations {
            writeln!(
                md,
                "| `{}` | {} | {} | {} | {:.1} |",
                i.command,
                i.cores,
                i.parallel,
                i.runs,
                i.wall_seconds / 60.0
            )?;
        }
        let total: f64 = invocations.iter().map(|i| i.wall_seconds).sum();
        writeln!(md, "\nTotal wall time: {:.1} min.", total / 60.0)?;
    }
    Ok(())
}

/// `median [q1, q3]` with `digits` decimals, or a dash without data.
pub(crate) fn spread_text(values: &[f64], digits: usize) -> String {
    match Spread::of(values) {
        Some(s) => format!("{:.digits$} [{:.digits$}, {:.digits$}]", s.median, s.q1, s.q3),
        None => "–".into(),
    }
}

/// The median and IQR of the seeds' moving averages, episode by episode, over the episodes all have.
fn curve_band(s: &StrategyResult) -> Option<CurveBand> {
    let averages: Vec<Vec<f64>> = s.seeds.iter().map(|r| moving_average(&r.returns, CONVERGENCE_WINDOW)).collect();
    let common = averages.iter().map(Vec::len).min().filter(|&n| n > 0)?;
    let spreads = (0..common)
        .map(|k| Spread::of(&averages.iter().map(|a| a[k]).collect::<Vec<_>>()).expect("at least one seed"))
        .collect();
    Some(CurveBand { strategy: s.strategy.clone(), first_episode: CONVERGENCE_WINDOW, spreads })
}

/// The trained selector's choices over a grid of states, for environments with a 2-D picture of their
/// state: MountainCar over (position, velocity); Reacher over the fingertip − target offset; CartPole over
/// (cart position, pole angle).
fn trained_selector_map(folder: &Path, seed: u64) -> Result<Option<SelectorMap>> {
    let text = std::fs::read_to_string(folder.join("config.toml"))?;
    let config = RunConfig::from_toml(&text).with_context(|| format!("in {}/config.toml", folder.display()))?;
    let Some(grid) = StateGrid::of(&config.env.id) else { return Ok(None) };
    let mut trainer = Trainer::new(config.clone())?;
    trainer.load_networks(&folder.join(NETWORKS_FILE))?;
    let mut env = rewardmux_envs::make(&config.env)?;
    let obs_dim = trainer.obs_dim();
    let mut obs = vec![0.0; grid.cells * grid.cells * obs_dim];
    for (k, row) in obs.chunks_exact_mut(obs_dim).enumerate() {
        let (x, y) = grid.point(k % grid.cells, k / grid.cells);
        env.set_state(&(grid.state)(x, y), row)?;
    }
    let Some(choices) = trainer.agent().selector_choices(&obs, obs_dim) else { return Ok(None) };
    let regions = grid
        .regions
        .iter()
        .map(|&(name, inside)| {
            let cells = (0..choices.len()).filter(|k| {
                let (x, y) = grid.point(k % grid.cells, k / grid.cells);
                inside(x, y)
            });
            (name, cells.collect())
        })
        .collect();
    Ok(Some(SelectorMap {
        seed,
        signals: trainer.signal_names().to_vec(),
        x_label: grid.x_label,
        y_label: grid.y_label,
        fixed: grid.fixed,
        x_range: grid.x_range,
        y_range: grid.y_range,
        cells: grid.cells,
        choices,
        regions,
    }))
}

/// A square grid over two coordinates and the simulator state at each point.
struct StateGrid {
    x_label: &'static str,
    y_label: &'static str,
    fixed: &'static str,
    x_range: (f64, f64),
    y_range: (f64, f64),
    cells: usize,
    state: fn(f64, f64) -> Vec<f64>,
    /// Parts of the grid whose shares the report gives apart.
    regions: &'static [Region],
}

/// A named part of a state grid: its name and whether a point (x, y) lies in it.
type Region = (&'static str, fn(f64, f64) -> bool);

/// Reacher's fingertip with both joints at 0: the links are 0.1 m and 0.11 m long (`REACHER_XML`).
const REACHER_STRAIGHT_TIP: (f64, f64) = (0.21, 0.0);

impl StateGrid {
    fn of(env_id: &str) -> Option<Self> {
        match env_id {
            "MountainCarContinuous-v0" | "MountainCar-v0" => Some(StateGrid {
                x_label: "position",
                y_label: "velocity",
                fixed: "the whole state space",
                x_range: (-1.2, 0.6),
                y_range: (-0.07, 0.07),
                cells: 120,
                state: |x, v| vec![x, v],
                regions: &[],
            }),
            // The state-dependent signal set of the CartPole study switches sign at |x| = 1.
            "CartPole-v1" => Some(StateGrid {
                x_label: "cart position",
                y_label: "pole angle",
                fixed: "both velocities 0",
                x_range: (-2.4, 2.4),
                y_range: (-0.2095, 0.2095),
                cells: 96,
                state: |x, angle| vec![x, 0.0, angle, 0.0],
                regions: &[("x within ±1", |x, _| x.abs() < 1.0), ("x beyond ±1", |x, _| x.abs() >= 1.0)],
            }),
            "Reacher-v5" => Some(StateGrid {
                x_label: "fingertip − target x (m)",
                y_label: "fingertip − target y (m)",
                fixed: "arm straight along x, at rest; the target placed at the offset",
                x_range: (-0.4, 0.4),
                y_range: (-0.4, 0.4),
                cells: 100,
                // State layout: joint angles, target x/y, then their velocities (see `env list`).
                state: |dx, dy| {
                    let (tip_x, tip_y) = REACHER_STRAIGHT_TIP;
                    vec![0.0, 0.0, tip_x - dx, tip_y - dy, 0.0, 0.0, 0.0, 0.0]
                },
                regions: &[],
            }),
            _ => None,
        }
    }

    /// The centre of grid cell (i, j).
    fn point(&self, i: usize, j: usize) -> (f64, f64) {
        let at = |(lo, hi): (f64, f64), k: usize| lo + (hi - lo) * (k as f64 + 0.5) / self.cells as f64;
        (at(self.x_range, i), at(self.y_range, j))
    }
}

/// Writes a complete run folder `name` under `dir` with these returns (for the report's tests).
#[cfg(test)]
pub(crate) fn write_hand_made_run(dir: &Path, name: &str, returns: &[f64]) {
    let folder = run_dir(dir, name);
    std::fs::create_dir_all(&folder).unwrap();
    let rows: String = returns.iter().enumerate().map(|(k, r)| format!("{},{},{r}\n", k + 1, k + 1)).collect();
    std::fs::write(folder.join(EPISODES_FILE), format!("episode,env_steps,env_return\n{rows}")).unwrap();
    let episodes = returns.len() as u64;
    let run = CompletedRun { episodes, env_steps: episodes, updates: 36, wall_seconds: 1.0, resumes: 0 };
    std::fs::write(folder.join("summary.json"), serde_json::to_vec(&run).unwrap()).unwrap();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_gives_median_iqr_and_best_seed_of_hand_made_runs() {
        let dir = tempfile::tempdir().unwrap();
        let experiment = "seeds = [0, 1, 2, 3]\n[[cells]]\nlabel = \"Car\"\nconfig = \"unused.toml\"\n\
                          strategies = [\"asr\"]\npaper = { asr = { episodes = 862, return = -117.27 } }\n";
        std::fs::write(dir.path().join("experiment.toml"), experiment).unwrap();
        // Seed k returns 0 until its plateau starts after episode p, then v: the 50-episode average first
        // peaks at episode p + 50 with value v. Seed 3 never finished.
        for (seed, p, v) in [(0, 10, 100.0), (1, 20, 200.0), (2, 30, 150.0)] {
            let returns: Vec<f64> = (1..=100).map(|e| if e > p { v } else { 0.0 }).collect();
            write_hand_made_run(dir.path(), &format!("Car-asr-seed{seed}"), &returns);
        }
        let text = std::fs::read_to_string(report(dir.path()).unwrap()).unwrap();
        let row =
            "| Car | asr | 3 (1 missing) | 100 | 70 [65, 75] | 150.00 [125.00, 175.00] | 70, 200.00 | 862, -117.27 |";
        assert!(text.contains(row), "{text}");
        assert!(text.contains("| Car-asr-seed1 | 100 | 100 | 36 | 1 | 0 | 70, 200.00 |"), "{text}");
        assert!(dir.path().join("learning-curves.png").exists());
    }
}
