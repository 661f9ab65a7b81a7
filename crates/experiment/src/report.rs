//! An experiment's report (`rewardmux report DIR`): the tables and figures of an experiment, from its saved runs only.
//!
//! Per (environment, strategy): the paper's convergence measure for every complete seed (the episode
//! at which the 50-episode moving average of the environment's own return peaks, and that peak), their
//! median and interquartile range, and the best seed — the paper reports one number per cell, which we
//! read as the best of its runs — beside the paper's numbers where the experiment file gives them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::config::ExperimentConfig;
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, Convergence, Spread};

use crate::folder::{Invocation, load_experiment, read_invocations, trained_by};
use crate::plot::{CurveBand, learning_curve_panels, mean_curve};
use crate::{ExperimentError, Result};
use results::{Cells, StrategyResult, load_results, spread_text};

mod compare;
mod declared;
mod results;
mod selector;
mod size_rule;

/// Writes `report.md`, `learning-curves.png` and the selector maps into `dir`; returns the report's path.
pub fn write(dir: &Path) -> Result<PathBuf> {
    if !dir.join("experiment.toml").exists() {
        let hint = if dir.join(rewardmux_learn::run_dir::CONFIG_FILE).exists() {
            "it is a single run: its summary.json and learning-curve.png are its report"
        } else {
            "give the folder `rewardmux experiment` wrote (--out)"
        };
        return Err(ExperimentError::NotAnExperiment { dir: dir.into(), hint });
    }
    let (_, experiment) = load_experiment(&dir.join("experiment.toml"))?;
    let cells = load_results(dir, &experiment)?;
    let invocations = read_invocations(dir)?;
    let mut md = String::new();
    let runs = cells.iter().flatten().flat_map(|s| &s.seeds).map(|seed| &seed.run);
    convergence_table(&mut md, &experiment, &cells, &trained_by(&invocations, runs))?;
    paired_sections(&mut md, &experiment, &cells)?;
    compare::metrics_section(&mut md, &experiment, &cells)?;
    curves_section(&mut md, dir, &experiment, &cells)?;
    selector::selector_maps_section(&mut md, dir, &experiment, &cells)?;
    runs_section(&mut md, &experiment, &cells)?;
    invocations_section(&mut md, &invocations)?;
    let path = dir.join("report.md");
    std::fs::write(&path, md)?;
    Ok(path)
}

/// The paired comparisons: the declared hypotheses' sections where the experiment declares any,
/// otherwise the one Holm-adjusted family; then every metric as context. Chosen here, so that
/// `compare` (the tests and their text) and `declared` (which reads them) import one way.
fn paired_sections(md: &mut String, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    let comparisons = compare::family(experiment);
    let tested = compare::tested(experiment, cells, &comparisons)?;
    if compare::declares_hypotheses(&comparisons) {
        declared::declared_sections(md, &tested)?;
    } else if tested.is_empty() {
        return Ok(());
    } else {
        compare::family_section(md, &tested)?;
    }
    compare::every_metric_table(md, experiment, cells, &comparisons)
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
            let budget = s.seeds.iter().map(|r| r.run.summary.episodes).max().map_or("–".into(), |e| e.to_string());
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
        "{CONVERGENCE_WINDOW}-episode moving average of the return (before episode {CONVERGENCE_WINDOW}, thin: the \
         mean so far); line: median over seeds, band: interquartile range (over the episodes every complete \
         seed has).\n\n![learning curves](learning-curves.png)"
    )?;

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
                    r.run.summary.episodes,
                    r.run.summary.env_steps,
                    r.run.summary.updates,
                    r.run.record.wall_seconds,
                    r.run.record.resumes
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
            let wall =
                i.wall_seconds.map_or("no end recorded (running, or stopped)".into(), |s| format!("{:.1}", s / 60.0));
            writeln!(md, "| `{}` | {} | {} | {} | {wall} |", i.command, i.cores, i.parallel, i.runs)?;
        }
        let total: f64 = invocations.iter().filter_map(|i| i.wall_seconds).sum();
        let unended = invocations.iter().filter(|i| i.wall_seconds.is_none()).count();
        let besides =
            if unended > 0 { format!(", besides {unended} invocation(s) with no end recorded") } else { String::new() };
        writeln!(md, "\nTotal wall time: {:.1} min{besides}.", total / 60.0)?;
    }
    Ok(())
}

/// The median and IQR of the seeds' [`mean_curve`]s, episode by episode, over the episodes all have.
fn curve_band(s: &StrategyResult) -> Option<CurveBand> {
    let curves: Vec<Vec<f64>> = s.seeds.iter().map(|r| mean_curve(&r.returns)).collect();
    let common = curves.iter().map(Vec::len).min().filter(|&n| n > 0)?;
    let spreads = (0..common)
        .map(|k| Spread::of(&curves.iter().map(|a| a[k]).collect::<Vec<_>>()).expect("at least one seed"))
        .collect();
    Some(CurveBand { strategy: s.strategy.clone(), first_episode: 1, spreads })
}

#[cfg(test)]
mod tests {
    use super::results::write_hand_made_run;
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
        let text = std::fs::read_to_string(write(dir.path()).unwrap()).unwrap();
        let row =
            "| Car | asr | 3 (1 missing) | 100 | 70 [65, 75] | 150.00 [125.00, 175.00] | 70, 200.00 | 862, -117.27 |";
        assert!(text.contains(row), "{text}");
        assert!(text.contains("| Car-asr-seed1 | 100 | 100 | 36 | 1 | 0 | 70, 200.00 |"), "{text}");
        assert!(dir.path().join("learning-curves.png").exists());
    }

    #[test]
    fn runs_shorter_than_the_window_get_a_band_of_their_mean_so_far() {
        // A 30-episode run (HalfCheetah's budget) never fills the 50-episode window.
        let dir = tempfile::tempdir().unwrap();
        let experiment =
            "seeds = [0, 1]\n[[cells]]\nlabel = \"Short\"\nconfig = \"unused.toml\"\nstrategies = [\"none\"]\n";
        std::fs::write(dir.path().join("experiment.toml"), experiment).unwrap();
        for seed in 0..2u32 {
            let returns: Vec<f64> = (1..=30).map(|e| f64::from(e + 10 * seed)).collect();
            write_hand_made_run(dir.path(), &format!("Short-none-seed{seed}"), &returns);
        }
        let (_, experiment) = load_experiment(&dir.path().join("experiment.toml")).unwrap();
        let cells = load_results(dir.path(), &experiment).unwrap();
        let band = curve_band(&cells[0][0]).expect("a band for runs under 50 episodes");
        assert_eq!((band.first_episode, band.spreads.len()), (1, 30));
        // Episode 30: seed 0's mean so far is 15.5, seed 1's 25.5.
        assert_eq!(band.spreads[29].median, 20.5);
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
        let text = std::fs::read_to_string(write(dir.path()).unwrap()).unwrap();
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
