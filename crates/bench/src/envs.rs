//! `rewardmux bench envs | ingest`: single-core environment steps per second, and transitions per
//! second into a real learner over loopback.

use std::io::Write;
use std::time::{Duration, Instant};

use mujoco_rs::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rewardmux_envs::{ENV_SPECS, Env, EnvConfig, REACHER_XML, make};
use rewardmux_service::auth::as_worker;

use crate::Result;
use crate::rates::{Case, Row, median_rates, random_actions, write_rows};

/// Measures every environment (with resets at episode ends) and raw MuJoCo stepping of the Reacher model;
/// `seconds` per row.
pub fn envs(seconds: f64, json: bool, out: &mut impl Write) -> Result<()> {
    let model = MjModel::from_xml_string(REACHER_XML)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut cases = Vec::new();
    for spec in ENV_SPECS {
        let mut env = make(&EnvConfig::new(spec.id))?;
        let actions = random_actions(env.action_space(), 1024, &mut rng);
        let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
        env.reset(Some(0), &mut obs);
        let mut t = 0usize;
        cases.push(Case {
            name: spec.id.to_owned(),
            per_call: 1024,
            call: Box::new(move || {
                for _ in 0..1024 {
                    let step = env.step(&actions[t % actions.len()], &mut obs);
                    t += 1;
                    if step.terminated || step.truncated {
                        env.reset(None, &mut obs);
                    }
                }
            }),
        });
    }
    let mut data = MjData::new(&model);
    // Reacher-v5 takes two physics steps per environment step (frame skip 2).
    cases.push(Case {
        name: "raw mj_step x2 (Reacher model)".into(),
        per_call: 256,
        call: Box::new(move || {
            for _ in 0..512 {
                data.step();
            }
        }),
    });
    let rows = median_rates(cases, seconds);
    write_rows(&rows, json, "environment | steps/s (1 core)", out)
}

/// Transitions per second from a client stream into a real learner's replay over loopback, for
/// CartPole- and Reacher-shaped batches of `batch` transitions (learning held off, so only ingest runs).
pub fn ingest(total: usize, batch: usize, json: bool, out: &mut impl Write) -> Result<()> {
    use rewardmux_learner::{LearnerOptions, start_learner};
    use rewardmux_proto::v1;

    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let mut rows = Vec::new();
    for (env_id, signals, agent) in
        [("CartPole-v1", "paper-cartpole", "kind = \"dqn\""), ("Reacher-v5", "paper-reacher", "kind = \"ddpg\"")]
    {
        // learning_starts above the total: the learner only inserts, and the rate limiter never holds back.
        let config = rewardmux_actor::RunConfig::from_toml(&format!(
            "signals = \"{signals}\"\n[env]\nid = \"{env_id}\"\n[agent]\n{agent}\nreplay_capacity = {total}\n\
             [train]\nlearning_starts = {}\n",
            total + 1
        ))?;
        let env = make(&config.env)?;
        let (d, space) = (env.observation_space().flat_dim(), env.action_space().clone());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let actions: Vec<f32> = random_actions(&space, batch, &mut rng).concat();
        let dir = tempfile::tempdir()?;
        let mut options = LearnerOptions::new(config, dir.path().to_owned());
        options.max_batch_transitions = batch;
        options.checkpoint_every = 0;
        let rate = rt.block_on(async {
            let cancel = tokio_util::sync::CancellationToken::new();
            let running = start_learner(options, "127.0.0.1:0".parse()?, cancel.clone()).await?;
            let url = format!("http://{}", running.addr);
            let server = tokio::spawn(running.run());
            let mut client = rewardmux_service::transport::learner_client(&url, None, None).await?;
            let registration = client
                .register(v1::RegisterRequest { name: "bench".into(), num_envs: 1, ..Default::default() })
                .await?
                .into_inner();
            let (id, secret) = (registration.worker_id, registration.worker_secret);
            let message = v1::TransitionBatch {
                worker_id: id,
                len: batch as u32,
                obs: vec![0.01; batch * d],
                action: actions.clone(),
                reward: vec![1.0; batch],
                next_obs: vec![0.02; batch * d],
                terminated: vec![false; batch],
                truncated: vec![false; batch],
                phi: vec![-0.1; batch * 2],
                next_phi: vec![-0.2; batch * 2],
                weights_version: vec![1; batch],
                episodes: vec![],
                env_index: vec![0; batch],
            };
            let batches = total / batch;
            let start = Instant::now();
            let outbound = as_worker(tokio_stream::iter(vec![message; batches]), id, &secret);
            let mut acks = client.stream_transitions(outbound).await?.into_inner();
            while acks.message().await?.is_some() {}
            // Inserts happen in order on the learner thread: wait until the last one is in replay.
            loop {
                let s = client.get_status(v1::StatusRequest {}).await?.into_inner();
                if s.replay_len as usize >= batches * batch {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            let rate = (batches * batch) as f64 / start.elapsed().as_secs_f64();
            cancel.cancel();
            server.await??;
            Ok::<_, crate::Error>(rate)
        })?;
        rows.push(Row { name: format!("{env_id} batches of {batch}"), steps_per_s: rate });
    }
    write_rows(&rows, json, "batch | transitions/s into replay over loopback", out)
}
