//! The vectorised environment: auto-reset, potentials of final states, rewards, and the
//! Fu et al. MountainCar variant as an option of the same code path.

use rewardmux_envs::{ContinuousCarReward, Env, EnvConfig, SignalSet, SignalsConfig, VecEnv, make};

fn cartpole_signals() -> SignalSet {
    SignalSet::compile("CartPole-v1", &SignalsConfig::Preset("paper-cartpole".into()).definitions().unwrap()).unwrap()
}

#[test]
fn auto_reset_keeps_final_state_for_the_transition() {
    let mut config = EnvConfig::new("CartPole-v1");
    config.max_episode_steps = Some(5);
    let mut vec_env = VecEnv::new(&config, cartpole_signals(), 3, 7).unwrap();
    let (mut finished, mut lengths) = (0, [0u32; 3]);
    for _ in 0..12 {
        let before = vec_env.obs().to_vec();
        let step = vec_env.step(&[0.0, 1.0, 0.0]).clone();
        assert_eq!(step.obs, before, "transitions start where the copies were");
        for k in 0..3 {
            let row = k * 4..(k + 1) * 4;
            let ended = step.terminated[k] || step.truncated[k];
            if ended {
                // The next observation to act on is a fresh episode, not the final state.
                assert_ne!(&vec_env.obs()[row.clone()], &step.next_obs[row]);
            } else {
                assert_eq!(&vec_env.obs()[row.clone()], &step.next_obs[row]);
            }
        }
        for (k, length) in lengths.iter_mut().enumerate() {
            assert_eq!((step.env_reward[k], step.reward[k]), (1.0, 1.0), "CartPole pays 1 per step");
            *length += 1;
            assert!(*length <= 5, "the step limit ends every episode by its fifth step");
            if step.terminated[k] || step.truncated[k] {
                (finished, *length) = (finished + 1, 0);
            }
        }
    }
    assert!(finished >= 6, "{finished}");
}

#[test]
fn potentials_follow_the_state() {
    let mut vec_env = VecEnv::new(&EnvConfig::new("CartPole-v1"), cartpole_signals(), 2, 1).unwrap();
    let step = vec_env.step(&[1.0, 0.0]).clone();
    for k in 0..2 {
        let (x, theta) = (f64::from(step.next_obs[k * 4]), f64::from(step.next_obs[k * 4 + 2]));
        assert!((f64::from(step.next_phi[k * 2]) - -10.0 * theta.abs()).abs() < 1e-6);
        assert!((f64::from(step.next_phi[k * 2 + 1]) - -x.abs()).abs() < 1e-6);
        assert!(step.phi_finite[k]);
    }
    let step2 = vec_env.step(&[1.0, 0.0]);
    assert_eq!(step2.phi, step.next_phi, "φ(s) of a step is φ(s′) of the one before");
}

#[test]
fn same_seed_gives_same_episodes() {
    let run = |seed: u64| {
        let mut v =
            VecEnv::new(&EnvConfig::new("Pendulum-v1"), SignalSet::compile("Pendulum-v1", &[]).unwrap(), 2, seed)
                .unwrap();
        (0..10).map(|_| v.step(&[0.5, -0.5]).next_obs.clone()).collect::<Vec<_>>()
    };
    assert_eq!(run(42), run(42));
    // A reset that ignored its seed would pass the line above: another seed starts elsewhere.
    assert_ne!(run(42), run(43));
}

#[test]
fn fu_mountain_car_is_gymnasiums_dynamics_with_minus_one_reward() {
    let mut fu_config = EnvConfig::new("MountainCarContinuous-v0");
    fu_config.continuous_car_reward = Some(ContinuousCarReward::MinusOnePerStep);
    let mut fu = make(&fu_config).unwrap();
    let mut gym = make(&EnvConfig::new("MountainCarContinuous-v0")).unwrap();
    let (mut a, mut b) = ([0.0f32; 2], [0.0f32; 2]);
    fu.set_state(&[0.3, 0.05], &mut a).unwrap();
    gym.set_state(&[0.3, 0.05], &mut b).unwrap();
    let mut reached = false;
    for _ in 0..50 {
        let (sa, sb) = (fu.step(&[0.8], &mut a), gym.step(&[0.8], &mut b));
        assert_eq!(a, b);
        assert_eq!(sa.terminated, sb.terminated);
        assert_eq!(sa.reward, -1.0);
        if sa.terminated {
            reached = true;
            break;
        }
    }
    assert!(reached);
}

#[test]
fn bad_configs_and_states_are_rejected_with_reasons() {
    let mut c = EnvConfig::new("CartPole-v1");
    c.continuous_car_reward = Some(ContinuousCarReward::MinusOnePerStep);
    assert!(make(&c).unwrap_err().to_string().contains("MountainCarContinuous-v0 only"));
    assert!(make(&EnvConfig::new("CartPole-v0")).unwrap_err().to_string().contains("known: CartPole-v1"));
    let mut env = make(&EnvConfig::new("Reacher-v5")).unwrap();
    let mut obs = [0.0f32; 10];
    assert!(env.set_state(&[0.0; 7], &mut obs).unwrap_err().to_string().contains("expected 8"));
    assert!(env.set_state(&[f64::NAN; 8], &mut obs).unwrap_err().to_string().contains("not finite"));
}
