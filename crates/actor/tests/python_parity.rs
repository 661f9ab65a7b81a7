//! The fixture the Python worker's parity tests read (`python/tests/fixtures/actor_parity.json`),
//! made here by the Rust actor: policy outputs of a DQN Q network and a DDPG actor for fixed weights
//! and observations, an ε schedule over episodes and one over actions, and Ornstein–Uhlenbeck states for recorded normal
//! draws. This test fails when the committed file is not what the Rust actor produces now (rewrite it
//! with `REWARDMUX_WRITE_FIXTURES=1 cargo test -p rewardmux-actor --test python_parity`), and
//! `python/tests/test_parity.py` fails when the Python actor disagrees with it: the two cannot drift.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rewardmux_actor::policy::{EpsilonGreedy, OrnsteinUhlenbeck, PolicyShape, greedy_action};
use serde_json::{Value, json};

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../python/tests/fixtures/actor_parity.json");

/// Deterministic weights in [−0.5, 0.5): the same on every machine.
fn weights(count: usize, salt: u32) -> Vec<f32> {
    (0..count)
        .map(|i| ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(salt) % 1000) as f32 / 1000.0 - 0.5)
        .collect()
}

fn observations(rows: usize, width: usize) -> Vec<Vec<f32>> {
    (0..rows).map(|r| (0..width).map(|c| ((r * 7 + c * 3) % 11) as f32 / 5.0 - 1.0).collect()).collect()
}

fn policy_case(shape: &PolicyShape, salt: u32) -> Value {
    let params = weights(shape.num_params(), salt);
    let obs = observations(8, shape.widths[0]);
    let mut hidden = [Vec::new(), Vec::new()];
    let mut out = vec![0.0; *shape.widths.last().unwrap()];
    let outputs: Vec<Vec<f32>> = obs
        .iter()
        .map(|o| {
            shape.forward(&params, o, &mut hidden, &mut out);
            out.clone()
        })
        .collect();
    let greedy: Vec<usize> = outputs.iter().map(|q| greedy_action(q)).collect();
    json!({ "widths": shape.widths, "bounds": shape.action_bounds, "params": params, "obs": obs,
            "outputs": outputs, "greedy": greedy })
}

fn fixture() -> Value {
    let dqn = PolicyShape { widths: vec![4, 16, 16, 2], action_bounds: None };
    let ddpg = PolicyShape { widths: vec![3, 32, 1], action_bounds: Some(vec![(-2.0, 2.0)]) };
    let mut epsilon = EpsilonGreedy::per_episode(0.9, 0.95, 0.01);
    let schedule: Vec<f64> = (0..120)
        .map(|_| {
            epsilon.end_episode();
            epsilon.epsilon
        })
        .collect();
    // The linear schedule, ε after each action, over more actions than it falls for.
    let mut linear = EpsilonGreedy::linear(1.0, 0.04, 80);
    let mut draws = ChaCha8Rng::seed_from_u64(3);
    let after_each_action: Vec<f64> = (0..100)
        .map(|_| {
            linear.act(&[0.0, 1.0], &mut draws);
            linear.epsilon
        })
        .collect();
    // The normals the OU process draws: its generator gives one per step and dimension, in order.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let normals: Vec<f64> = (0..50).map(|_| StandardNormal.sample(&mut rng)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut ou = OrnsteinUhlenbeck::new(0.15, 0.2, 0.01, 1);
    let states: Vec<f64> = (0..50)
        .map(|_| {
            ou.perturb(&mut [0.0f32], &[(-100.0, 100.0)], &mut rng);
            ou.state[0]
        })
        .collect();
    json!({
        "dqn": policy_case(&dqn, 1),
        "ddpg": policy_case(&ddpg, 2),
        "epsilon": { "start": 0.9, "decay": 0.95, "floor": 0.01, "after_each_episode": schedule },
        "linear_epsilon": { "start": 1.0, "floor": 0.04, "steps": 80, "after_each_action": after_each_action },
        "ou": { "theta": 0.15, "sigma": 0.2, "dt": 0.01, "normals": normals, "states": states },
    })
}

#[test]
fn the_committed_parity_fixture_is_what_the_rust_actor_produces() {
    let text = serde_json::to_string_pretty(&fixture()).unwrap() + "\n";
    if std::env::var_os("REWARDMUX_WRITE_FIXTURES").is_some() {
        std::fs::write(FIXTURE, &text).unwrap();
    }
    let committed = std::fs::read_to_string(FIXTURE).expect("the fixture is committed");
    assert!(committed == text, "{FIXTURE} is stale: rewrite it with REWARDMUX_WRITE_FIXTURES=1");
}
