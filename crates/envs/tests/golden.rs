//! Trajectories of the Rust environments against Gymnasium 1.4.0 / MuJoCo 3.17.0 goldens
//! (made by `scripts/golden/make_golden.sh`): from set states, fixed actions, step by step.

use rewardmux_envs::{Env, EnvConfig, make};
use serde_json::Value;

/// Largest relative differences allowed (measured: both MountainCars match bit for bit; CartPole,
/// Pendulum and Reacher differ by an ulp or so of libm's sin/cos, over 200-step cases). Reacher's
/// observation is float64 in Gymnasium and float32 here, hence 1e-7 on observations.
const OBS_TOL: f64 = 1e-7;
const REWARD_TOL: f64 = 1e-10;
const STATE_TOL: f64 = 1e-10;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

fn check_env(env_id: &str) -> usize {
    let path = format!("{}/tests/golden/{env_id}.json", env!("CARGO_MANIFEST_DIR"));
    let golden: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let mut steps_checked = 0;
    let (mut saw_terminated, mut saw_truncated) = (false, false);
    for (c, case) in golden["cases"].as_array().unwrap().iter().enumerate() {
        let mut config = EnvConfig::new(env_id);
        config.max_episode_steps = case["max_episode_steps"].as_u64().map(|m| m as u32);
        let mut env = make(&config).unwrap();
        let state: Vec<f64> = serde_json::from_value(case["state"].clone()).unwrap();
        let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
        env.set_state(&state, &mut obs).unwrap();
        let actions = case["actions"].as_array().unwrap();
        for (t, expected) in case["steps"].as_array().unwrap().iter().enumerate() {
            let action: Vec<f32> = match &actions[t] {
                Value::Array(a) => a.iter().map(|v| v.as_f64().unwrap() as f32).collect(),
                v => vec![v.as_f64().unwrap() as f32],
            };
            let step = env.step(&action, &mut obs);
            let at = format!("{env_id} case {c} step {}", t + 1);
            let (expected_obs, expected_state) =
                (expected["obs"].as_array().unwrap(), expected["state"].as_array().unwrap());
            assert_eq!(obs.len(), expected_obs.len(), "{at}: observation width");
            assert_eq!(env.state().len(), expected_state.len(), "{at}: state width");
            for (i, (o, e)) in obs.iter().zip(expected_obs).enumerate() {
                let e = e.as_f64().unwrap();
                assert!(close(f64::from(*o), e, OBS_TOL), "{at}: obs[{i}] = {o}, Gymnasium {e}");
            }
            let e_reward = expected["reward"].as_f64().unwrap();
            assert!(close(step.reward, e_reward, REWARD_TOL), "{at}: reward {} vs {e_reward}", step.reward);
            assert_eq!(step.terminated, expected["terminated"].as_bool().unwrap(), "{at}: terminated");
            assert_eq!(step.truncated, expected["truncated"].as_bool().unwrap(), "{at}: truncated");
            for (i, (s, e)) in env.state().iter().zip(expected_state).enumerate() {
                let e = e.as_f64().unwrap();
                assert!(close(*s, e, STATE_TOL), "{at}: state[{i}] = {s}, Gymnasium {e}");
            }
            saw_terminated |= step.terminated;
            saw_truncated |= step.truncated;
            steps_checked += 1;
        }
    }
    assert!(saw_truncated, "{env_id}: the goldens should reach a time limit");
    if env_id != "Pendulum-v1" && env_id != "Reacher-v5" {
        assert!(saw_terminated, "{env_id}: the goldens should reach a terminal state");
    }
    steps_checked
}

#[test]
fn cartpole_matches_gymnasium() {
    assert!(check_env("CartPole-v1") > 100);
}

#[test]
fn pendulum_matches_gymnasium() {
    assert!(check_env("Pendulum-v1") > 200);
}

#[test]
fn mountain_car_matches_gymnasium() {
    assert!(check_env("MountainCar-v0") > 200);
}

#[test]
fn mountain_car_continuous_matches_gymnasium() {
    assert!(check_env("MountainCarContinuous-v0") > 150);
}

#[test]
fn reacher_matches_gymnasium_and_mujoco() {
    assert!(check_env("Reacher-v5") > 90);
}
