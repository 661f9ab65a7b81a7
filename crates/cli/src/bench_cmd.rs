//! `rewardmux bench envs`: single-core environment steps per second.

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::Result;
use mujoco_rs::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rewardmux_envs::{ENV_SPECS, Env, EnvConfig, REACHER_XML, Space, make};
use serde::Serialize;

/// One measured row.
#[derive(Serialize)]
struct Row {
    name: String,
    steps_per_s: f64,
}

/// Valid random actions, drawn before timing so the loop measures stepping only.
fn random_actions(space: &Space, count: usize, rng: &mut impl Rng) -> Vec<Vec<f32>> {
    (0..count)
        .map(|_| match space {
            Space::Discrete { n } => vec![rng.random_range(0..*n) as f32],
            Space::Box { low, high } => low.iter().zip(high).map(|(&l, &h)| rng.random_range(l..=h)).collect(),
        })
        .collect()
}

/// Runs `step` in rounds of 4096 until `budget` has passed; returns calls per second.
fn rate(budget: Duration, mut step: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut calls = 0u64;
    while start.elapsed() < budget {
        for _ in 0..4096 {
            step();
        }
        calls += 4096;
    }
    calls as f64 / start.elapsed().as_secs_f64()
}

/// Measures every environment (with resets at episode ends) and raw MuJoCo stepping of the Reacher model.
pub fn envs(seconds: f64, json: bool, out: &mut impl Write) -> Result<()> {
    let budget = Duration::from_secs_f64(seconds);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut rows = Vec::new();
    for spec in ENV_SPECS {
        let mut env = make(&EnvConfig::new(spec.id))?;
        let actions = random_actions(env.action_space(), 1024, &mut rng);
        let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
        env.reset(Some(0), &mut obs);
        let mut t = 0usize;
        let steps_per_s = rate(budget, || {
            let step = env.step(&actions[t % actions.len()], &mut obs);
            t += 1;
            if step.terminated || step.truncated {
                env.reset(None, &mut obs);
            }
        });
        rows.push(Row { name: spec.id.to_owned(), steps_per_s });
    }
    let model = MjModel::from_xml_string(REACHER_XML)?;
    let mut data = MjData::new(&model);
    // Reacher-v5 takes two physics steps per environment step (frame skip 2).
    let raw = rate(budget, || {
        data.step();
        data.step();
    });
    rows.push(Row { name: "raw mj_step x2 (Reacher model)".into(), steps_per_s: raw });
    if json {
        writeln!(out, "{}", serde_json::to_string(&rows)?)?;
    } else {
        writeln!(out, "| environment | steps/s (1 core) |\n|---|---:|")?;
        for row in &rows {
            writeln!(out, "| {} | {:.0} |", row.name, row.steps_per_s)?;
        }
    }
    Ok(())
}
