//! The single-process trainer: one config, one environment set, one agent, to a budget.
//!
//! The loop (Algorithm 1): act with the policy and exploration → step the environments → insert the
//! transitions (with φ(s), φ(s′)) into replay → `replay_ratio` updates per environment step once replay
//! holds `learning_starts` transitions → refresh the acting policy. Deterministic for a given seed:
//! one libtorch thread, every random draw from seeded generators.

use std::path::{Path, PathBuf};

use rewardmux_actor::config::RunConfig;
use rewardmux_actor::policy::{Actor, Exploration};
use rewardmux_actor::{ActingState, Adder, EnvironmentLoop, EpisodeEnd, Transitions};
use rewardmux_envs::Env;
use serde::{Deserialize, Serialize};

use crate::evaluation::{EvaluationPoint, EvaluationWriter, evaluation_due, greedy_episodes};
use crate::learner::{Learner, Progress};
use crate::run_dir::{CHECKPOINTS_DIR, EpisodeRecord, RunWriter, load_newest_checkpoint, write_checkpoint};
use crate::table::Pace;
use crate::table::rate_limiter::RateLimiterState;
use crate::{Agent, LearnError, ReplayBuffer, RunSummary};

/// Counters and generator state that, with the agent and replay, make a run resumable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TrainerFile {
    progress: Progress,
    /// The replay table's counters and credit.
    #[serde(default)]
    table: Option<RateLimiterState>,
    /// Where a checkpoint written before the table kept its own counters has the credit.
    #[serde(default, skip_serializing)]
    update_credit: f64,
    acting: ActingState,
}

/// The in-process adder: transitions go straight into the learner's replay; finished episodes wait
/// until the step's updates are done, so their rows carry the update count after them.
struct ReplayAdder<'a> {
    learner: &'a mut Learner,
    finished: &'a mut Vec<EpisodeEnd>,
}

impl Adder for ReplayAdder<'_> {
    fn add(&mut self, transitions: &Transitions<'_>, _copies: &[u32], _weights_version: u64) {
        self.learner.insert(transitions);
    }

    fn end_episode(&mut self, episode: EpisodeEnd) {
        self.finished.push(episode);
    }
}

/// One run in one process: the distributed path with the transport swapped. The same
/// [`EnvironmentLoop`] a worker runs feeds the learner's replay directly, and the learner is the
/// actor's variable source.
pub struct Trainer {
    config: RunConfig,
    acting: EnvironmentLoop,
    learner: Learner,
    finished: Vec<EpisodeEnd>,
    signal_names: Vec<String>,
    writer: Option<RunWriter>,
    evaluations: Option<EvaluationWriter>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("env_steps", &self.learner.progress().env_steps)
            .field("episodes", &self.learner.progress().episodes)
            .finish()
    }
}

impl Trainer {
    /// Builds environments, agent and replay from a validated config.
    pub fn new(config: RunConfig) -> Result<Self, LearnError> {
        config.validate()?;
        let (seed, copies) = (config.train.seed, config.train.num_envs);
        let envs = config.make_envs(copies, seed)?;
        let signal_names: Vec<String> = envs.signals().names().map(str::to_owned).collect();
        let action_space = envs.first().action_space().clone();
        // One process is always lockstep: every update is paid for by the steps before it.
        let learner = Learner::new(&config, envs.obs_dim(), &action_space, signal_names.len(), Pace::Lockstep)?;
        let mut policy_params = Vec::new();
        learner.agent().policy_weights(&mut policy_params);
        let exploration = Exploration::of(&learner.agent().acting(), copies, action_space.flat_dim());
        let actor = Actor::new(learner.policy_shape().clone(), policy_params, exploration);
        let rng = rewardmux_actor::acting_rng(seed);
        Ok(Self {
            acting: EnvironmentLoop::new(envs, actor, learner.agent().updates(), rng)
                .with_max_abs_value(config.train.max_abs_value as f32),
            config,
            learner,
            finished: Vec::new(),
            signal_names,
            writer: None,
            evaluations: None,
        })
    }

    /// Writes `episodes.csv`, `updates.jsonl` and (with `train.eval_every`) `evaluation.csv` to `dir`
    /// from now on (appending when `append`).
    pub fn write_to(&mut self, dir: &Path, append: bool) -> Result<(), LearnError> {
        self.writer = Some(RunWriter::open(dir, &self.signal_names, append)?);
        if self.config.train.eval_every > 0 {
            self.evaluations = Some(EvaluationWriter::open(dir, append)?);
        }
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
        &self.learner.progress().returns
    }

    /// Names of the shaping signals, in the selector's output order.
    pub fn signal_names(&self) -> &[String] {
        &self.signal_names
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.acting.envs().obs_dim()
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
        self.config.train.budget.spent(self.learner.progress().episodes, self.learner.progress().env_steps)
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
        let updates = self.learner.agent().updates();
        RunSummary::of(&self.config, self.learner.progress(), updates, self.acting.skipped_nonfinite())
    }

    /// One step of every environment copy and the updates it pays for; returns finished episodes.
    pub fn step(&mut self) -> Result<Vec<EpisodeRecord>, LearnError> {
        self.acting.refresh(&mut self.learner);
        let mut adder = ReplayAdder { learner: &mut self.learner, finished: &mut self.finished };
        let copies = self.acting.step(&mut adder)?;
        let due = self.learner.count_steps(copies as u64);
        for _ in 0..due {
            self.update()?;
        }
        let records = self.learner.finish_episodes(&std::mem::take(&mut self.finished), 0);
        if let Some(w) = &mut self.writer {
            for record in &records {
                w.episode(record, self.signal_names.len())?;
            }
        }
        let before = self.learner.progress().episodes - records.len() as u64;
        if evaluation_due(self.config.train.eval_every, before, self.learner.progress().episodes) {
            self.evaluate()?;
        }
        Ok(records)
    }

    /// Plays `train.eval_episodes` greedy episodes with the current policy; returns their mean return and
    /// writes them to `evaluation.csv` when the run has a folder.
    pub fn evaluate(&mut self) -> Result<f64, LearnError> {
        let mut params = Vec::new();
        self.learner.agent().policy_weights(&mut params);
        let shape = self.learner.policy_shape();
        let episodes = greedy_episodes(&self.config, shape, &params, self.config.train.eval_episodes.max(1))?;
        if let Some(writer) = &mut self.evaluations {
            let at = EvaluationPoint {
                after_episode: self.learner.progress().episodes,
                env_steps: self.learner.progress().env_steps,
                updates: self.learner.agent().updates(),
            };
            writer.write(at, &episodes)?;
        }
        Ok(episodes.iter().map(|(r, _)| r).sum::<f64>() / episodes.len() as f64)
    }

    fn update(&mut self) -> Result<(), LearnError> {
        let logs = crate::learner::UpdateLogs::of(&self.config.train);
        self.learner.update_recorded(logs, self.learner.progress().env_steps, self.writer.as_mut())?;
        Ok(())
    }

    /// Loads trained networks written by [`Agent::save_networks`] (for evaluation; counters and replay
    /// are not restored).
    pub fn load_networks(&mut self, path: &Path) -> Result<(), LearnError> {
        self.learner.agent_mut().load_networks(path)?;
        let mut params = Vec::new();
        self.learner.agent().policy_weights(&mut params);
        self.acting.set_weights(self.learner.agent().updates(), &params);
        Ok(())
    }

    /// Writes a checkpoint (learner and trainer state) under `dir` (see [`write_checkpoint`]).
    pub fn save_checkpoint(&self, dir: &Path) -> Result<PathBuf, LearnError> {
        write_checkpoint(dir, self.learner.agent().updates(), |tmp| {
            self.learner.save(tmp)?;
            let file = TrainerFile {
                progress: self.learner.progress().clone(),
                table: Some(self.learner.table().state()),
                update_credit: 0.0,
                acting: self.acting.state(),
            };
            std::fs::write(tmp.join("trainer.json"), serde_json::to_vec(&file)?)?;
            Ok(())
        })
    }

    /// Restores the checkpoint `dir/latest` points at (or, when it fails verification or loading, the
    /// newest that passes both: the returned note says which and why). Episodes in progress are not
    /// saved: every environment copy starts a fresh episode.
    pub fn load_checkpoint(&mut self, dir: &Path) -> Result<Option<String>, LearnError> {
        let (file, _, note) = load_newest_checkpoint(dir, |folder| {
            self.learner.load(folder)?;
            Ok(serde_json::from_slice::<TrainerFile>(&std::fs::read(folder.join("trainer.json"))?)?)
        })?;
        self.learner.restore_progress(file.progress);
        let credit_only = RateLimiterState { credit: file.update_credit, ..Default::default() };
        self.learner.table().restore(file.table.unwrap_or(credit_only));
        self.acting.restore(file.acting);
        self.acting.refresh(&mut self.learner);
        Ok(note)
    }

    /// Continues the run in `dir` from its newest checkpoint, its rows written after that checkpoint
    /// cut away, appending from there; returns the note of a checkpoint refused on the way.
    pub fn resume_from(&mut self, dir: &Path) -> Result<Option<String>, LearnError> {
        let note = self.load_checkpoint(&dir.join(CHECKPOINTS_DIR))?;
        let summary = self.summary();
        RunWriter::truncate(dir, summary.episodes, summary.updates)?;
        self.write_to(dir, true)?;
        Ok(note)
    }
}
