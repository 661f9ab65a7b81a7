//! The report's seed-paired comparisons: `select` against the other strategies of its cell, and each
//! ablation variant against its reference variant.

use std::fmt::Write as _;

use anyhow::Result;
use rewardmux_learn::experiment::ExperimentConfig;
use rewardmux_learn::metrics::{Convergence, PairedDifference};

use crate::report_cmd::{Cells, StrategyResult};

/// Fewer paired seeds than this get no verdict: a bootstrap over one or two differences is no interval.
const MIN_PAIRS: usize = 3;

/// Seed-paired differences `a − b` of the converged return and of the episodes to convergence, each
/// with its bootstrap 95 % interval; `None` without a seed both arms converged on.
fn paired(a: &StrategyResult, b: &StrategyResult) -> Option<(PairedDifference, PairedDifference)> {
    let pairs: Vec<(Convergence, Convergence)> = a
        .seeds
        .iter()
        .filter_map(|x| {
            let y = b.seeds.iter().find(|y| y.seed == x.seed)?;
            Some((x.convergence?, y.convergence?))
        })
        .collect();
    let returns: Vec<f64> = pairs.iter().map(|(x, y)| x.value - y.value).collect();
    let episodes: Vec<f64> = pairs.iter().map(|(x, y)| x.episode as f64 - y.episode as f64).collect();
    Some((PairedDifference::of(&returns, 0)?, PairedDifference::of(&episodes, 1)?))
}

fn interval(p: PairedDifference, digits: usize) -> String {
    format!("{:.digits$} [{:.digits$}, {:.digits$}]", p.median, p.low, p.high)
}

/// `select` against each other strategy of its cell, seed by seed: the median difference of the
/// converged return and of the episodes to convergence, each with its bootstrap 95 % interval.
pub(crate) fn paired_section(md: &mut String, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    let mut rows = Vec::new();
    for (cell, strategies) in experiment.cells.iter().zip(cells) {
        let Some(select) = strategies.iter().find(|s| s.strategy == "select") else { continue };
        for other in strategies.iter().filter(|s| s.strategy != "select") {
            let Some((r, e)) = paired(select, other) else { continue };
            let verdict = match (r.excludes_zero(), r.median > 0.0) {
                _ if r.pairs < MIN_PAIRS => "too few paired seeds",
                (true, true) => "select's return higher",
                (true, false) => "select's return lower",
                (false, _) => "no difference in return shown",
            };
            rows.push(format!(
                "| {} | select − {} | {} | {} | {} | {verdict} |",
                cell.label,
                other.strategy,
                r.pairs,
                interval(r, 2),
                interval(e, 0)
            ));
        }
    }
    if rows.is_empty() {
        return Ok(());
    }
    writeln!(md, "\n## Paired comparison\n")?;
    writeln!(
        md,
        "Per seed (the same seed in both arms: the same initial networks, environment resets and replay \
         draws until the strategies diverge), `select` minus the other strategy: the median of the \
         differences and a 95 % percentile bootstrap interval ({} resamples over seeds). A difference is \
         called real only when its interval excludes zero; with a handful of seeds that needs (nearly) every seed to agree.\n",
        PairedDifference::RESAMPLES
    )?;
    table(md, "Environment", rows)
}

/// Each cell with a `reference` against that cell, strategy by strategy, seed by seed: what one
/// ablation's change does to the converged return and to the episodes to convergence.
pub(crate) fn reference_section(md: &mut String, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    let mut rows = Vec::new();
    for (cell, strategies) in experiment.cells.iter().zip(cells) {
        let Some(reference) = &cell.reference else { continue };
        let Some(index) = experiment.cells.iter().position(|c| &c.label == reference) else { continue };
        for s in strategies {
            let Some(base) = cells[index].iter().find(|b| b.strategy == s.strategy) else { continue };
            let Some((r, e)) = paired(s, base) else { continue };
            let said = |p: PairedDifference, higher: &str, lower: &str| match (p.excludes_zero(), p.median > 0.0) {
                (true, true) => higher.to_owned(),
                (true, false) => lower.to_owned(),
                (false, _) => String::new(),
            };
            let verdict: Vec<String> = [said(r, "higher return", "lower return"), said(e, "slower", "faster")]
                .into_iter()
                .filter(|v| !v.is_empty())
                .collect();
            let verdict = match () {
                () if r.pairs < MIN_PAIRS => "too few paired seeds".into(),
                () if verdict.is_empty() => "no difference shown".into(),
                () => verdict.join(", "),
            };
            rows.push(format!(
                "| {} ({}) | {} − {reference} | {} | {} | {} | {verdict} |",
                cell.label,
                s.strategy,
                cell.label,
                r.pairs,
                interval(r, 2),
                interval(e, 0)
            ));
        }
    }
    if rows.is_empty() {
        return Ok(());
    }
    writeln!(md, "\n## Against the reference variant\n")?;
    writeln!(
        md,
        "Each variant minus the variant it changes one thing of, the same strategy and seed in both arms: \
         the median of the per-seed differences with a 95 % percentile bootstrap interval ({} resamples). \
         The verdict names only differences whose interval excludes zero (\"faster\": fewer episodes to \
         convergence).\n",
        PairedDifference::RESAMPLES
    )?;
    table(md, "Variant (strategy)", rows)
}

/// The comparison table's header and `rows`.
fn table(md: &mut String, first: &str, rows: Vec<String>) -> Result<()> {
    writeln!(
        md,
        "| {first} | Comparison | Seeds | Converged return: median difference [95 % CI] | \
                  Episodes to convergence: median difference [95 % CI] | Verdict |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|")?;
    for row in rows {
        writeln!(md, "{row}")?;
    }
    Ok(())
}
