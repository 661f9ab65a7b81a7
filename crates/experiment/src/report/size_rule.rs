//! The size rule, the null every selector map is set beside: "pick the signal with the larger |ΔΦ|".
//!
//! Eq. 6 divides each signal's distance to δ by |ΔΦᵢ| + c, which favours the larger difference whatever
//! its sign, so a selector trained by it can look as if it found the right signal where it only found
//! the larger one. At every state of a map this gives the signal the rule picks for the same
//! transition the selector is drawn at (s, the greedy action, the environment's own s′), and, over a
//! cell's seeds, how far the selector's map agrees with the rule beyond what two maps with the same
//! shares would agree on by chance.

use crate::stats::{hodges_lehmann, wilcoxon};
use rewardmux_actor::policy::{Actor, Exploration};
use rewardmux_actor::{RunConfig, acting_rng};
use rewardmux_envs::{Env, TimeLimit, potential_difference};
use rewardmux_learn::Trainer;
use rewardmux_learn::strategy::StrategyConfig;

use super::results::spread_text;
use crate::Result;

/// The signal of the larger |γφᵢ(s′) − φᵢ(s)| at each of `states`, `None` where the largest is shared
/// (φ_B = −φ_A ties everywhere: the rule predicts nothing there): s set as the
/// simulator state, the greedy action of the trained policy, s′ the environment's step from there, and
/// φ(s′) taken at a terminal s′ as the run's `potential.terminal` takes it. γ is the strategy's
/// [`StrategyConfig::size_rule_discount`] (1 for Eq. 6's printed denominator, which weighs the
/// undiscounted difference). The scale λ multiplies every signal alike and cannot change the choice.
pub(super) fn size_rule_choices(
    config: &RunConfig,
    strategy: &StrategyConfig,
    trainer: &Trainer,
    env: &mut TimeLimit,
    states: &[Vec<f64>],
) -> Result<Vec<Option<usize>>> {
    let signals = config.signal_set()?;
    let agent = trainer.agent();
    let mut params = Vec::new();
    agent.policy_weights(&mut params);
    let mut actor = Actor::new(agent.policy_shape().clone(), params, Exploration::Greedy);
    // Greedy acting draws nothing; the generator is only what `act` takes.
    let mut rng = acting_rng(0);
    let spec = agent.stage_spec();
    let discount = strategy.size_rule_discount(spec.gamma);
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    let mut features = vec![0.0f64; env.spec().features.len()];
    let (mut phi, mut next) = (vec![0.0f32; signals.len()], vec![0.0f32; signals.len()]);
    let mut action = vec![0.0f32; actor.action_width()];
    let mut choices = Vec::with_capacity(states.len());
    for state in states {
        env.set_state(state, &mut obs)?;
        env.features(&mut features);
        signals.evaluate(&features, &mut phi);
        actor.act(&obs, &mut action, &mut rng);
        let step = env.step(&action, &mut obs);
        env.features(&mut features);
        signals.evaluate(&features, &mut next);
        let zero_next = step.terminated && spec.zero_terminal_potential;
        let sizes = phi.iter().zip(&next).map(|(&p, &q)| potential_difference(p, q, discount, zero_next).abs());
        choices.push(unique_largest(sizes));
    }
    Ok(choices)
}

/// The index of the largest value, `None` when another value equals it.
fn unique_largest(values: impl Iterator<Item = f32>) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    let mut tied = false;
    for (k, v) in values.enumerate() {
        match best {
            Some((_, b)) if v == b => tied = true,
            Some((_, b)) if v < b => {}
            _ => (best, tied) = (Some((k, v)), false),
        }
    }
    best.filter(|_| !tied).map(|(k, _)| k)
}

/// How one map agrees with the size rule's map of the same states, over the states where the rule
/// predicts a signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Agreement {
    /// Share of those states where the selector picks what the rule picks.
    pub observed: f64,
    /// The share two independent maps with these two maps' shares per signal agree on: Σₖ pₖ·qₖ.
    pub chance: f64,
    /// Share of all states where the rule predicts a signal (no tie).
    pub predicted: f64,
}

impl Agreement {
    /// The agreement of `selector` and `rule` (one entry per state each) over `n` signals.
    pub fn of(selector: &[usize], rule: &[Option<usize>], n: usize) -> Self {
        let pairs: Vec<(usize, usize)> = selector.iter().zip(rule).filter_map(|(&a, b)| b.map(|b| (a, b))).collect();
        let states = pairs.len().max(1) as f64;
        let observed = pairs.iter().filter(|(a, b)| a == b).count() as f64 / states;
        let share = |pick: fn(&(usize, usize)) -> usize, k: usize| {
            pairs.iter().filter(|p| pick(p) == k).count() as f64 / states
        };
        let chance = (0..n).map(|k| share(|p| p.0, k) * share(|p| p.1, k)).sum();
        Self { observed, chance, predicted: pairs.len() as f64 / selector.len().max(1) as f64 }
    }
}

/// A cell's agreement with the size rule in one sentence: its median and IQR over the seeds against
/// chance's, then the declared per-cell test of "the selector follows the size rule", the exact
/// two-sided Wilcoxon signed-rank test over the seeds of observed − chance agreement, with its
/// Hodges–Lehmann estimate and 95 % interval. Unadjusted: one descriptive test per cell, beside the map
/// it describes.
pub(super) fn agreement_verdict(agreements: &[Agreement]) -> String {
    if agreements.iter().all(|a| a.predicted == 0.0) {
        return "The size rule predicts nothing here: every state's largest |ΔΦ| is shared by two signals.".into();
    }
    let percent = |values: Vec<f64>| format!("{} %", spread_text(&values, 0));
    let observed = percent(agreements.iter().map(|a| 100.0 * a.observed).collect());
    let chance = percent(agreements.iter().map(|a| 100.0 * a.chance).collect());
    format!("Agreement with the size rule: median {observed} against {chance} by chance; {}.", excess_test(agreements))
}

/// The test of observed − chance agreement over the seeds, in words.
fn excess_test(agreements: &[Agreement]) -> String {
    let excess: Vec<f64> = agreements.iter().map(|a| a.observed - a.chance).collect();
    let seeds = excess.len();
    let Some(test) = wilcoxon(&excess) else {
        return format!(
            "observed − chance agreement is 0 in all {seeds} seeds (the size rule picks one signal on the whole \
             map, so agreement is that signal's share): no test"
        );
    };
    let estimate = hodges_lehmann(&excess, 0.95).map_or(String::new(), |hl| {
        let interval =
            hl.interval.map_or(String::new(), |(low, high)| format!(" [{:+.1}, {:+.1}]", 100.0 * low, 100.0 * high));
        format!(", HL {:+.1}{interval} points", 100.0 * hl.estimate)
    });
    let verdict = match (test.p < 0.05, excess.iter().sum::<f64>() > 0.0) {
        (true, true) => "**follows the size rule** beyond chance",
        (true, false) => "**goes against the size rule** beyond chance",
        (false, _) => "not shown to follow or oppose the size rule",
    };
    format!(
        "observed − chance agreement over {seeds} seeds: exact Wilcoxon signed-rank, two-sided, p = {}{estimate}: \
         {verdict}",
        p_text(test.p)
    )
}

/// A p-value as the report prints them.
fn p_text(p: f64) -> String {
    if p < 0.001 { format!("{p:.1e}") } else { format!("{p:.4}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_counts_matches_and_the_chance_of_independent_maps() {
        let selector = [0, 0, 1, 1, 0];
        let rule = [Some(0), Some(1), Some(1), Some(1), None];
        let a = Agreement::of(&selector, &rule, 2);
        assert_eq!((a.observed, a.predicted), (0.75, 0.8), "the tied state counts for neither");
        // Shares ½, ½ against ¼, ¾: ½·¼ + ½·¾.
        assert_eq!(a.chance, 0.5);
        assert_eq!(unique_largest([1.0, 3.0, 2.0].into_iter()), Some(1));
        assert_eq!(unique_largest([1.0, 3.0, 3.0, 2.0].into_iter()), None, "a shared largest predicts nothing");
        assert_eq!(unique_largest([3.0, 3.0, 4.0].into_iter()), Some(2), "a tie below the largest does not count");
    }

    #[test]
    fn the_verdict_names_the_direction_and_the_constant_rule() {
        let follows: Vec<Agreement> =
            (0..8).map(|k| Agreement { observed: 0.9 + 0.01 * k as f64, chance: 0.5, predicted: 1.0 }).collect();
        let text = agreement_verdict(&follows);
        assert!(text.contains("follows the size rule") && text.contains("p = 0.0078"), "{text}");
        let against: Vec<Agreement> =
            follows.iter().map(|a| Agreement { observed: 0.1, chance: a.observed, ..*a }).collect();
        assert!(agreement_verdict(&against).contains("goes against"), "{}", agreement_verdict(&against));
        let constant = [Agreement { observed: 0.8, chance: 0.8, predicted: 1.0 }; 5];
        assert!(agreement_verdict(&constant).contains("no test"));
        let tied = [Agreement { observed: 0.0, chance: 0.0, predicted: 0.0 }; 5];
        assert!(agreement_verdict(&tied).contains("predicts nothing"));
    }
}
