//! Declared hypotheses: what each comparison of an experiment tests, declared before its runs.
//!
//! A comparison is in the confirmatory **family** (Holm-adjusted over the family alone), a **gate** (a
//! one-sided manipulation check at 0.05, outside the family: a claim whose gates fail is untestable,
//! not refuted) or **secondary** (unadjusted, and labelled so). Its test is a two-sided difference (the
//! default), a one-sided one (`greater`, `less`), **non-inferiority** within a margin (in the metric's
//! better direction), or **equivalence** within ±margin by two one-sided tests (TOST), never read off a
//! "no difference". Every p is the exact Wilcoxon signed-rank test's over the seed-paired differences.

use serde::{Deserialize, Serialize};

use crate::stats::{Tail, wilcoxon_tail};

/// Where a comparison stands in the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Confirmatory: Holm-adjusted over every family comparison together.
    #[default]
    Family,
    /// A manipulation check, one-sided at 0.05, not adjusted; the claims naming it need it to pass.
    Gate,
    /// Exploratory: unadjusted.
    Secondary,
}

/// The hypothesis tested about the per-seed differences d = a − b.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hypothesis {
    /// Two-sided: the median of d is not zero.
    #[default]
    Difference,
    /// One-sided: the median of d is above zero.
    Greater,
    /// One-sided: the median of d is below zero.
    Less,
    /// a is no worse than b by more than the margin, in the metric's better direction.
    NonInferior,
    /// The median of d lies within ±margin (two one-sided tests; p is the larger).
    Equivalent,
}

impl Hypothesis {
    /// Whether the hypothesis needs a margin.
    pub fn needs_margin(self) -> bool {
        matches!(self, Hypothesis::NonInferior | Hypothesis::Equivalent)
    }

    /// Whether `margin` and `role` fit this hypothesis: a margin exactly where one is needed, positive;
    /// a gate one-sided.
    pub fn check(self, role: Role, margin: Option<f64>) -> Result<(), String> {
        match (self.needs_margin(), margin) {
            (true, None) => return Err(format!("{self:?} needs a margin")),
            (true, Some(m)) if !(m > 0.0 && m.is_finite()) => return Err("margin must be positive".into()),
            (false, Some(_)) => return Err("only non_inferior and equivalent take a margin".into()),
            _ => {}
        }
        if role == Role::Gate && !matches!(self, Hypothesis::Greater | Hypothesis::Less) {
            return Err("a gate is one-sided: test = \"greater\" or \"less\"".into());
        }
        Ok(())
    }

    /// The exact p of this hypothesis for `differences`, with `margin` where it needs one and
    /// `lower_is_better` saying which way the metric improves; `None` when every shifted difference is
    /// zero.
    pub fn p(self, differences: &[f64], margin: f64, lower_is_better: bool) -> Option<f64> {
        let shifted = |by: f64| differences.iter().map(|d| d + by).collect::<Vec<f64>>();
        match self {
            Hypothesis::Difference => crate::stats::wilcoxon(differences).map(|w| w.p),
            Hypothesis::Greater => wilcoxon_tail(differences, Tail::Greater),
            Hypothesis::Less => wilcoxon_tail(differences, Tail::Less),
            // Higher is better: H₀ median(d) ≤ −m against median(d + m) > 0; lower: median(d − m) < 0.
            Hypothesis::NonInferior if lower_is_better => wilcoxon_tail(&shifted(-margin), Tail::Less),
            Hypothesis::NonInferior => wilcoxon_tail(&shifted(margin), Tail::Greater),
            Hypothesis::Equivalent => {
                let above = wilcoxon_tail(&shifted(margin), Tail::Greater)?;
                let below = wilcoxon_tail(&shifted(-margin), Tail::Less)?;
                Some(above.max(below))
            }
        }
    }

    /// How the report says the hypothesis was shown (`a` the tested arm's strategy, `m` the margin).
    pub fn shown(self, a: &str, margin: f64) -> String {
        match self {
            Hypothesis::Difference => format!("{a} differs"),
            Hypothesis::Greater => format!("{a} greater"),
            Hypothesis::Less => format!("{a} less"),
            Hypothesis::NonInferior => format!("{a} non-inferior (margin {margin})"),
            Hypothesis::Equivalent => format!("{a} equivalent (±{margin})"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentConfig;

    #[test]
    fn an_experiment_refuses_declarations_that_do_not_fit_their_test() {
        let compared = |extra: &str| {
            "seeds = [1]\n[[cells]]\nlabel = \"a\"\nconfig = \"x.toml\"\nstrategies = [\"none\", \"sum\"]\n\
             [[comparisons]]\na = \"a/sum\"\nb = \"a/none\"\n"
                .to_owned()
                + extra
        };
        for (text, expected) in [
            (compared("test = \"non_inferior\""), "NonInferior needs a margin"),
            (compared("test = \"equivalent\"\nmargin = -1.0"), "margin must be positive"),
            (compared("margin = 1.0"), "only non_inferior and equivalent take a margin"),
            (compared("role = \"gate\""), "a gate is one-sided"),
            (compared("gates = [\"g\"]"), "no gate has id \"g\""),
        ] {
            let error = ExperimentConfig::from_toml(&text).unwrap_err().to_string();
            assert!(error.contains(expected), "{text}\n→ {error}");
        }
    }

    #[test]
    fn one_sided_tests_split_the_two_sided_p_and_margins_shift_the_differences() {
        let d = [3.0, 5.0, 2.0, 7.0, 4.0];
        // All five positive: one-sided p 1/32, the two-sided 1/16.
        assert_eq!(Hypothesis::Greater.p(&d, 0.0, false), Some(1.0 / 32.0));
        assert_eq!(Hypothesis::Less.p(&d, 0.0, false), Some(1.0));
        assert_eq!(Hypothesis::Difference.p(&d, 0.0, false), Some(1.0 / 16.0));
        // a a little worse than b everywhere is non-inferior within a margin larger than the loss.
        let worse = [-1.0, -2.0, -0.5, -1.5, -1.0];
        assert_eq!(Hypothesis::NonInferior.p(&worse, 3.0, false), Some(1.0 / 32.0));
        assert_eq!(Hypothesis::NonInferior.p(&worse, 0.25, false), Some(1.0));
        // Lower is better: more episodes by less than the margin is non-inferior.
        assert_eq!(Hypothesis::NonInferior.p(&[10.0, 20.0, 5.0, 15.0, 12.0], 50.0, true), Some(1.0 / 32.0));
        // Equivalence needs both one-sided tests: differences near zero pass, a shifted set fails.
        assert_eq!(Hypothesis::Equivalent.p(&[0.5, -0.5, 0.25, -0.25, 0.1], 1.0, false), Some(1.0 / 32.0));
        assert_eq!(Hypothesis::Equivalent.p(&[2.0, 2.5, 3.0, 2.2, 2.1], 1.0, false), Some(1.0));
    }
}
