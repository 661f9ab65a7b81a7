//! The learner's own episode accounting: it follows every environment copy of every registered worker
//! through the transitions it received (`env_index` says whose each is) and closes an episode at its
//! terminated or truncated transition. Before, it took returns and lengths from the worker's word: one
//! batch of 300 terminated transitions with 300 summaries of return 500 "solved" a run. A worker's
//! summary now carries only what the learner cannot know (its exploration level, the policy version)
//! and must agree with the learner's count: the length exactly, the return within f32 rounding (the
//! wire carries f32 rewards, the worker sums f64 ones; the worker's f64 return is kept, so a
//! distributed run's `episodes.csv` stays the in-process trainer's bit for bit). Every ending transition
//! has its summary, in order per copy; one marked `incomplete` (a transition of it was dropped for its
//! bounds, so the learner's count is short) is not counted.

use std::collections::VecDeque;

use rewardmux_actor::EpisodeEnd;
use rewardmux_proto::v1;

/// One copy's episode in progress, as far as the learner has received it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OpenEpisode {
    return_sum: f64,
    magnitude_sum: f64,
    length: u32,
}

/// The relative room given to a reported return: f32 rounds each reward by at most 2⁻²⁴ of it.
const RETURN_TOLERANCE: f64 = 1e-6;

/// The episodes `batch` closes, checked against its summaries, with `open` (one entry per copy of the
/// worker) advanced past it; on a refusal `open` is unchanged and the error says what disagrees.
pub fn close_episodes(batch: &v1::TransitionBatch, open: &mut [OpenEpisode]) -> Result<Vec<EpisodeEnd>, String> {
    let len = batch.len as usize;
    if batch.env_index.len() != len {
        if batch.env_index.is_empty() && len > 0 {
            return Err("this worker sends no env_index (a worker from before the learner counted episodes \
                        itself): upgrade it to this rewardmux version (the Rust worker) or reinstall \
                        python/ (the Python worker)"
                .into());
        }
        return Err(format!("env_index has {} values, expected {len}", batch.env_index.len()));
    }
    let copies = open.len();
    let mut reported: Vec<VecDeque<&v1::EpisodeSummary>> = vec![VecDeque::new(); copies];
    for (i, summary) in batch.episodes.iter().enumerate() {
        let k = summary.env_index as usize;
        reported
            .get_mut(k)
            .ok_or_else(|| format!("episode {i} names copy {k}; the worker has {copies}"))?
            .push_back(summary);
    }
    let mut next = open.to_vec();
    let mut ends = Vec::new();
    for t in 0..len {
        let k = batch.env_index[t] as usize;
        let episode =
            next.get_mut(k).ok_or_else(|| format!("transition {t} names copy {k}; the worker has {copies}"))?;
        let reward = f64::from(batch.reward[t]);
        episode.return_sum += reward;
        episode.magnitude_sum += reward.abs();
        episode.length += 1;
        if !(batch.terminated[t] || batch.truncated[t]) {
            continue;
        }
        let counted = std::mem::take(episode);
        let summary =
            reported[k].pop_front().ok_or_else(|| format!("the episode ending at transition {t} has no summary"))?;
        if !summary.incomplete {
            check_summary(summary, &counted, t)?;
            ends.push(EpisodeEnd {
                env_return: summary.env_return,
                length: counted.length,
                exploration: summary.exploration,
                weights_version: summary.weights_version,
                copy: k as u32,
            });
        }
    }
    if let Some((k, _)) = reported.iter().enumerate().find(|(_, left)| !left.is_empty()) {
        return Err(format!("a summary of copy {k} closes no episode that this batch's transitions end"));
    }
    open.copy_from_slice(&next);
    Ok(ends)
}

fn check_summary(summary: &v1::EpisodeSummary, counted: &OpenEpisode, t: usize) -> Result<(), String> {
    let room = RETURN_TOLERANCE * counted.magnitude_sum + 1e-9;
    if summary.length != counted.length || (summary.env_return - counted.return_sum).abs() > room {
        return Err(format!(
            "the episode ending at transition {t} has length {} and return {} by the transitions received; its \
             summary says {} and {}",
            counted.length, counted.return_sum, summary.length, summary.env_return
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` transitions of copies `0, 1, 0, 1, …`, reward 1, the last two ending their episodes.
    fn two_copies(n: usize) -> v1::TransitionBatch {
        let mut terminated = vec![false; n];
        terminated[n - 2..].fill(true);
        v1::TransitionBatch {
            len: n as u32,
            reward: vec![1.0; n],
            terminated,
            truncated: vec![false; n],
            env_index: (0..n as u32).map(|t| t % 2).collect(),
            ..Default::default()
        }
    }

    fn summary(copy: u32, length: u32, env_return: f64) -> v1::EpisodeSummary {
        v1::EpisodeSummary {
            env_return,
            length,
            weights_version: 1,
            exploration: 0.1,
            env_index: copy,
            incomplete: false,
        }
    }

    #[test]
    fn episodes_are_counted_across_batches_per_copy_and_a_false_summary_is_refused() {
        let mut open = vec![OpenEpisode::default(); 2];
        let mut first = two_copies(6);
        first.terminated = vec![false; 6];
        assert_eq!(close_episodes(&first, &mut open), Ok(vec![]), "three steps of each copy, no end");
        let mut second = two_copies(4);
        second.episodes = vec![summary(0, 5, 5.0), summary(1, 5, 5.0)];
        let ends = close_episodes(&second, &mut open).unwrap();
        assert_eq!(
            ends.iter().map(|e| (e.copy, e.length, e.env_return)).collect::<Vec<_>>(),
            [(0, 5, 5.0), (1, 5, 5.0)]
        );
        // What a hostile worker sent: short episodes claimed long and rewarding. Nothing changes.
        let before = open.clone();
        for (lie, says) in [(summary(0, 2, 500.0), "says 2 and 500"), (summary(0, 1_000_000, 2.0), "says 1000000")] {
            let mut batch = two_copies(4);
            batch.episodes = vec![lie, summary(1, 2, 2.0)];
            let refused = close_episodes(&batch, &mut open).unwrap_err();
            assert!(
                refused.contains("length 2 and return 2 by the transitions received") && refused.contains(says),
                "{refused}"
            );
            assert_eq!(open, before);
        }
        let mut orphan = two_copies(4);
        orphan.terminated = vec![false; 4];
        orphan.episodes = vec![summary(1, 3, 3.0)];
        assert!(close_episodes(&orphan, &mut open).unwrap_err().contains("closes no episode"));
        let mut silent = two_copies(4);
        silent.episodes = vec![summary(1, 2, 2.0)];
        assert!(close_episodes(&silent, &mut open).unwrap_err().contains("transition 2 has no summary"));
        let mut old = two_copies(4);
        old.env_index.clear();
        assert!(close_episodes(&old, &mut open).unwrap_err().contains("upgrade it"));
    }

    #[test]
    fn an_incomplete_episode_is_not_counted_and_rounding_is_allowed() {
        let mut open = vec![OpenEpisode::default(); 2];
        let mut batch = two_copies(4);
        batch.reward = vec![0.1; 4];
        // Copy 0's episode incomplete (the worker dropped one of its transitions); copy 1's return in f64.
        let incomplete = v1::EpisodeSummary { incomplete: true, ..summary(0, 0, 0.0) };
        batch.episodes = vec![incomplete, summary(1, 2, 0.1 + 0.1)];
        let ends = close_episodes(&batch, &mut open).unwrap();
        assert_eq!(ends.len(), 1);
        assert_eq!((ends[0].copy, ends[0].env_return), (1, 0.2), "the worker's f64 return is kept");
        assert_eq!(open, vec![OpenEpisode::default(); 2], "both episodes closed");
    }
}
