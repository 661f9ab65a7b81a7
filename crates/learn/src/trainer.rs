//! The single-process trainer: one config, one environment set, one agent, to a budget.
//!
//! The loop (Algorithm 1): act with the policy and exploration → step the environments → insert the
//! transitions (with φ(s), φ(s′)) into replay → `replay_ratio` updates per environment step once replay
//! holds `learning_starts` transitions → refresh the acting policy. Deterministic for a given seed:
//! one libtorch thread, every random draw from seeded generators.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rewardmux_envs::{Env, SignalSet, VecEnv};
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::learner::{Learner, latest_checkpoint, write_checkpoint};
use crate::metrics::{
    CONVERGENCE_WINDOW, Convergence, EpisodeRecord, RunWriter, UpdateRecord, convergence, first_reaching,
};
use crate::policy::{Actor, Exploration};
use crate::replay::{ReplayBuffer, TransitionColumns};
use crate::{Agent, LearnError};

/// Counters and generator state that, with the agent and replay, make a run resumable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TrainerState {
    env_steps: u64,
    episodes: u64,
    update_credit: f64,
    skipped_nonfinite: u64,
    rng: ChaCha8Rng,
    returns: Vec<f64>,
}

/// `trainer.json` of a checkpoint.
#[derive(Serialize, Deserialize)]
struct TrainerFile {
    state: TrainerState,
    exploration: Exploration,
}

/// What a finished (or interrupted) run measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Episodes finished.
    pub episodes: u64,
    /// Environment steps.
    pub env_steps: u64,
    /// Gradient updates.
    pub updates: u64,
    /// The paper's measure: the 50-episode moving average's first peak.
    pub convergence: Option<Convergence>,
    /// First episode whose moving average reached the threshold, if any.
    pub first_at_threshold: Option<usize>,
    /// Transitions not trained on because a φ was not finite.
    pub skipped_nonfinite: u64,
}

/// One run in one process.
pub struct Trainer {
    config: RunConfig,
    envs: VecEnv,
    learner: Learner,
    actor: Actor,
    state: TrainerState,
    actions: Vec<f32>,
    shaping_sum: f64,
    shaping_count: u64,
    signal_names: Vec<String>,
    writer: Option<RunWriter>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("env_steps", &self.state.env_steps)
            .field("episodes", &self.state.episodes)
            .finish()
    }
}

impl Trainer {
    /// Builds environments, agent and replay from a validated config.
    pub fn new(config: RunConfig) -> Result<Self, LearnError> {
        config.validate()?;
        let defs = config.signals.definitions()?;
        let signals = SignalSet::compile(&config.env.id, &defs)?;
        let signal_names: Vec<String> = signals.names().map(str::to_owned).collect();
        let seed = config.train.seed;
        let envs = VecEnv::new(&config.env, signals, config.train.num_envs, seed)?;
        let action_space = envs.first().action_space().clone();
        let learner = Learner::new(&config, envs.obs_dim(), &action_space, signal_names.len());
        let action_dim = action_space.flat_dim();
        let mut policy_params = Vec::new();
        learner.agent().policy_weights(&mut policy_params);
        let exploration = Exploration::of(&config.agent, config.train.num_envs, action_dim);
        let actor = Actor::new(learner.policy_shape().clone(), policy_params, exploration);
        Ok(Self {
            actions: vec![0.0; config.train.num_envs * action_dim],
            state: TrainerState {
                env_steps: 0,
                episodes: 0,
                update_credit: 0.0,
                skipped_nonfinite: 0,
                // The actors' stream, apart from the learner's sampling and the initialisation.
                rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_5eed),
                returns: Vec::new(),
            },
            config,
            envs,
            learner,
            actor,
            shaping_sum: 0.0,
            shaping_count: 0,
            signal_names,
            writer: None,
        })
    }

    /// Writes `episodes.csv` and `updates.jsonl` to `dir` from now on (appending when `append`).
    pub fn write_to(&mut self, dir: &Path, append: bool) -> Result<(), LearnError> {
        self.writer = Some(RunWriter::open(dir, &self.signal_names, append)?);
        Ok(())
    }

    /// The agent.
    pub fn agent(&self) -> &Agent {
        self.learner.agent()
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        self.learner.replay()
    }

    /// Returns of the finished episodes, in order.
    pub fn returns(&self) -> &[f64] {
        &self.state.returns
    }

    /// Names of the shaping signals, in the selector's output order.
    pub fn signal_names(&self) -> &[String] {
        &self.signal_names
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.envs.obs_dim()
    }

    /// Writes buffered metric rows to the run folder (before a checkpoint, so that the files hold at
    /// least what it holds).
    pub fn flush(&mut self) -> Result<(), LearnError> {
        if let Some(w) = &mut self.writer {
            w.flush()?;
        }
        Ok(())
    }

    /// Whether the budget is spent.
    pub fn done(&self) -> bool {
        self.config.train.budget.spent(self.state.episodes, self.state.env_steps)
    }

    /// Runs to the budget, calling `on_episode` for every finished episode.
    pub fn run(&mut self, mut on_episode: impl FnMut(&EpisodeRecord)) -> Result<RunSummary, LearnError> {
        while !self.done() {
            for record in self.step()? {
                on_episode(&record);
            }
        }
        self.flush()?;
        Ok(self.summary())
    }

    /// The measures so far.
    pub fn summary(&self) -> RunSummary {
        let threshold = self
            .config
            .train
            .return_threshold
            .or_else(|| rewardmux_envs::spec(&self.config.env.id).ok().and_then(|s| s.reward_threshold));
        RunSummary {
            episodes: self.state.episodes,
            env_steps: self.state.env_steps,
            updates: self.learner.agent().updates(),
            convergence: convergence(&self.state.returns, CONVERGENCE_WINDOW),
            first_at_threshold: threshold.and_then(|t| first_reaching(&self.state.returns, CONVERGENCE_WINDOW, t)),
            skipped_nonfinite: self.state.skipped_nonfinite,
        }
    }

    /// One step of every environment copy and the updates it pays for; returns finished episodes.
    pub fn step(&mut self) -> Result<Vec<EpisodeRecord>, LearnError> {
        self.actor.act(self.envs.obs(), &mut self.actions, &mut self.state.rng);
        let (n, copies) = (self.signal_names.len(), self.envs.len());
        let step = self.envs.step(&self.actions);
        let columns = TransitionColumns {
            obs: &step.obs,
            action: &self.actions,
            reward: &step.reward,
            next_obs: &step.next_obs,
            terminated: &step.terminated,
            phi: &step.phi,
            next_phi: &step.next_phi,
        };
        let shape = self.learner.replay().shape();
        for k in 0..copies {
            if step.phi_finite[k] {
                self.learner.insert(&columns.row(k, shape));
            } else {
                self.state.skipped_nonfinite += 1;
            }
        }
        let finished = step.finished.clone();
        self.state.env_steps += copies as u64;
        self.train_for_new_steps(copies)?;
        let mut records = Vec::with_capacity(finished.len());
        for (k, env_return, length) in finished {
            self.state.episodes += 1;
            self.state.returns.push(env_return);
            let exploration_level = self.actor.exploration.level();
            self.actor.end_episode(k);
            let counts = self.learner.agent_mut().take_selection_counts();
            let total: u64 = counts.iter().sum();
            let record = EpisodeRecord {
                episode: self.state.episodes,
                env_steps: self.state.env_steps,
                updates: self.learner.agent().updates(),
                env_return,
                length,
                mean_shaping: if self.shaping_count > 0 { self.shaping_sum / self.shaping_count as f64 } else { 0.0 },
                exploration: exploration_level,
                selection: counts.iter().map(|&c| if total > 0 { c as f64 / total as f64 } else { 0.0 }).collect(),
            };
            self.shaping_sum = 0.0;
            self.shaping_count = 0;
            if let Some(w) = &mut self.writer {
                w.episode(&record, n)?;
            }
            records.push(record);
        }
        Ok(records)
    }

    /// Adds `replay_ratio` updates per new environment step to the credit and spends it.
    fn train_for_new_steps(&mut self, new_steps: usize) -> Result<(), LearnError> {
        if !self.learner.ready() {
            return Ok(());
        }
        self.state.update_credit += self.config.train.replay_ratio * new_steps as f64;
        let mut updated = false;
        while self.state.update_credit >= 1.0 {
            self.state.update_credit -= 1.0;
            self.update()?;
            updated = true;
        }
        if updated {
            self.learner.agent().policy_weights(self.actor.params_mut());
        }
        Ok(())
    }

    fn update(&mut self) -> Result<(), LearnError> {
        let interval = self.config.train.metrics_interval.max(1);
        let want_metrics = self.writer.is_some() && (self.learner.agent().updates() + 1).is_multiple_of(interval);
        let outcome = self.learner.update(want_metrics);
        self.shaping_sum += outcome.shaping_sum;
        self.shaping_count += outcome.batch_size as u64;
        if let (Some(metrics), Some(w)) = (outcome.metrics, &mut self.writer) {
            let update = self.learner.agent().updates();
            w.update(&UpdateRecord { update, env_steps: self.state.env_steps, metrics })?;
        }
        Ok(())
    }

    /// Loads trained networks written by [`Agent::save_networks`] (for evaluation; counters and replay
    /// are not restored).
    pub fn load_networks(&mut self, path: &Path) -> Result<(), LearnError> {
        self.learner.agent_mut().load_networks(path).map_err(LearnError::Checkpoint)?;
        self.learner.agent().policy_weights(self.actor.params_mut());
        Ok(())
    }

    /// Writes a checkpoint (learner and trainer state) under `dir` (see [`write_checkpoint`]).
    pub fn save_checkpoint(&self, dir: &Path) -> Result<PathBuf, LearnError> {
        write_checkpoint(dir, self.learner.agent().updates(), |tmp| {
            self.learner.save(tmp)?;
            let file = TrainerFile { state: self.state.clone(), exploration: self.actor.exploration.clone() };
            std::fs::write(tmp.join("trainer.json"), serde_json::to_vec(&file)?)?;
            Ok(())
        })
    }

    /// Restores the checkpoint `dir/latest` points at. Episodes in progress are not saved: every
    /// environment copy starts a fresh episode.
    pub fn load_checkpoint(&mut self, dir: &Path) -> Result<(), LearnError> {
        let folder = latest_checkpoint(dir)?;
        self.learner.load(&folder)?;
        let file: TrainerFile = serde_json::from_slice(&std::fs::read(folder.join("trainer.json"))?)?;
        self.state = file.state;
        self.actor.exploration = file.exploration;
        self.learner.agent().policy_weights(self.actor.params_mut());
        Ok(())
    }
}
