//! The trainer on real environments and real libtorch: strategies that must agree do, runs repeat
//! bit for bit from a seed, checkpoints round-trip, and a short run learns (generous smoke bound).

use rewardmux_actor::RunConfig;
use rewardmux_actor::config::Budget;
use rewardmux_learn::Trainer;
use rewardmux_learn::threads::init_torch_threads;

fn cartpole(strategy: &str, signals: &str, steps: u64) -> RunConfig {
    init_torch_threads(Default::default());
    let text = format!(
        r#"
        signals = {signals}
        [env]
        id = "CartPole-v1"
        [agent]
        kind = "dqn"
        hidden = [32, 32]
        [strategy]
        {strategy}
        [train]
        seed = 7
        budget = {{ steps = {steps} }}
        "#
    );
    RunConfig::from_toml(&text).unwrap()
}

fn weights_after(config: RunConfig) -> (Vec<f32>, Vec<f64>) {
    let mut trainer = Trainer::new(config).unwrap();
    trainer.run(|_| {}).unwrap();
    let mut w = Vec::new();
    trainer.agent().policy_weights(&mut w);
    (w, trainer.returns().to_vec())
}

const ONE_SIGNAL: &str = r#"[{ name = "angle", expr = "-10 * abs(pole_angle)" }]"#;

#[test]
fn sum_and_select_agree_with_one_signal() {
    let sum = weights_after(cartpole(r#"kind = "sum""#, ONE_SIGNAL, 400));
    for mode in ["argmax", "probability", "mixture"] {
        let select = weights_after(cartpole(&format!("kind = \"select\"\nshaping = \"{mode}\""), ONE_SIGNAL, 400));
        assert_eq!(sum, select, "select ({mode}) with one signal must be sum with one signal");
    }
}

#[test]
fn none_equals_sum_with_zero_scale() {
    let none = weights_after(cartpole(r#"kind = "none""#, r#""paper-cartpole""#, 300));
    let zero = weights_after(cartpole("kind = \"sum\"\nscale = 0.0", r#""paper-cartpole""#, 300));
    assert_eq!(none, zero);
    let shaped = weights_after(cartpole(r#"kind = "sum""#, r#""paper-cartpole""#, 300));
    assert_ne!(none.0, shaped.0, "shaping must change the updates");
}

#[test]
fn same_seed_same_first_thousand_updates() {
    let config = cartpole(r#"kind = "select""#, r#""paper-cartpole""#, 1064);
    let dir_a = tempfile::tempdir().unwrap();
    let dir_b = tempfile::tempdir().unwrap();
    let run = |dir: &std::path::Path| {
        let mut t = Trainer::new(config.clone()).unwrap();
        t.write_to(dir, false).unwrap();
        let summary = t.run(|_| {}).unwrap();
        let mut w = Vec::new();
        t.agent().policy_weights(&mut w);
        (summary.updates, w, std::fs::read_to_string(dir.join("updates.jsonl")).unwrap())
    };
    let (updates_a, w_a, log_a) = run(dir_a.path());
    let (updates_b, w_b, log_b) = run(dir_b.path());
    assert!(updates_a >= 1000, "{updates_a}");
    assert_eq!(updates_a, updates_b);
    assert_eq!(w_a, w_b);
    assert_eq!(log_a, log_b);
    assert!(log_a.lines().count() >= 10);
    let mut other = config.clone();
    other.train.seed = 8;
    assert_ne!(weights_after(other).0, w_a);
}

#[test]
fn checkpoint_round_trip_continues_bit_identically() {
    let mut config = cartpole(r#"kind = "select""#, r#""paper-cartpole""#, 300);
    config.train.budget = Budget::Steps(300);
    let dir = tempfile::tempdir().unwrap();
    let mut original = Trainer::new(config.clone()).unwrap();
    original.run(|_| {}).unwrap();
    original.save_checkpoint(dir.path()).unwrap();
    let mut restored = Trainer::new(config.clone()).unwrap();
    restored.load_checkpoint(dir.path()).unwrap();
    assert_eq!(restored.replay(), original.replay());
    assert_eq!(restored.returns(), original.returns());
    let (mut a, mut b) = (Vec::new(), Vec::new());
    original.agent().policy_weights(&mut a);
    restored.agent().policy_weights(&mut b);
    assert_eq!(a, b);
    // Both continue from the same replay, optimiser and generator state; environments restart their
    // episodes on load, so compare the learner on the same steps: reset the original's episodes too
    // by restoring it from the same checkpoint.
    let mut original = Trainer::new(config).unwrap();
    original.load_checkpoint(dir.path()).unwrap();
    for _ in 0..100 {
        original.step().unwrap();
        restored.step().unwrap();
    }
    original.agent().policy_weights(&mut a);
    restored.agent().policy_weights(&mut b);
    assert_eq!(a, b);
}

#[test]
fn truncation_is_not_termination_in_replay() {
    let mut config = cartpole(r#"kind = "none""#, r#""paper-cartpole""#, 40);
    config.env.max_episode_steps = Some(5);
    let dqn = rewardmux_learn::agent::dqn::Config {
        epsilon_start: 0.0,
        epsilon_min: 0.0,
        batch_size: 8,
        ..Default::default()
    };
    config.agent = rewardmux_learn::agent::LearnerConfig::Dqn(dqn).to_table();
    config.train.learning_starts = Some(8);
    let mut trainer = Trainer::new(config).unwrap();
    trainer.run(|_| {}).unwrap();
    let replay = trainer.replay();
    // Every 5th transition ends an episode by the time limit; CartPole does not fall in 5 steps.
    let terminal = (0..replay.len()).filter(|&i| replay.get(i).terminated).count();
    assert_eq!(trainer.returns().len(), 8);
    assert_eq!(terminal, 0, "truncated transitions must keep their bootstrap");
}

#[test]
fn ddpg_with_every_strategy_runs_finite() {
    for strategy in [
        r#"kind = "none""#,
        r#"kind = "sum""#,
        r#"kind = "select""#,
        "kind = \"asr\"\ninterval = 20\nmode = \"selection\"",
    ] {
        init_torch_threads(Default::default());
        let config = RunConfig::from_toml(&format!(
            r#"
            signals = "paper-pendulum"
            [env]
            id = "Pendulum-v1"
            [agent]
            kind = "ddpg"
            hidden = [32, 32]
            [strategy]
            {strategy}
            [train]
            budget = {{ episodes = 2 }}
            metrics_interval = 50
            "#
        ))
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut trainer = Trainer::new(config).unwrap();
        trainer.write_to(dir.path(), false).unwrap();
        let summary = trainer.run(|_| {}).unwrap();
        assert_eq!(summary.env_steps, 400);
        assert_eq!(summary.updates, 400 - 63, "one update per step once replay holds 64");
        let log = std::fs::read_to_string(dir.path().join("updates.jsonl")).unwrap();
        for line in log.lines() {
            let row: serde_json::Value = serde_json::from_str(line).unwrap();
            for key in ["td_loss", "actor_loss", "selector_loss"] {
                assert!(row[key].as_f64().unwrap().is_finite(), "{strategy}: {line}");
            }
        }
        let mut w = Vec::new();
        trainer.agent().policy_weights(&mut w);
        assert!(w.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn cartpole_selection_learns_smoke() {
    let mut config = cartpole(r#"kind = "select""#, r#""paper-cartpole""#, 1); // the budget is set below
    config.train.budget = Budget::Episodes(120);
    let mut trainer = Trainer::new(config).unwrap();
    let summary = trainer.run(|_| {}).unwrap();
    let returns = trainer.returns();
    let first: f64 = returns[..20].iter().sum::<f64>() / 20.0;
    let best = summary.convergence.unwrap().value;
    // Random play lasts ~20 steps; a generous bound that still fails if nothing is learned.
    assert!(best > 2.0 * first && best > 60.0, "first 20 mean {first}, best moving average {best}");
}

#[test]
fn saved_networks_reload_into_a_fresh_trainer_with_the_same_policy_and_selector() {
    let config = RunConfig::from_toml(
        r#"
        signals = "paper-mountaincar"
        [env]
        id = "MountainCarContinuous-v0"
        [agent]
        kind = "ddpg"
        hidden = [32, 32]
        [strategy]
        kind = "select"
        [train]
        budget = { steps = 300 }
        "#,
    )
    .unwrap();
    init_torch_threads(Default::default());
    let mut trained = Trainer::new(config.clone()).unwrap();
    trained.run(|_| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("networks.safetensors");
    trained.agent().save_networks(&file).unwrap();

    // A grid of (position, velocity) observations.
    let obs: Vec<f32> =
        (0..400).flat_map(|k| [-1.2 + 1.8 * (k % 20) as f32 / 19.0, -0.07 + 0.14 * (k / 20) as f32 / 19.0]).collect();
    let mut fresh = Trainer::new(config).unwrap();
    let before = fresh.agent().selector_choices(&obs, 2).unwrap();
    fresh.load_networks(&file).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    trained.agent().policy_weights(&mut a);
    fresh.agent().policy_weights(&mut b);
    assert_eq!(a, b);
    let choices = trained.agent().selector_choices(&obs, 2).unwrap();
    assert_eq!(fresh.agent().selector_choices(&obs, 2).unwrap(), choices);
    assert!(choices.iter().all(|&c| c < 3));
    assert_ne!(before, choices, "300 updates change what an untrained selector picks somewhere on the grid");
}

#[test]
fn the_reported_td_loss_is_the_td_loss_alone() {
    // With the shaping scale at 0, `select` trains the Q network exactly as `none` does (the selector's
    // parameters are apart, Adam is per element), so their TD losses agree update by update; a TD loss
    // that also counted the selector's cross-entropy would not.
    let td_losses = |strategy: &str| {
        let mut config = cartpole(strategy, r#""paper-cartpole""#, 300);
        config.train.metrics_interval = 1;
        let dir = tempfile::tempdir().unwrap();
        let mut trainer = Trainer::new(config).unwrap();
        trainer.write_to(dir.path(), false).unwrap();
        trainer.run(|_| {}).unwrap();
        let log = std::fs::read_to_string(dir.path().join("updates.jsonl")).unwrap();
        log.lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["td_loss"].as_f64().unwrap())
            .collect::<Vec<_>>()
    };
    let (none, select) = (td_losses(r#"kind = "none""#), td_losses("kind = \"select\"\nscale = 0.0"));
    assert_eq!(none.len(), 300 - 63);
    assert_eq!(none, select);
}

#[test]
fn updates_per_environment_step_follow_the_replay_ratio() {
    // Updates start with the step that fills replay to `learning_starts` (64): steps 64…300 train.
    for (ratio, expected) in [(1.0, 237), (2.0, 2 * 237), (0.25, 237 / 4)] {
        let mut config = cartpole(r#"kind = "none""#, r#""paper-cartpole""#, 300);
        config.train.replay_ratio = ratio;
        let mut trainer = Trainer::new(config).unwrap();
        let summary = trainer.run(|_| {}).unwrap();
        assert_eq!(summary.env_steps, 300);
        let updates = trainer.agent().updates() as i64;
        assert!((updates - expected as i64).abs() <= 1, "replay_ratio {ratio}: {updates} updates, expected {expected}");
    }
}

#[test]
fn greedy_evaluation_leaves_training_untouched_and_plays_without_exploration() {
    let plain = cartpole(r#"kind = "select""#, r#""paper-cartpole""#, 3000);
    let mut evaluated = plain.clone();
    evaluated.train.eval_every = 5;
    evaluated.train.eval_episodes = 3;
    let dir = tempfile::tempdir().unwrap();
    let mut trainer = Trainer::new(evaluated).unwrap();
    trainer.write_to(dir.path(), false).unwrap();
    trainer.run(|_| {}).unwrap();
    let mut weights = Vec::new();
    trainer.agent().policy_weights(&mut weights);
    assert_eq!(weights_after(plain), (weights, trainer.returns().to_vec()), "evaluation draws nothing of training's");
    let path = dir.path().join(rewardmux_learn::evaluation::EVALUATION_FILE);
    let means = rewardmux_learn::evaluation::read_evaluation_means(&path).unwrap();
    let expected: Vec<u64> = (1..).map(|k| 5 * k).take_while(|&e| e <= trainer.returns().len() as u64).collect();
    assert_eq!(means.iter().map(|m| m.0).collect::<Vec<_>>(), expected, "one evaluation every 5 episodes");
    // Greedy and freshly seeded each time: the same policy gives the same returns.
    let again = trainer.evaluate().unwrap();
    assert_eq!(again, trainer.evaluate().unwrap());
    assert!(means.iter().all(|m| m.1 >= 1.0), "{means:?}");
}

#[test]
fn an_update_that_would_make_a_parameter_non_finite_changes_nothing_and_is_counted() {
    // What the bound on values cannot catch: an absurd learning rate. Each Adam step would put an
    // infinity into the parameters; instead every such step is refused whole, so the networks stay at
    // their (finite) initial values, the policy can be published and the run checkpointed.
    let mut config = cartpole(r#"kind = "select""#, r#""paper-cartpole""#, 400);
    config.agent.0.insert("lr".into(), toml::Value::from(1e38));
    let mut trainer = Trainer::new(config).unwrap();
    let mut before = Vec::new();
    trainer.agent().policy_weights(&mut before);
    trainer.run(|_| {}).unwrap();
    let agent = trainer.agent();
    assert!(agent.updates() > 300 && agent.skipped_updates() > 0, "{} of {}", agent.skipped_updates(), agent.updates());
    assert!(agent.all_finite());
    let mut after = Vec::new();
    agent.policy_weights(&mut after);
    assert!(after.iter().all(|w| w.is_finite()));
    let dir = tempfile::tempdir().unwrap();
    trainer.save_checkpoint(dir.path()).unwrap();
}

/// `selection.csv` holds what chose each target: every row's distances recompute from its δ and ΔΦ
/// by Eq. 6 (or the plain distance), and its target is their minimum.
#[test]
fn the_selection_log_recomputes_every_target() {
    for (denominator, eq6) in [("discounted", true), ("none", false)] {
        let strategy = format!("kind = \"select\"\ndenominator = \"{denominator}\"");
        let mut config = cartpole(&strategy, r#""paper-cartpole""#, 464);
        config.train.selection_log_every = 50;
        let dir = tempfile::tempdir().unwrap();
        let mut trainer = Trainer::new(config).unwrap();
        trainer.write_to(dir.path(), false).unwrap();
        trainer.run(|_| {}).unwrap();
        trainer.flush().unwrap();
        let text = std::fs::read_to_string(dir.path().join("selection.csv")).unwrap();
        let mut lines = text.lines();
        let header = "update,row,delta,dphi_pole_angle,dphi_cart_position,distance_pole_angle,distance_cart_position,target,choice";
        assert_eq!(lines.next(), Some(header));
        let rows: Vec<Vec<f32>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
        // 400 updates (464 steps, the first 64 fill replay), every 50th logged, 64 rows each.
        assert_eq!(rows.len(), 8 * 64, "{denominator}");
        let updates: std::collections::BTreeSet<u32> = rows.iter().map(|r| r[0] as u32).collect();
        assert_eq!(updates, (1..=8).map(|k| 50 * k).collect(), "{denominator}");
        for row in &rows {
            let (delta, dphi, distance) = (row[2], &row[3..5], &row[5..7]);
            for (&p, &d) in dphi.iter().zip(distance) {
                let expected = if eq6 { (delta - p).abs() * (1.0 / (p.abs() + 0.001)) } else { (delta - p).abs() };
                assert_eq!(d, expected, "{denominator}: {row:?}");
            }
            let nearest = if distance[1] < distance[0] { 1.0 } else { 0.0 };
            assert_eq!(row[7], nearest, "{denominator}: the target is the nearest signal: {row:?}");
        }
    }
}
