//! The report of an experiment that declares its hypotheses (`role`, `test`, `margin`, `gates` in its
//! `[[comparisons]]`; `crate::hypothesis`): the gates first, one-sided at 0.05 and not
//! adjusted; then the confirmatory family, Holm-adjusted over the family alone, each claim untestable
//! where a gate it names failed; then the secondary comparisons, unadjusted and labelled so.

use std::fmt::Write as _;

use crate::config::Comparison;
use crate::hypothesis::{Hypothesis, Role};
use crate::stats::holm;
use rewardmux_learn::metrics::Metric;

use super::compare::{ALPHA, Test, Tested, digits, p_text};
use crate::Result;

/// The p of a comparison's declared hypothesis; 1 when no shifted difference is non-zero.
fn declared_p(c: &Comparison, metric: Metric, t: &Test) -> f64 {
    c.test.p(&t.differences, c.margin.unwrap_or(0.0), metric.lower_is_better()).unwrap_or(1.0)
}

fn hypothesis_text(c: &Comparison) -> String {
    match c.test {
        Hypothesis::Difference => "a ≠ b (two-sided)".into(),
        Hypothesis::Greater => "a > b".into(),
        Hypothesis::Less => "a < b".into(),
        Hypothesis::NonInferior => format!("a non-inferior to b, margin {}", c.margin.unwrap_or(0.0)),
        Hypothesis::Equivalent => format!("|a − b| < {} (TOST)", c.margin.unwrap_or(0.0)),
    }
}

/// One table of comparisons: `p` is each row's declared p, `reported` the p its verdict reads (Holm's
/// for the family, the same for the others), `verdict` the last column.
fn table(md: &mut String, rows: &[&Tested], reported: &[f64], verdict: impl Fn(&Tested, f64) -> String) -> Result<()> {
    writeln!(
        md,
        "| Claim | a − b | Metric | H₁ | Seeds | a: median | b: median | HL [95 % CI] | p | Reported p | Verdict |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|")?;
    for (row, &reported) in rows.iter().zip(reported) {
        let (c, metric, t) = row;
        let d = digits(*metric);
        let median = |m: Option<f64>| m.map_or("–".into(), |m| format!("{m:.d$}"));
        let claim = c.id.as_ref().map_or(c.claim.clone(), |id| format!("[{id}] {}", c.claim).trim_end().to_owned());
        writeln!(
            md,
            "| {claim} | {} − {} | {metric} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.a,
            c.b,
            hypothesis_text(c),
            t.pairs,
            median(t.a_median),
            median(t.b_median),
            t.estimate_text(d),
            p_text(declared_p(c, *metric, t)),
            p_text(reported),
            verdict(row, reported)
        )?;
    }
    Ok(())
}

fn shown_or_not(c: &Comparison, p: f64) -> String {
    let a = c.a.split_once('/').map_or(c.a.as_str(), |(_, s)| s);
    let shown = c.test.shown(a, c.margin.unwrap_or(0.0));
    if p < ALPHA { format!("**{shown}**") } else { format!("not shown: {shown}") }
}

/// The gates, the family and the secondary comparisons of a declared experiment.
pub(super) fn declared_sections(md: &mut String, tested: &[Tested]) -> Result<()> {
    let of_role = |role: Role| tested.iter().filter(move |(c, _, _)| c.role == role).collect::<Vec<_>>();
    let (gates, family, secondary) = (of_role(Role::Gate), of_role(Role::Family), of_role(Role::Secondary));
    let p_of = |rows: &[&Tested]| rows.iter().map(|(c, m, t)| declared_p(c, *m, t)).collect::<Vec<f64>>();
    writeln!(md, "\n## Declared tests\n")?;
    writeln!(
        md,
        "Declared in the experiment file before its runs. Each row is arm a minus arm b over the seeds both \
         completed, on the row's metric; *H₁* is what the row tests; *p* is the exact Wilcoxon signed-rank \
         p of that hypothesis (one-sided for >, <, non-inferiority; the larger of the two one-sided p's for \
         equivalence; the margin shifts the differences before ranking); *HL*: the Hodges–Lehmann estimate \
         with its distribution-free 95 % interval.\n"
    )?;
    let gate_p = p_of(&gates);
    let failed: Vec<&str> =
        gates.iter().zip(&gate_p).filter(|(_, p)| **p >= ALPHA).filter_map(|((c, _, _), _)| c.id.as_deref()).collect();
    if !gates.is_empty() {
        writeln!(md, "### Gates (one-sided, 0.05, not adjusted)\n")?;
        table(md, &gates, &gate_p, |_, p| if p < ALPHA { "**pass**".into() } else { "fail".into() })?;
    }
    let gated = |c: &Comparison, verdict: String| match c.gates.iter().find(|g| failed.contains(&g.as_str())) {
        Some(gate) => format!("untestable: gate {gate} failed"),
        None => verdict,
    };
    if !family.is_empty() {
        let adjusted = holm(&p_of(&family));
        writeln!(md, "\n### The confirmatory family ({} comparisons, Holm over these alone)\n", family.len())?;
        table(md, &family, &adjusted, |(c, _, _), p| gated(c, shown_or_not(c, p)))?;
    }
    if !secondary.is_empty() {
        writeln!(md, "\n### Secondary (unadjusted: context, not claims)\n")?;
        table(md, &secondary, &p_of(&secondary), |(c, _, _), p| {
            gated(c, format!("{} (unadjusted)", shown_or_not(c, p)))
        })?;
    }
    Ok(())
}
