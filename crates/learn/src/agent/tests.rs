//! Agents and batches for the tests of the agent and of each strategy.

use rand::{Rng, SeedableRng};
use rewardmux_actor::{RunConfig, Transitions};
use rewardmux_envs::Space;

use super::Agent;
use crate::replay::{ReplayBuffer, StagedBatch, TransitionShape};

/// The agent of a CartPole-shaped run with `agent` keys (`[agent] kind = "dqn"`, 16×16) and
/// `strategy` keys, over `num_signals` constant signals.
pub(crate) fn cartpole_agent(agent: &str, strategy: &str, num_signals: usize) -> Agent {
    crate::threads::init_torch_threads(Default::default());
    let signals: Vec<String> = (0..num_signals).map(|i| format!("{{ name = \"s{i}\", expr = \"0\" }}")).collect();
    let text = format!(
        "signals = [{}]\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\nhidden = [16, 16]\n{agent}\n\
         [strategy]\n{strategy}\n",
        signals.join(", ")
    );
    let config = RunConfig::from_toml(&text).unwrap();
    Agent::new(&config, 4, &Space::Discrete { n: 2 }, num_signals, 5).unwrap()
}

/// A staged batch of 32 random transitions of `shape`, actions from `space`, every fifth terminal.
pub(crate) fn random_batch(agent: &Agent, shape: TransitionShape, space: &Space) -> StagedBatch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let rows = 32;
    let mut floats = |n: usize| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
    let (obs, next_obs) = (floats(rows * shape.obs_dim), floats(rows * shape.obs_dim));
    let (phi, next_phi, reward) = (floats(rows * shape.num_signals), floats(rows * shape.num_signals), floats(rows));
    let action: Vec<f32> = match space {
        Space::Discrete { n } => (0..rows).map(|i| (i % *n as usize) as f32).collect(),
        Space::Box { .. } => floats(rows * shape.action_dim).iter().map(|a| 2.0 * a).collect(),
    };
    let terminated: Vec<bool> = (0..rows).map(|i| i % 5 == 0).collect();
    let transitions = Transitions {
        obs: &obs,
        action: &action,
        reward: &reward,
        next_obs: &next_obs,
        terminated: &terminated,
        truncated: &vec![false; rows],
        phi: &phi,
        next_phi: &next_phi,
    };
    stage_all(agent, shape, &transitions)
}

/// A CartPole agent under `strategy` and a staged batch of 32 terminal transitions whose potential
/// differences ΔΦ are `dphi` in every row (φ(s) = −ΔΦ, φ(s′) = 0 at the terminal).
pub(crate) fn cartpole_agent_with_batch(strategy: &str, num_signals: usize, dphi: &[f32]) -> (Agent, StagedBatch) {
    let agent = cartpole_agent("", strategy, num_signals);
    let rows = 32;
    let obs: Vec<f32> = (0..rows * 4).map(|i| ((i % 9) as f32 - 4.0) * 0.05).collect();
    let phi: Vec<f32> = (0..rows).flat_map(|_| dphi.iter().map(|d| -d)).collect();
    let transitions = Transitions {
        obs: &obs,
        action: &(0..rows).map(|i| (i % 2) as f32).collect::<Vec<_>>(),
        reward: &vec![1.0; rows],
        next_obs: &obs,
        terminated: &vec![true; rows],
        truncated: &vec![false; rows],
        phi: &phi,
        next_phi: &vec![0.5; rows * num_signals],
    };
    let shape = TransitionShape { obs_dim: 4, action_dim: 1, num_signals };
    let batch = stage_all(&agent, shape, &transitions);
    (agent, batch)
}

fn stage_all(agent: &Agent, shape: TransitionShape, transitions: &Transitions<'_>) -> StagedBatch {
    let mut replay = ReplayBuffer::new(shape, transitions.len());
    replay.add(transitions);
    let mut staged = StagedBatch::default();
    replay.stage(&(0..transitions.len()).collect::<Vec<_>>(), &agent.stage_spec(), &mut staged);
    staged
}
