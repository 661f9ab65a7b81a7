//! The report's seed-paired comparisons and the measures of every arm.
//!
//! The family of comparisons is the experiment file's `[[comparisons]]` or, without them, `select`
//! against every other strategy of its cell and every cell with a `reference` against that cell,
//! strategy by strategy. Each comparison is tested on its metric with the exact Wilcoxon signed-rank
//! test over the seeds both arms completed, and the family's p-values are Holm-adjusted together: a
//! difference is called real only when its adjusted p is below 0.05.

use std::fmt::Write as _;

use crate::config::{Comparison, ExperimentConfig};
use crate::hypothesis::{Hypothesis, Role};
use crate::stats::{HodgesLehmann, Wilcoxon, hodges_lehmann, holm, sign_test, smallest_wilcoxon_p, wilcoxon};
use rewardmux_learn::metrics::{Metric, Spread};

use super::results::{Cells, StrategyResult, spread_text};
use crate::{ExperimentError, Result};

/// The level of every verdict and interval.
pub(super) const ALPHA: f64 = 0.05;

/// A comparison, the metric it is tested on and the test's numbers.
pub(super) type Tested<'a> = (&'a Comparison, Metric, Test);

/// The comparisons the report tests: the declared ones, or the default family.
pub(super) fn family(experiment: &ExperimentConfig) -> Vec<Comparison> {
    if !experiment.comparisons.is_empty() {
        return experiment.comparisons.clone();
    }
    let comparison = |a: String, b: String| Comparison {
        a,
        b,
        metric: "mean_return".into(),
        claim: String::new(),
        role: Role::Family,
        test: Hypothesis::Difference,
        margin: None,
        id: None,
        gates: Vec::new(),
    };
    let mut out = Vec::new();
    for cell in &experiment.cells {
        let anchor = &experiment.anchor;
        if cell.strategies.contains(anchor) {
            for other in cell.strategies.iter().filter(|s| *s != anchor) {
                out.push(comparison(format!("{}/{anchor}", cell.label), format!("{}/{other}", cell.label)));
            }
        }
    }
    for cell in &experiment.cells {
        let Some(reference) = &cell.reference else { continue };
        let Some(base) = experiment.cells.iter().find(|c| &c.label == reference) else { continue };
        for s in cell.strategies.iter().filter(|s| base.strategies.contains(s)) {
            out.push(comparison(format!("{}/{s}", cell.label), format!("{reference}/{s}")));
        }
    }
    out
}

/// The results of arm `name` (`label/strategy`).
fn arm<'a>(experiment: &ExperimentConfig, cells: &'a Cells, name: &str) -> Option<&'a StrategyResult> {
    let (cell, strategy) = experiment.arm(name)?;
    cells[cell].iter().find(|s| s.strategy == strategy)
}

/// `(a, b)` values of `metric` for every seed both arms completed with a value.
fn pairs(a: &StrategyResult, b: &StrategyResult, metric: Metric) -> Vec<(f64, f64)> {
    a.seeds
        .iter()
        .filter_map(|x| {
            let y = b.seeds.iter().find(|y| y.seed == x.seed)?;
            Some((x.metrics.value(metric)?, y.metrics.value(metric)?))
        })
        .collect()
}

/// One comparison's statistics on one metric.
pub(super) struct Test {
    pub(super) differences: Vec<f64>,
    pub(super) pairs: usize,
    pub(super) a_median: Option<f64>,
    pub(super) b_median: Option<f64>,
    pub(super) hl: Option<HodgesLehmann>,
    wilcoxon: Option<Wilcoxon>,
    sign: (usize, usize, f64),
}

impl Test {
    fn of(pairs: &[(f64, f64)]) -> Self {
        let differences: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
        let median = |values: Vec<f64>| Spread::of(&values).map(|s| s.median);
        Test {
            differences: differences.clone(),
            pairs: pairs.len(),
            a_median: median(pairs.iter().map(|p| p.0).collect()),
            b_median: median(pairs.iter().map(|p| p.1).collect()),
            hl: hodges_lehmann(&differences, 1.0 - ALPHA),
            wilcoxon: wilcoxon(&differences),
            sign: sign_test(&differences),
        }
    }

    /// The two-sided p, 1 when every pair is equal.
    fn p(&self) -> f64 {
        self.wilcoxon.map_or(1.0, |w| w.p)
    }

    /// Whether a's values are the larger ones (W⁺ above its null mean n(n + 1)/4).
    fn a_larger(&self) -> bool {
        self.wilcoxon.is_some_and(|w| w.w_plus > (w.n * (w.n + 1)) as f64 / 4.0)
    }

    pub(super) fn estimate_text(&self, digits: usize) -> String {
        let Some(hl) = self.hl else { return "–".into() };
        match hl.interval {
            Some((lo, hi)) => format!("{:+.digits$} [{lo:+.digits$}, {hi:+.digits$}]", hl.estimate),
            None => format!("{:+.digits$} [no 95 % interval with {} seeds]", hl.estimate, self.pairs),
        }
    }
}

/// What the test allows one to say about `a − b`, from the Holm-adjusted p.
fn verdict(test: &Test, metric: Metric, adjusted: f64, a: &str) -> String {
    let Some(w) = test.wilcoxon else {
        return if test.pairs == 0 { "no paired seeds".into() } else { "every pair equal".into() };
    };
    if smallest_wilcoxon_p(w.n) >= ALPHA {
        return format!("{} unequal pairs cannot reach p < 0.05", w.n);
    }
    if adjusted >= ALPHA {
        return "no difference shown".into();
    }
    let word = match (metric.lower_is_better(), test.a_larger()) {
        (true, true) => "slower",
        (true, false) => "faster",
        (false, true) => "higher",
        (false, false) => "lower",
    };
    format!("**{a} {word}**")
}

pub(super) fn digits(metric: Metric) -> usize {
    if metric.lower_is_better() { 0 } else { 2 }
}

pub(super) fn p_text(p: f64) -> String {
    if p < 1e-4 { format!("{p:.1e}") } else { format!("{p:.4}") }
}

/// Each comparison whose arms both exist, with its metric and statistics.
pub(super) fn tested<'a>(
    experiment: &ExperimentConfig,
    cells: &Cells,
    comparisons: &'a [Comparison],
) -> Result<Vec<Tested<'a>>> {
    let mut tested = Vec::new();
    for c in comparisons {
        let metric = experiment.comparison_metric(c).map_err(ExperimentError::Comparison)?;
        let (Some(a), Some(b)) = (arm(experiment, cells, &c.a), arm(experiment, cells, &c.b)) else { continue };
        tested.push((c, metric, Test::of(&pairs(a, b, metric))));
    }
    Ok(tested)
}

/// Whether the comparisons declare hypotheses of their own (roles other than the family, or tests
/// other than a difference): [`super::declared`] reports those.
pub(super) fn declares_hypotheses(comparisons: &[Comparison]) -> bool {
    comparisons.iter().any(|c| c.role != Role::Family || c.test != Hypothesis::Difference)
}

/// The tested family: one row per comparison, Holm-adjusted over all of them.
pub(super) fn family_section(md: &mut String, tested: &[Tested<'_>]) -> Result<()> {
    let adjusted = holm(&tested.iter().map(|(_, _, t)| t.p()).collect::<Vec<_>>());
    writeln!(md, "\n## Paired comparisons\n")?;
    writeln!(
        md,
        "Each row is arm a minus arm b over the seeds both completed (the same seed in both arms: the same \
         initial networks, resets and replay draws until the arms diverge), on the row's metric. *HL*: the \
         Hodges–Lehmann estimate of the difference (the median of the Walsh averages) with its \
         distribution-free 95 % interval; *W⁺ (n)*: the Wilcoxon signed-rank statistic over the n unequal \
         pairs; *p*: its exact two-sided p-value (all 2ⁿ sign patterns, tied ranks shared); the sign test \
         beside it. **The family** is these {} comparisons, and *Holm p* is each p after the Holm–Bonferroni \
         adjustment over all of them; a verdict names a difference only where Holm p < 0.05. With n unequal \
         pairs no p below 2/2ⁿ exists: five seeds can never reach 0.05. An episode count for a threshold never \
         reached is one past the run's end (a lower bound).\n",
        tested.len()
    )?;
    writeln!(
        md,
        "| Claim | a − b | Metric | Seeds | a: median | b: median | HL [95 % CI] | W⁺ (n) | p | Sign test: +/−, p | \
         Holm p | Verdict |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    for ((c, metric, t), holm_p) in tested.iter().zip(adjusted) {
        let d = digits(*metric);
        let median = |m: Option<f64>| m.map_or("–".into(), |m| format!("{m:.d$}"));
        let w = t.wilcoxon.map_or("–".into(), |w| format!("{} ({})", w.w_plus, w.n));
        let (positive, negative, sign_p) = t.sign;
        let claim = if c.claim.is_empty() { "–" } else { c.claim.as_str() };
        let arm_a = c.a.split_once('/').map_or(c.a.as_str(), |(_, s)| s);
        writeln!(
            md,
            "| {claim} | {} − {} | {metric} | {} | {} | {} | {} | {w} | {} | {positive}/{negative}, {} | {} | {} |",
            c.a,
            c.b,
            t.pairs,
            median(t.a_median),
            median(t.b_median),
            t.estimate_text(d),
            p_text(t.p()),
            p_text(sign_p),
            p_text(holm_p),
            verdict(t, *metric, holm_p, arm_a)
        )?;
    }
    Ok(())
}

/// The metrics a report shows: the fixed ones, greedy evaluation where some run has it, and every
/// threshold of any cell.
fn shown_metrics(experiment: &ExperimentConfig, cells: &Cells) -> Vec<Metric> {
    let mut metrics = vec![Metric::MeanReturn, Metric::Last100, Metric::PeakReturn, Metric::PeakEpisode];
    if cells.iter().flatten().flat_map(|s| &s.seeds).any(|r| r.metrics.eval_return.is_some()) {
        metrics.push(Metric::EvalReturn);
    }
    for cell in &experiment.cells {
        for &t in &cell.thresholds {
            if !metrics.contains(&Metric::EpisodesTo(t)) {
                metrics.push(Metric::EpisodesTo(t));
            }
        }
    }
    metrics
}

/// Every comparison of the family on every metric: the HL estimate and the unadjusted p, as context.
pub(super) fn every_metric_table(
    md: &mut String,
    experiment: &ExperimentConfig,
    cells: &Cells,
    comparisons: &[Comparison],
) -> Result<()> {
    let metrics = shown_metrics(experiment, cells);
    writeln!(md, "\n### Every metric (context, not tested: p unadjusted)\n")?;
    writeln!(md, "HL estimate of a − b, and the exact Wilcoxon p before any adjustment.\n")?;
    let names: Vec<String> = metrics.iter().map(Metric::to_string).collect();
    writeln!(md, "| a − b | {} |", names.join(" | "))?;
    writeln!(md, "|---|{}", "---|".repeat(metrics.len()))?;
    for c in comparisons {
        let (Some(a), Some(b)) = (arm(experiment, cells, &c.a), arm(experiment, cells, &c.b)) else { continue };
        let entries: Vec<String> = metrics
            .iter()
            .map(|&m| {
                let t = Test::of(&pairs(a, b, m));
                match t.hl {
                    Some(hl) => format!("{:+.d$} (p {})", hl.estimate, p_text(t.p()), d = digits(m)),
                    None => "–".into(),
                }
            })
            .collect();
        writeln!(md, "| {} − {} | {} |", c.a, c.b, entries.join(" | "))?;
    }
    Ok(())
}

/// Every arm's measures over its complete seeds: median [IQR].
pub(super) fn metrics_section(md: &mut String, experiment: &ExperimentConfig, cells: &Cells) -> Result<()> {
    let metrics: Vec<Metric> = shown_metrics(experiment, cells)
        .into_iter()
        .filter(|m| *m != Metric::PeakReturn && *m != Metric::PeakEpisode)
        .collect();
    writeln!(md, "\n## Measures per arm\n")?;
    writeln!(
        md,
        "Median [IQR] over the complete seeds. *Mean return over the budget* is the area under the learning \
         curve divided by its length; *last greedy evaluation* is the mean return of the last evaluation \
         episodes played without exploration; an episode count to a threshold counts a run that never got \
         there as one past its end, and says how many did not.\n"
    )?;
    let names: Vec<String> = metrics.iter().map(Metric::to_string).collect();
    writeln!(md, "| Arm | Seeds | {} |", names.join(" | "))?;
    writeln!(md, "|---|---|{}", "---|".repeat(metrics.len()))?;
    for (cell, strategies) in experiment.cells.iter().zip(cells) {
        for s in strategies {
            let entries: Vec<String> = metrics
                .iter()
                .map(|&m| {
                    let values: Vec<f64> = s.seeds.iter().filter_map(|r| r.metrics.value(m)).collect();
                    let text = spread_text(&values, digits(m));
                    let Metric::EpisodesTo(t) = m else { return text };
                    match s.seeds.iter().filter(|r| r.metrics.never_reached(t)).count() {
                        0 => text,
                        never => format!("{text} ({never} never)"),
                    }
                })
                .collect();
            writeln!(md, "| {}/{} | {} | {} |", cell.label, s.strategy, s.seeds.len(), entries.join(" | "))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_family_compares_the_declared_anchor_with_every_other_strategy_of_its_cell() {
        let file = |anchor: &str| {
            format!(
                "seeds = [1]\n{anchor}[[cells]]\nlabel = \"c\"\nconfig = \"x.toml\"\n\
                 strategies = [\"none\", \"sum\", \"select\", \"bipars\"]\n"
            )
        };
        let arms = |text: &str| -> Vec<(String, String)> {
            family(&ExperimentConfig::from_toml(text).unwrap()).into_iter().map(|c| (c.a, c.b)).collect()
        };
        let pair = |a: &str, b: &str| (format!("c/{a}"), format!("c/{b}"));
        assert_eq!(arms(&file("")), [pair("select", "none"), pair("select", "sum"), pair("select", "bipars")]);
        let bipars = arms(&file("anchor = \"bipars\"\n"));
        assert_eq!(bipars, [pair("bipars", "none"), pair("bipars", "sum"), pair("bipars", "select")]);
        let error = ExperimentConfig::from_toml(&file("anchor = \"selekt\"\n")).unwrap_err().to_string();
        assert!(error.contains("anchor \"selekt\" is not a strategy"), "{error}");
    }
}
