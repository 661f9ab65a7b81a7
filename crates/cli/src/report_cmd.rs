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
use rewardmux_learn::experiment::ExperimentConfig;
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, Convergence, Spread, moving_average};

use rewardmux_learn::run_dir::NETWORKS_FILE;
use rewardmux_learn::strategy::StrategyConfig;

use crate::experiment_dir::{Invocation, load_experiment, read_invocations, run_dir, trained_by};
use crate::plot_cmd::{CurveBand, SelectorMap, learning_curve_panels, selector_map_figure};
use crate::report_results::{Cells, StrategyResult, load_results, spread_text};

/// Writes `report.md`, `learning-curves.png` and the selector maps into `dir`; returns the report's path.
pub fn report(dir: &Path) -> Result<PathBuf> {
    if !dir.join("experiment.toml").exists() {
        let hint = if dir.join(rewardmux_learn::run_dir::CONFIG_FILE).exists() {
            "it is a single run: its summary.json and learning-curve.png are its report"
        } else {
            "give the folder `rewardmux experiment` wrote (--out)"
        };
        anyhow::bail!("{} is not an experiment folder (it has no experiment.toml): {hint}", dir.display());
    }
    let (_, experiment) = load_experiment(&dir.join("experiment.toml"))?;
    let cells = load_results(dir, &experiment)?;
    let invocations = read_invocations(dir)?;
    let mut md = String::new();
    let runs = cells.iter().flatten().flat_map(|s| &s.seeds).map(|seed| &seed.run);
    convergence_table(&mut md, &experiment, &cells, &trained_by(&invocations, runs))?;
    crate::report_compare::paired_section(&mut md, &experiment, &cells)?;
    crate::report_compare::metrics_section(&mut md, &experiment, &cells)?;
    curves_section(&mut md, dir, &experiment, &cells)?;
    selector_maps_section(&mut md, dir, &experiment, &cells)?;
    runs_section(&mut md, &experiment, &cells)?;
    invocations_section(&mut md, &invocations)?;
    let path = dir.join("report.md");
    std::fs::write(&path, md)?;
    Ok(path)
}

/// The introduction and the paper's convergence table.
fn convergence_table(md: &mut String, experiment: &ExperimentConfig, cells: &Cells, trained_by: &str) -> Result<()> {
    writeln!(md, "# Experiment report\n")?;
    if !experiment.description.is_empty() {
        writeln!(md, "{}\n", experiment.description.trim())?;
    }
    writeln!(md, "{trained_by}\n")?;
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

/// One selector-map figure and share table per cell and strategy whose runs have a trained selector
/// over a 2-D state picture (named by the cell alone when one strategy of it has a selector).
fn selector_maps_section(md: &mut String, dir: &Path, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    for (index, (cell, strategies)) in experiment.cells.iter().zip(cells).enumerate() {
        let mut learned = Vec::new();
        let with_selector =
            strategies.iter().filter(|s| StrategyConfig::default_named(&s.strategy).is_some_and(|c| c.has_selector()));
        for s in with_selector {
            let mut maps = Vec::new();
            for seed in &s.seeds {
                let folder = run_dir(dir, &experiment.run_name(index, &s.strategy, seed.seed));
                maps.extend(trained_selector_map(&folder, seed.seed)?);
            }
            if !maps.is_empty() {
                learned.push((s.strategy.as_str(), maps));
            }
        }
        let several = learned.len() > 1;
        for (strategy, maps) in &learned {
            let name = if several { format!("{}-{strategy}", cell.label) } else { cell.label.clone() };
            selector_map_table(md, dir, &name, maps)?;
        }
    }
    Ok(())
}

/// The share table and figure of one cell's selector maps, one per seed.
fn selector_map_table(md: &mut String, dir: &Path, name: &str, maps: &[SelectorMap]) -> Result<()> {
    let Some(first) = maps.first() else { return Ok(()) };
    let file = format!("selector-map-{name}.png");
    selector_map_figure(maps, name, &dir.join(&file))?;
    writeln!(md, "\n## What the selector learned: {name}\n")?;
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
    for map in maps {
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
fn invocations_section(md: &mut String, invocations: &[Invocation]) -> Result<()> {
    if !invocations.is_empty() {
        writeln!(md, "\n## Invocations\n")?;
        writeln!(md, "| Command | Cores | Runs at a time | Runs trained | Wall time (min) |")?;
        writeln!(md, "|---|---|---|---|---|")?;
        for i in invocations {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report_results::write_hand_made_run;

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

    #[test]
    fn the_family_is_holm_adjusted_and_only_adjusted_p_below_005_gets_a_verdict() {
        let dir = tempfile::tempdir().unwrap();
        let experiment = "seeds = [0, 1, 2, 3, 4, 5, 6, 7]\n[[cells]]\nlabel = \"C\"\nconfig = \"unused.toml\"\n\
                          strategies = [\"none\", \"sum\", \"asr\"]\nthresholds = [50.0]\n\
                          [[comparisons]]\na = \"C/asr\"\nb = \"C/none\"\nclaim = \"higher\"\n\
                          [[comparisons]]\na = \"C/asr\"\nb = \"C/sum\"\nmetric = \"episodes_to:50\"\n";
        std::fs::write(dir.path().join("experiment.toml"), experiment).unwrap();
        // (asr stands for any strategy: a select arm would also get a selector map, which needs networks.)
        // Per seed s, 100 episodes: none returns s every episode, asr 2s + 10 (every seed higher, the
        // eight differences unequal: W⁺ = 36, exact p = 2/256; it never reaches 50). sum reaches 100 from
        // episode 10 in even seeds (its first full 50-episode window, at episode 50, is above 50) and never
        // in odd ones: asr − sum on the episodes to 50 is 101 − 50 = +51 four times and 0 four times
        // (dropped from the test; the HL estimate, the median of the Walsh averages, is 25.5).
        for seed in 0..8u32 {
            let s = f64::from(seed);
            write_hand_made_run(dir.path(), &format!("C-none-seed{seed}"), &[s; 100]);
            write_hand_made_run(dir.path(), &format!("C-asr-seed{seed}"), &[2.0 * s + 10.0; 100]);
            let sum: Vec<f64> = (1..=100).map(|e| if seed % 2 == 0 && e >= 10 { 100.0 } else { 0.0 }).collect();
            write_hand_made_run(dir.path(), &format!("C-sum-seed{seed}"), &sum);
        }
        let text = std::fs::read_to_string(report(dir.path()).unwrap()).unwrap();
        let row = text.lines().find(|l| l.starts_with("| higher | C/asr − C/none")).expect(&text);
        // Holm over the family of two: the smaller p doubled.
        assert!(row.contains("| 36 (8) | 0.0078 |") && row.contains("| 0.0156 | **asr higher** |"), "{row}");
        let row = text.lines().find(|l| l.starts_with("| – | C/asr − C/sum")).expect(&text);
        assert!(row.contains("episodes to a 50-episode mean ≥ 50") && row.contains("| +26 [+0, +51] |"), "{row}");
        assert!(row.contains("| 0.1250 | 4 unequal pairs cannot reach p < 0.05 |"), "{row}");
        assert!(text.contains("**The family** is these 2 comparisons"), "{text}");
        assert!(text.contains("| C/sum | 8 | ") && text.contains("(4 never) |"), "the per-arm table: {text}");
    }
}
