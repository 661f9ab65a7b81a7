//! The learner without transport: replay table, agent and sampling generator, fed transitions from anywhere
//! (the in-process [`crate::Trainer`] or the gRPC service) and stepped one update at a time. It also
//! keeps the per-episode statistics both paths write to `episodes.csv`, so a run folder reads the same
//! whichever command made it.

use std::collections::BTreeMap;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rewardmux_actor::config::RunConfig;
use rewardmux_actor::policy::PolicyShape;
use rewardmux_actor::{EpisodeEnd, Transitions, VariableSource};
use rewardmux_envs::Space;
use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::replay::{ReplayBuffer, StagedBatch, TransitionShape};
use crate::run_dir::{EpisodeRecord, RunWriter, UpdateRecord};
use crate::table::{Pace, Table};
use crate::{Agent, LearnError, UpdateMetrics};

/// What a run has seen: environment steps, finished episodes and their returns (checkpointed). The
/// [`Learner`] owns it, in one process (`Trainer`) and in the learner service alike; the service's status
/// reads a copy the learner thread brings up to date ([`Progress::update_copy`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Environment steps (transitions produced, including dropped ones).
    pub env_steps: u64,
    /// Finished episodes.
    pub episodes: u64,
    /// Their returns in the environment's reward, in order.
    pub returns: Vec<f64>,
}

impl Progress {
    /// Brings `copy`, an earlier copy of this progress, up to date: the counts, and the returns it
    /// lacks appended (not the whole list again: a long run holds many).
    pub fn update_copy(&self, copy: &mut Progress) {
        copy.env_steps = self.env_steps;
        copy.episodes = self.episodes;
        // Returns only grow within a run; a copy longer than this one is made anew.
        if copy.returns.len() > self.returns.len() {
            copy.returns.clear();
        }
        copy.returns.extend_from_slice(&self.returns[copy.returns.len()..]);
    }
}

/// Shaping and selection since the last finished episode, and selection over the whole run.
#[derive(Debug, Default)]
struct EpisodeStats {
    shaping_sum: f64,
    shaping_count: u64,
    selection: Vec<u64>,
    selection_total: Vec<u64>,
}

/// The share of each count in their total (all zero when there is none).
pub fn fractions(counts: &[u64]) -> Vec<f64> {
    let total: u64 = counts.iter().sum();
    counts.iter().map(|&c| if total > 0 { c as f64 / total as f64 } else { 0.0 }).collect()
}

/// Replay table, agent, and the generator that samples minibatches.
pub struct Learner {
    agent: Agent,
    table: Table,
    rng: ChaCha8Rng,
    batch_size: usize,
    staged: StagedBatch,
    indices: Vec<usize>,
    stats: EpisodeStats,
    progress: Progress,
}

impl std::fmt::Debug for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner").field("agent", &self.agent).field("replay_len", &self.table.replay().len()).finish()
    }
}

/// How often an update leaves rows in the run folder (from `[train]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UpdateLogs {
    /// Updates between two rows of `updates.jsonl`.
    pub metrics_interval: u64,
    /// Updates between two logged batches of `selection.csv` (0: none).
    pub selection_log_every: u64,
}

impl UpdateLogs {
    /// The cadences `train` sets.
    pub fn of(train: &rewardmux_actor::config::TrainConfig) -> Self {
        Self { metrics_interval: train.metrics_interval, selection_log_every: train.selection_log_every }
    }
}

/// What one update reports.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateOutcome {
    /// Losses and selector quality, when asked for.
    pub metrics: Option<UpdateMetrics>,
    /// Sum of the shaping rewards F applied to the minibatch.
    pub shaping_sum: f64,
    /// Minibatch size.
    pub batch_size: usize,
}

impl Learner {
    /// Builds the agent and an empty replay table paced by `pace` for `config` on `obs_dim` observations
    /// and `action_space`. Fails on a `[strategy]` that does not parse or fit.
    pub fn new(
        config: &RunConfig,
        obs_dim: usize,
        action_space: &Space,
        num_signals: usize,
        pace: Pace,
    ) -> Result<Self, LearnError> {
        let seed = config.train.seed;
        let mut agent = Agent::new(config, obs_dim, action_space, num_signals, seed)?;
        let (capacity, batch_size) = (agent.settings().replay_capacity(), agent.settings().batch_size());
        let shape = TransitionShape { obs_dim, action_dim: action_space.flat_dim(), num_signals };
        let agent_counts = agent.take_selection_counts();
        Ok(Self {
            agent,
            table: Table::new(ReplayBuffer::new(shape, capacity), &config.train, pace)?,
            // A stream apart from the parameter initialisation's and the actors'.
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5a3b_1e00),
            batch_size,
            staged: StagedBatch::default(),
            indices: Vec::new(),
            // A strategy that chooses reports a (zero) share per signal from the first episode on.
            stats: EpisodeStats {
                selection: agent_counts.clone(),
                selection_total: agent_counts,
                ..Default::default()
            },
            progress: Progress::default(),
        })
    }

    /// The agent.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    /// Mutable access to the agent (loading trained networks).
    pub fn agent_mut(&mut self) -> &mut Agent {
        &mut self.agent
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        self.table.replay()
    }

    /// The replay table and its rate limiter.
    pub fn table(&self) -> &Table {
        &self.table
    }

    /// The policy network's shape.
    pub fn policy_shape(&self) -> &PolicyShape {
        self.agent.policy_shape()
    }

    /// Stores transitions in the replay table.
    pub fn insert(&mut self, transitions: &Transitions<'_>) {
        self.table.insert(transitions);
    }

    /// The run's progress.
    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// Sets the progress a checkpoint held.
    pub fn restore_progress(&mut self, progress: Progress) {
        self.progress = progress;
    }

    /// Counts `steps` more environment steps (the transitions produced, whether or not they were kept);
    /// returns the updates they pay for in lockstep (see [`Table::pay`]).
    #[must_use = "in lockstep, the steps' updates are due now"]
    pub fn count_steps(&mut self, steps: u64) -> usize {
        self.progress.env_steps += steps;
        self.table.pay(steps as usize)
    }

    /// Counts the episodes that ended together (in one step of the trainer, in one batch of a worker)
    /// into the progress and makes their `episodes.csv` rows. Their `mean_shaping` and selection shares
    /// are those of the updates since the previous episodes ended (0 before the first update): every
    /// row of the group carries them, then they start over.
    pub fn finish_episodes(&mut self, ends: &[EpisodeEnd], worker: u32) -> Vec<EpisodeRecord> {
        let (stats, progress) = (&mut self.stats, &mut self.progress);
        let mean_shaping = if stats.shaping_count > 0 { stats.shaping_sum / stats.shaping_count as f64 } else { 0.0 };
        let selection = fractions(&stats.selection);
        let records = ends
            .iter()
            .map(|end| {
                progress.episodes += 1;
                progress.returns.push(end.env_return);
                EpisodeRecord {
                    episode: progress.episodes,
                    env_steps: progress.env_steps,
                    updates: self.agent.updates(),
                    env_return: end.env_return,
                    length: end.length,
                    mean_shaping,
                    exploration: end.exploration,
                    worker,
                    weights_version: end.weights_version,
                    selection: selection.clone(),
                }
            })
            .collect();
        // These episodes' returns, just pushed.
        self.agent.observe_returns(&progress.returns[progress.returns.len() - ends.len()..]);
        if !ends.is_empty() {
            stats.shaping_sum = 0.0;
            stats.shaping_count = 0;
            stats.selection.fill(0);
        }
        records
    }

    /// Share of trained transitions for which each signal was chosen, over the whole run (strategies
    /// that choose one signal per transition; empty otherwise).
    pub fn selection_fractions(&self) -> Vec<f64> {
        fractions(&self.stats.selection_total)
    }

    /// Whether replay holds enough transitions to learn (`learning_starts`).
    pub fn ready(&self) -> bool {
        self.table.ready()
    }

    /// Samples a minibatch uniformly, stages it and takes one gradient step.
    pub fn update(&mut self, want_metrics: bool) -> UpdateOutcome {
        let spec = self.agent.stage_spec();
        self.table.sample(&mut self.rng, self.batch_size, &spec, &mut self.indices, &mut self.staged);
        let (metrics, shaping_sum) = self.agent.update(&self.staged, want_metrics);
        let stats = &mut self.stats;
        stats.shaping_sum += shaping_sum;
        stats.shaping_count += self.batch_size as u64;
        let counts = self.agent.take_selection_counts();
        for totals in [&mut stats.selection, &mut stats.selection_total] {
            totals.resize(counts.len(), 0);
            for (total, c) in totals.iter_mut().zip(&counts) {
                *total += c;
            }
        }
        UpdateOutcome { metrics, shaping_sum, batch_size: self.batch_size }
    }

    /// One update, and every `logs.metrics_interval` updates its row of update metrics into `writer`
    /// (at `env_steps`), every `logs.selection_log_every` its selector's per-transition rows: the
    /// bookkeeping the in-process trainer and the learner service share.
    pub fn update_recorded(
        &mut self,
        logs: UpdateLogs,
        env_steps: u64,
        writer: Option<&mut RunWriter>,
    ) -> Result<UpdateOutcome, LearnError> {
        let due = (self.agent.updates() + 1).is_multiple_of(logs.metrics_interval.max(1));
        let outcome = self.update(writer.is_some() && due);
        let Some(writer) = writer else { return Ok(outcome) };
        let update = self.agent.updates();
        if let Some(metrics) = outcome.metrics {
            writer.update(&UpdateRecord { update, env_steps, metrics })?;
        }
        let every = logs.selection_log_every;
        if let Some(extras) = self.agent.last_selection().filter(|_| every > 0 && update.is_multiple_of(every)) {
            writer.selection(update, &extras)?;
        }
        Ok(outcome)
    }

    /// Writes `agent.safetensors`, `replay.safetensors` and the sampler state into `dir` (which exists).
    /// Tensors are named so that PyTorch's `safetensors.torch.load_file` reads them (`q.0.weight`, …).
    pub fn save(&self, dir: &Path) -> Result<(), LearnError> {
        if !self.agent.all_finite() {
            return Err(LearnError::Checkpoint("a parameter is not finite: nothing is checkpointed".into()));
        }
        Tensor::write_safetensors(&self.agent.named_tensors(), dir.join("agent.safetensors"))?;
        let (columns, terminated) = self.table.replay().columns();
        let mut replay: Vec<(String, Tensor)> =
            columns.iter().map(|(n, v)| (n.to_string(), Tensor::from_slice(v))).collect();
        replay.push(("terminated".into(), Tensor::from_slice(terminated)));
        let (cursor, len, inserted) = self.table.replay().counters();
        replay.push(("counters".into(), Tensor::from_slice(&[cursor as i64, len as i64, inserted as i64])));
        Tensor::write_safetensors(&replay, dir.join("replay.safetensors"))?;
        std::fs::write(dir.join("sampler.json"), serde_json::to_vec(&self.rng)?)?;
        Ok(())
    }

    /// Restores what [`Learner::save`] wrote into `dir`.
    pub fn load(&mut self, dir: &Path) -> Result<(), LearnError> {
        let read = |file: &str| -> Result<BTreeMap<String, Tensor>, LearnError> {
            Ok(Tensor::read_safetensors(dir.join(file))?.into_iter().collect())
        };
        self.agent.load_named(&read("agent.safetensors")?)?;
        let replay = read("replay.safetensors")?;
        let missing = |name: &str| LearnError::Checkpoint(format!("replay lacks {name}"));
        let counters = Vec::<i64>::try_from(replay.get("counters").ok_or_else(|| missing("counters"))?)?;
        let terminated = Vec::<u8>::try_from(replay.get("terminated").ok_or_else(|| missing("terminated"))?)?;
        let restored = ReplayBuffer::from_columns(
            self.table.replay().shape(),
            self.table.replay().capacity(),
            |name, expected| {
                let v = Vec::<f32>::try_from(replay.get(name).ok_or_else(|| missing(name))?)?;
                if v.len() != expected {
                    let reason = format!("replay {name} has {} values, expected {expected}", v.len());
                    return Err(LearnError::Checkpoint(reason));
                }
                Ok(v)
            },
            terminated,
            (counters[0] as usize, counters[1] as usize, counters[2] as u64),
        )?;
        self.table.restore_replay(restored);
        self.rng = serde_json::from_slice(&std::fs::read(dir.join("sampler.json"))?)?;
        Ok(())
    }
}

/// In one process the agent is the variable source: its version is the update count.
impl VariableSource for Learner {
    fn refresh(&mut self, version: &mut u64, params: &mut Vec<f32>) -> bool {
        let updates = self.agent.updates();
        let newer = *version != updates;
        if newer {
            self.agent.policy_weights(params);
            *version = updates;
        }
        newer
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episodes_that_end_together_share_the_selection_of_the_updates_before_them() {
        crate::threads::init_torch_threads(Default::default());
        let config = RunConfig::from_toml(
            "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\nhidden = [8]\n\
             [strategy]\nkind = \"random\"\n[train]\nlearning_starts = 64",
        )
        .unwrap();
        let mut learner = Learner::new(&config, 4, &Space::Discrete { n: 2 }, 2, Pace::Lockstep).unwrap();
        let rows = 64;
        let obs: Vec<f32> = (0..rows * 4).map(|i| (i % 7) as f32 * 0.01).collect();
        learner.insert(&Transitions {
            obs: &obs,
            action: &vec![0.0; rows],
            reward: &vec![1.0; rows],
            next_obs: &obs,
            terminated: &vec![false; rows],
            truncated: &vec![false; rows],
            phi: &vec![0.5; rows * 2],
            next_phi: &vec![0.25; rows * 2],
        });
        let end = EpisodeEnd { env_return: 10.0, length: 10, exploration: 0.1, weights_version: 1, copy: 0 };
        let before = learner.finish_episodes(&[end], 0);
        assert_eq!(before[0].selection, vec![0.0, 0.0], "no update yet");
        for _ in 0..3 {
            learner.update(false);
        }
        let together = learner.finish_episodes(&[end, end, end], 0);
        let shares = &together[0].selection;
        assert!((shares.iter().sum::<f64>() - 1.0).abs() < 1e-12 && shares.iter().all(|&s| s > 0.0), "{shares:?}");
        assert!(together.iter().all(|r| &r.selection == shares && r.mean_shaping == together[0].mean_shaping));
        assert_ne!(together[0].mean_shaping, 0.0);
        assert_eq!(learner.finish_episodes(&[end], 0)[0].selection, vec![0.0, 0.0], "they start over");
        assert_eq!(learner.progress().episodes, 5);
        let mut copy = Progress { env_steps: 0, episodes: 0, returns: vec![10.0, 10.0] };
        learner.progress().update_copy(&mut copy);
        assert_eq!(&copy, learner.progress(), "the copy's missing returns are appended");
    }
}
