//! The learner without transport: replay, agent and sampling generator, fed transitions from anywhere
//! (the in-process [`crate::Trainer`] or the gRPC service) and stepped one update at a time.

use std::collections::BTreeMap;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rewardmux_envs::Space;
use tch::Tensor;

use crate::config::RunConfig;
use crate::policy::PolicyShape;
use crate::replay::{ReplayBuffer, StagedBatch, Transition, TransitionShape};
use crate::{Agent, LearnError, UpdateMetrics};

/// Replay, agent, and the generator that samples minibatches.
pub struct Learner {
    agent: Agent,
    replay: ReplayBuffer,
    rng: ChaCha8Rng,
    batch_size: usize,
    learning_starts: usize,
    staged: StagedBatch,
    indices: Vec<usize>,
}

impl std::fmt::Debug for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner").field("agent", &self.agent).field("replay_len", &self.replay.len()).finish()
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
    /// Builds the agent and an empty replay for `config` on `obs_dim` observations and `action_space`.
    pub fn new(config: &RunConfig, obs_dim: usize, action_space: &Space, num_signals: usize) -> Self {
        let seed = config.train.seed;
        let agent = Agent::new(&config.agent, &config.strategy, obs_dim, action_space, num_signals, seed);
        let shape = TransitionShape { obs_dim, action_dim: action_space.flat_dim(), num_signals };
        Self {
            agent,
            replay: ReplayBuffer::new(shape, config.agent.replay_capacity()),
            // A stream apart from the parameter initialisation's and the actors'.
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5a3b_1e00),
            batch_size: config.agent.batch_size(),
            learning_starts: config.train.learning_starts,
            staged: StagedBatch::default(),
            indices: Vec::new(),
        }
    }

    /// The agent.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    /// Mutable access to the agent (selection counts).
    pub fn agent_mut(&mut self) -> &mut Agent {
        &mut self.agent
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// The policy network's shape.
    pub fn policy_shape(&self) -> &PolicyShape {
        self.agent.policy_shape()
    }

    /// Stores one transition.
    pub fn insert(&mut self, transition: &Transition<'_>) {
        self.replay.insert(transition);
    }

    /// Whether replay holds enough transitions to learn (`learning_starts`).
    pub fn ready(&self) -> bool {
        self.replay.len() >= self.learning_starts
    }

    /// Samples a minibatch uniformly, stages it and takes one gradient step.
    pub fn update(&mut self, want_metrics: bool) -> UpdateOutcome {
        self.replay.sample_indices(&mut self.rng, self.batch_size, &mut self.indices);
        self.replay.stage(&self.indices, &self.agent.stage_spec(), &mut self.staged);
        let (metrics, shaping_sum) = self.agent.update(&self.staged, want_metrics);
        UpdateOutcome { metrics, shaping_sum, batch_size: self.batch_size }
    }

    /// Writes `agent.safetensors`, `replay.safetensors` and the sampler state into `dir` (which exists).
    /// Tensors are named so that PyTorch's `safetensors.torch.load_file` reads them (`q.0.weight`, …).
    pub fn save(&self, dir: &Path) -> Result<(), LearnError> {
        Tensor::write_safetensors(&self.agent.named_tensors(), dir.join("agent.safetensors"))?;
        let (columns, terminated) = self.replay.columns();
        let mut replay: Vec<(String, Tensor)> =
            columns.iter().map(|(n, v)| (n.to_string(), Tensor::from_slice(v))).collect();
        replay.push(("terminated".into(), Tensor::from_slice(terminated)));
        let (cursor, len, inserted) = self.replay.counters();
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
        self.agent.load_named(&read("agent.safetensors")?).map_err(LearnError::Checkpoint)?;
        let replay = read("replay.safetensors")?;
        let missing = |name: &str| LearnError::Checkpoint(format!("replay lacks {name}"));
        let counters = Vec::<i64>::try_from(replay.get("counters").ok_or_else(|| missing("counters"))?)?;
        let terminated = Vec::<u8>::try_from(replay.get("terminated").ok_or_else(|| missing("terminated"))?)?;
        self.replay = ReplayBuffer::from_columns(
            self.replay.shape(),
            self.replay.capacity(),
            |name, expected| {
                let t = replay.get(name).ok_or_else(|| format!("replay lacks {name}"))?;
                let v = Vec::<f32>::try_from(t).map_err(|e| e.to_string())?;
                if v.len() != expected {
                    return Err(format!("replay {name} has {} values, expected {expected}", v.len()));
                }
                Ok(v)
            },
            terminated,
            (counters[0] as usize, counters[1] as usize, counters[2] as u64),
        )
        .map_err(LearnError::Checkpoint)?;
        self.rng = serde_json::from_slice(&std::fs::read(dir.join("sampler.json"))?)?;
        Ok(())
    }
}

/// Writes a checkpoint folder atomically: `write` fills a temporary folder, which is renamed to
/// `root/NNNNNNNNNN` (`label`, zero-padded), and then `root/latest` is pointed at it through a temporary
/// file and a rename. A crash at any point leaves the previous checkpoint and pointer intact.
pub fn write_checkpoint(
    root: &Path,
    label: u64,
    write: impl FnOnce(&Path) -> Result<(), LearnError>,
) -> Result<std::path::PathBuf, LearnError> {
    let name = format!("{label:010}");
    let target = root.join(&name);
    let tmp = root.join(format!(".{name}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    write(&tmp)?;
    if target.exists() {
        std::fs::remove_dir_all(&target)?;
    }
    std::fs::rename(&tmp, &target)?;
    let pointer = root.join(".latest.tmp");
    std::fs::write(&pointer, &name)?;
    std::fs::rename(&pointer, root.join("latest"))?;
    Ok(target)
}

/// Whether `root` holds a checkpoint (its `latest` pointer exists).
pub fn has_checkpoint(root: &Path) -> bool {
    root.join("latest").exists()
}

/// The folder `root/latest` points at.
pub fn latest_checkpoint(root: &Path) -> Result<std::path::PathBuf, LearnError> {
    let name = std::fs::read_to_string(root.join("latest"))
        .map_err(|e| LearnError::Checkpoint(format!("no checkpoint in {}: {e}", root.display())))?;
    Ok(root.join(name.trim()))
}

/// Keeps the newest `keep` checkpoint folders under `root` (at least the one `latest` points at) and
/// removes the others and any leftover temporary folders, so that a long run's disk use stays bounded.
pub fn prune_checkpoints(root: &Path, keep: usize) -> Result<(), LearnError> {
    let latest = latest_checkpoint(root)?;
    let mut folders: Vec<std::path::PathBuf> = std::fs::read_dir(root)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .filter(|p| p.is_dir())
        .collect();
    // Names are zero-padded update counts (temporary folders start with '.'), so order is age.
    folders.sort();
    let finished: Vec<&std::path::PathBuf> =
        folders.iter().filter(|p| !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'))).collect();
    let kept: Vec<&std::path::PathBuf> = finished.iter().rev().take(keep.max(1)).copied().collect();
    for path in &folders {
        if *path != latest && !kept.contains(&path) {
            std::fs::remove_dir_all(path)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pruning_keeps_the_newest_checkpoints_and_the_latest() {
        let dir = tempfile::tempdir().unwrap();
        for label in [100, 200, 300, 400] {
            write_checkpoint(dir.path(), label, |tmp| Ok(std::fs::write(tmp.join("x"), "x")?)).unwrap();
        }
        std::fs::create_dir(dir.path().join(".0000000500.tmp")).unwrap();
        prune_checkpoints(dir.path(), 2).unwrap();
        let mut left: Vec<String> =
            std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into()).collect();
        left.sort();
        assert_eq!(left, ["0000000300", "0000000400", "latest"]);
        prune_checkpoints(dir.path(), 0).unwrap();
        assert!(latest_checkpoint(dir.path()).unwrap().join("x").exists(), "the latest always stays");
        assert!(!dir.path().join("0000000300").exists());
    }
}
