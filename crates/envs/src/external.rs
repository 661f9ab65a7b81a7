//! Environments the learner does not have: a Python worker (or any client of the protocol) steps them
//! and computes their shaping potentials; the run config declares what they look like, so the learner
//! can size its networks and replay and refuse workers that bring something else.

use serde::{Deserialize, Serialize};

use crate::{EnvError, SignalDef, SignalSet, Space};

/// `[env.external]`: the shape of an environment stepped outside this process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalEnv {
    /// Observation width (a flat `Box` of floats).
    pub obs_dim: usize,
    /// Action space.
    pub action: ExternalAction,
    /// Names of the shaping signals the worker evaluates (a Python worker's own functions), in the
    /// selector's output order; empty when the run's `[[signals]]` expressions are its signals.
    #[serde(default)]
    pub signals: Vec<String>,
    /// Names for the observation's numbers, one per index, which `[[signals]]` expressions may use
    /// beside `obs_0`, `obs_1`, … (optional).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub features: Vec<String>,
    /// How `rewardmux run` starts one worker for it: the command and its arguments, to which it adds
    /// `--learner URL --name worker-K` (e.g. `["python", "-m", "rewardmux_worker", "--env", "Acrobot-v1",
    /// "--signals", "acrobot_signals.py"]`; relative paths are [`ExternalEnv::worker_dir`]'s; `python` is
    /// the project's worker venv where there is one). The launcher's, never sent to workers.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub worker: Vec<String>,
    /// The folder [`ExternalEnv::worker`] runs in. In a config file it is relative to the file's
    /// folder, and unset means that folder: a config works from any current folder. Reading a file
    /// makes it absolute ([`ExternalEnv::anchor_worker`]), so a run folder's copy of the config starts
    /// its workers where the original did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worker_dir: Option<std::path::PathBuf>,
}

/// `action = { discrete = 3 }` or `action = { low = [-1.0], high = [1.0] }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum ExternalAction {
    /// Integers `0..discrete`.
    Discrete {
        /// Number of actions.
        discrete: u32,
    },
    /// A box of continuous actions with finite bounds.
    Box {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
}

impl ExternalEnv {
    /// Makes [`ExternalEnv::worker_dir`] absolute for a config read from a file in `config_dir`: unset
    /// becomes that folder, a relative one is taken from it (resolved where it exists: a missing one
    /// is the worker's start to report). Nothing without a worker command.
    pub fn anchor_worker(&mut self, config_dir: &std::path::Path) -> std::io::Result<()> {
        if self.worker.is_empty() {
            return Ok(());
        }
        let base = config_dir.canonicalize()?;
        self.worker_dir = Some(match &self.worker_dir {
            Some(dir) => base.join(dir).canonicalize().unwrap_or_else(|_| base.join(dir)),
            None => base,
        });
        Ok(())
    }

    /// The declared action space.
    pub fn action_space(&self) -> Space {
        match &self.action {
            ExternalAction::Discrete { discrete } => Space::Discrete { n: *discrete },
            ExternalAction::Box { low, high } => Space::Box { low: low.clone(), high: high.clone() },
        }
    }

    /// The run's `[[signals]]` expressions compiled over the observation: `obs_I` is its number I, and
    /// each of [`ExternalEnv::features`] names one.
    pub fn signal_set(&self, defs: &[SignalDef]) -> Result<SignalSet, EnvError> {
        let index_of = |var: &str| {
            let by_index = var.strip_prefix("obs_").and_then(|i| i.parse::<usize>().ok()).filter(|&i| i < self.obs_dim);
            by_index.or_else(|| self.features.iter().position(|f| f == var))
        };
        let shown = match self.features.is_empty() {
            true => format!("obs_0 … obs_{}", self.obs_dim - 1),
            false => format!("obs_0 … obs_{}, {}", self.obs_dim - 1, self.features.join(", ")),
        };
        SignalSet::compile_over("the external environment", &shown, index_of, self.obs_dim, defs)
    }

    /// What a declaration must satisfy for a learner to train on it.
    pub fn check(&self) -> Result<(), EnvError> {
        self.problem().map_or(Ok(()), |why| Err(EnvError::BadConfig(why)))
    }

    /// The first thing wrong with the declaration, if any.
    fn problem(&self) -> Option<String> {
        if self.obs_dim == 0 {
            return Some("external obs_dim must be at least 1".into());
        }
        match &self.action {
            ExternalAction::Discrete { discrete } if *discrete < 2 => {
                Some(format!("external discrete actions must be at least 2, not {discrete}"))
            }
            ExternalAction::Box { low, high } if low.is_empty() || low.len() != high.len() => Some(format!(
                "external action bounds need one low and one high per dimension ({} low, {} high)",
                low.len(),
                high.len()
            )),
            ExternalAction::Box { low, high }
                if low.iter().zip(high).any(|(l, h)| !(l.is_finite() && h.is_finite() && l < h)) =>
            {
                Some("external action bounds must be finite with low < high".into())
            }
            _ if !self.features.is_empty() && self.features.len() != self.obs_dim => Some(format!(
                "external features name the observation's numbers, one each: {} names for obs_dim {}",
                self.features.len(),
                self.obs_dim
            )),
            _ => {
                let distinct = |names: &[String], what: &str| {
                    let repeated = names.iter().enumerate().find(|(i, n)| n.is_empty() || names[..*i].contains(n));
                    repeated.map(|(_, name)| format!("external {what} names must be non-empty and distinct ({name:?})"))
                };
                distinct(&self.signals, "signal").or_else(|| distinct(&self.features, "feature"))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declarations_parse_into_spaces_and_bad_ones_say_why() {
        let discrete: ExternalEnv =
            toml::from_str("obs_dim = 6\naction = { discrete = 3 }\nsignals = [\"a\"]").unwrap();
        assert_eq!(discrete.action_space(), Space::Discrete { n: 3 });
        assert!(discrete.check().is_ok());
        let boxed: ExternalEnv = toml::from_str("obs_dim = 4\naction = { low = [-3.0], high = [3.0] }").unwrap();
        assert_eq!(boxed.action_space(), Space::Box { low: vec![-3.0], high: vec![3.0] });
        for (text, expected) in [
            ("obs_dim = 0\naction = { discrete = 3 }", "obs_dim must be at least 1"),
            ("obs_dim = 2\naction = { discrete = 1 }", "at least 2"),
            ("obs_dim = 2\naction = { low = [1.0], high = [-1.0] }", "low < high"),
            ("obs_dim = 2\naction = { low = [1.0, 2.0], high = [3.0] }", "one low and one high"),
            ("obs_dim = 2\naction = { discrete = 2 }\nsignals = [\"a\", \"a\"]", "distinct"),
            ("obs_dim = 2\naction = { discrete = 2 }\nfeatures = [\"x\"]", "1 names for obs_dim 2"),
            ("obs_dim = 2\naction = { discrete = 2 }\nfeatures = [\"x\", \"x\"]", "feature names must be"),
        ] {
            let env: ExternalEnv = toml::from_str(text).unwrap();
            assert!(env.check().unwrap_err().to_string().contains(expected), "{text}");
        }
    }

    #[test]
    fn expressions_read_the_observation_by_index_or_by_name() {
        let env: ExternalEnv =
            toml::from_str("obs_dim = 3\naction = { discrete = 2 }\nfeatures = [\"x\", \"y\", \"speed\"]").unwrap();
        let defs = [
            SignalDef { name: "a".into(), expr: "obs_0 - 2 * obs_2".into() },
            SignalDef { name: "b".into(), expr: "-abs(y) + speed".into() },
        ];
        let set = env.signal_set(&defs).unwrap();
        let mut phi = [0.0f32; 2];
        assert_eq!(set.evaluate(&[1.0, -4.0, 0.5], &mut phi), 0);
        assert_eq!(phi, [0.0, -3.5]);
        let unknown = [SignalDef { name: "c".into(), expr: "obs_3 + z".into() }];
        let err = env.signal_set(&unknown).unwrap_err().to_string();
        assert!(err.contains("unknown feature \"obs_3\"") && err.contains("obs_0 … obs_2, x, y, speed"), "{err}");
    }
}
