//! The written-out update against autograd, and the ablation options through the real update.

use rand::{Rng, SeedableRng};
use rewardmux_actor::{RunConfig, Transitions};
use rewardmux_envs::Space;
use tch::{Kind, Reduction, Tensor};

use rewardmux_actor::config::{DqnTarget, SelectorInput, TdLoss};

use super::super::{Agent, Shaping, Values};
use crate::replay::{ReplayBuffer, StagedBatch, TransitionShape, field};
use crate::strategy::{selected_shaping, selector_targets};

/// A staged batch of random transitions of `shape`, actions from `space`.
fn random_batch(agent: &Agent, shape: TransitionShape, space: &Space) -> StagedBatch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut replay = ReplayBuffer::new(shape, 32);
    let rows = 32;
    let mut floats = |n: usize| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
    let (obs, next_obs) = (floats(rows * shape.obs_dim), floats(rows * shape.obs_dim));
    let (phi, next_phi, reward) = (floats(rows * shape.num_signals), floats(rows * shape.num_signals), floats(rows));
    let action: Vec<f32> = match space {
        Space::Discrete { n } => (0..rows).map(|i| (i % *n as usize) as f32).collect(),
        Space::Box { .. } => floats(rows * shape.action_dim).iter().map(|a| 2.0 * a).collect(),
    };
    let terminated: Vec<bool> = (0..rows).map(|i| i % 5 == 0).collect();
    replay.add(&Transitions {
        obs: &obs,
        action: &action,
        reward: &reward,
        next_obs: &next_obs,
        terminated: &terminated,
        truncated: &vec![false; rows],
        phi: &phi,
        next_phi: &next_phi,
    });
    let mut staged = StagedBatch::default();
    replay.stage(&(0..rows).collect::<Vec<_>>(), &agent.stage_spec(), &mut staged);
    staged
}

/// The gradient of every loss of the update by autograd, from the same numbers.
fn autograd_gradient(agent: &Agent, batch: &StagedBatch) -> Tensor {
    let (b, d, w, n) = (batch.batch as i64, batch.obs_dim as i64, batch.action_width as i64, batch.num_signals);
    let offsets = batch.offsets();
    let floats = |f: usize, len: i64| Tensor::from_slice(&batch.floats[offsets[f]..][..len as usize]);
    let (obs, next_obs) = (floats(field::OBS, b * d).view([b, d]), floats(field::NEXT_OBS, b * d).view([b, d]));
    let obs_action = floats(field::OBS_ACTION, b * (d + w)).view([b, d + w]);
    let (reward, discount) = (floats(field::REWARD, b), floats(field::DISCOUNT, b));
    let store = &agent.store;
    let (online, frozen) = (store.online_views(), store.frozen_views());
    let (q_sa, next_value, actor_loss) = match &agent.values {
        Values::Dqn { q, target, .. } => {
            let next = if *target == DqnTarget::None { frozen } else { store.target_views() };
            let v = tch::no_grad(|| q.forward(next, &next_obs).max_dim(1, false).0);
            let actions = Tensor::from_slice(&batch.action_index).unsqueeze(1);
            (q.forward(online, &obs).gather(1, &actions, false).squeeze_dim(1), v, None)
        }
        Values::Ddpg { actor, critic, half_range, mid, .. } => {
            let bounds = |raw: Tensor| raw * half_range + mid;
            let target = store.target_views();
            let v = tch::no_grad(|| {
                let a = bounds(actor.forward(target, &next_obs));
                critic.forward(target, &Tensor::cat(&[&next_obs, &a], 1)).squeeze_dim(1)
            });
            let q_pi = critic.forward(frozen, &Tensor::cat(&[&obs, &bounds(actor.forward(online, &obs))], 1));
            (critic.forward(online, &obs_action).squeeze_dim(1), v, Some(-q_pi.mean(Kind::Float)))
        }
    };
    let bootstrap = reward.addcmul(&discount, &next_value);
    let (shaping, selector_loss) = match &agent.shaping {
        Shaping::Fixed { .. } => (floats(field::FIXED_SHAPING, b), None),
        Shaping::Select { selector, config, .. } => {
            let input = if config.input == SelectorInput::State { &obs } else { &obs_action };
            let logits = selector.forward(online, input);
            let host = Vec::<f32>::try_from(logits.detach().flatten(0, -1)).unwrap();
            let dphi = &batch.floats[offsets[field::DPHI]..][..batch.batch * n];
            let denominator = &batch.floats[offsets[field::DENOMINATOR]..][..batch.batch * n];
            let (mut f, mut choice, mut targets) = (Vec::new(), Vec::new(), Vec::new());
            selected_shaping(&host, dphi, n, config.shaping, &mut f, &mut choice);
            let delta = Vec::<f32>::try_from((&bootstrap - &q_sa).detach()).unwrap();
            selector_targets(&delta, dphi, denominator, config.c_eps, &mut targets);
            (Tensor::from_slice(&f), Some(logits.cross_entropy_for_logits(&Tensor::from_slice(&targets))))
        }
    };
    let y = (bootstrap + shaping).detach();
    let td = match &agent.values {
        Values::Dqn { loss: TdLoss::Huber, .. } => q_sa.huber_loss(&y, Reduction::Mean, 1.0),
        _ => q_sa.mse_loss(&y, Reduction::Mean),
    };
    let total = [actor_loss, selector_loss].into_iter().flatten().fold(td, |sum, l| sum + l);
    let gradient = Tensor::run_backward(&[total], &[store.flat()], false, false);
    gradient[0].copy()
}

#[test]
fn the_written_out_update_has_autograds_gradient() {
    crate::threads::init_torch_threads(Default::default());
    let cases = [
        ("CartPole-v1", "kind = \"dqn\"\nhidden = [16, 16]", "select", Space::Discrete { n: 2 }, 4),
        ("CartPole-v1", "kind = \"dqn\"\nhidden = [16, 16]\ntarget_tau = 0.01", "sum", Space::Discrete { n: 2 }, 4),
        // The ablation options through the same check: Huber loss, a hard-copied target, Keras' init,
        // and a selector on s alone with the printed denominator and Eq. 5's probability-scaled F.
        (
            "CartPole-v1",
            "kind = \"dqn\"\nhidden = [16, 16]\nloss = \"huber\"\ntarget_period = 2\ninit = \"glorot_uniform\"\n\
             [strategy]\ninput = \"state\"\ndenominator = \"printed\"\nshaping = \"probability\"",
            "select",
            Space::Discrete { n: 2 },
            4,
        ),
        (
            "Pendulum-v1",
            "kind = \"ddpg\"\nhidden = [16, 16]",
            "select",
            Space::Box { low: vec![-2.0], high: vec![2.0] },
            3,
        ),
        (
            "Pendulum-v1",
            "kind = \"ddpg\"\nhidden = [16, 16]",
            "none",
            Space::Box { low: vec![-2.0], high: vec![2.0] },
            3,
        ),
    ];
    for (env, agent, strategy, space, obs_dim) in cases {
        // The strategy's own keys, when a case has some, follow its `[strategy]` header.
        let (agent, strategy_keys) = agent.split_once("[strategy]\n").unwrap_or((agent, ""));
        let text = format!(
            "signals = [{{ name = \"a\", expr = \"0\" }}, {{ name = \"b\", expr = \"0\" }}]\n[env]\nid = \"{env}\"\n\
             [agent]\n{agent}\n[strategy]\nkind = \"{strategy}\"\n{strategy_keys}\n"
        );
        let config = RunConfig::from_toml(&text).unwrap();
        let mut agent = Agent::new(&config, obs_dim, &space, 2, 9);
        let shape = TransitionShape { obs_dim, action_dim: space.flat_dim(), num_signals: 2 };
        let batch = random_batch(&agent, shape, &space);
        // A few updates first, so that targets and the online networks differ.
        for _ in 0..3 {
            agent.update(&batch, false);
        }
        let reference = autograd_gradient(&agent, &batch);
        agent.update(&batch, false);
        let written = agent.store.grad().copy();
        let scale = reference.abs().max().double_value(&[]);
        let error = (&written - &reference).abs().max().double_value(&[]);
        assert!(scale > 0.0 && error <= 1e-5 * scale, "{env} {strategy}: max error {error} at scale {scale}");
    }
}

/// A CartPole-shaped agent from `agent` keys (and `[strategy]` keys after them).
fn cartpole_agent(agent: &str, strategy: &str) -> Agent {
    crate::threads::init_torch_threads(Default::default());
    let text = format!(
        "signals = [{{ name = \"a\", expr = \"0\" }}, {{ name = \"b\", expr = \"0\" }}]\n[env]\nid = \"CartPole-v1\"\n\
         [agent]\nkind = \"dqn\"\nhidden = [16, 16]\n{agent}\n[strategy]\n{strategy}\n"
    );
    let config = RunConfig::from_toml(&text).unwrap();
    Agent::new(&config, 4, &Space::Discrete { n: 2 }, 2, 5)
}

fn values_of(views: &[Tensor]) -> Vec<f32> {
    views.iter().flat_map(|v| Vec::<f32>::try_from(v.flatten(0, -1)).unwrap()).collect()
}

#[test]
fn a_hard_target_is_copied_every_period_updates_and_only_then() {
    let mut agent = cartpole_agent("target_period = 3", "kind = \"none\"");
    let shape = TransitionShape { obs_dim: 4, action_dim: 1, num_signals: 2 };
    let batch = random_batch(&agent, shape, &Space::Discrete { n: 2 });
    let initial = values_of(agent.store.target_views());
    for update in 1..=6 {
        agent.update(&batch, false);
        let (online, target) = (values_of(agent.store.online_views()), values_of(agent.store.target_views()));
        if update % 3 == 0 {
            assert_eq!(online, target, "update {update} copies");
        } else {
            assert_ne!(online, target, "update {update} does not");
        }
        if update < 3 {
            assert_eq!(target, initial, "the target stays at the initial parameters until the first copy");
        }
    }
}

#[test]
fn glorot_init_reaches_every_network_of_the_run() {
    let agent = cartpole_agent("init = \"glorot_uniform\"", "kind = \"select\"");
    for segment in agent.store.named_tensors().iter().filter(|(name, _)| !name.contains('/')) {
        let (name, tensor) = segment;
        if name.ends_with(".bias") {
            assert_eq!(tensor.abs().max().double_value(&[]), 0.0, "{name}");
        } else {
            assert!(tensor.abs().max().double_value(&[]) > 0.0, "{name}");
        }
    }
    assert!(agent.store.named_tensors().iter().any(|(name, _)| name.starts_with("selector.")));
}
