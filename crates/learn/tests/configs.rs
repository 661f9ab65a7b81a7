//! Every shipped run config parses, validates and builds a trainer; bad configs fail with reasons.

use rewardmux_actor::RunConfig;
use rewardmux_learn::Trainer;

#[test]
fn every_shipped_config_builds_a_trainer() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut files = Vec::new();
    for dir in [root.clone(), root.join("paper")] {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                files.push(path);
            }
        }
    }
    assert!(files.len() >= 9, "{files:?}");
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let config = RunConfig::from_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Trainer::new(config).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}

#[test]
fn inconsistent_configs_are_rejected_with_reasons() {
    let base = |agent: &str, env: &str, extra: &str| {
        format!("signals = \"paper-cartpole\"\n[env]\nid = \"{env}\"\n[agent]\nkind = \"{agent}\"\n{extra}")
    };
    // As the learner and the commands read a config: acting's checks, then the strategy's.
    let err = |text: String| RunConfig::from_toml(&text).and_then(rewardmux_learn::normalize).unwrap_err().to_string();
    assert!(err(base("ddpg", "CartPole-v1", "")).contains("ddpg needs continuous actions"));
    assert!(err(base("dqn", "CartPole-v1", "batch_size = 0")).contains("batch size 0"));
    assert!(err(base("dqn", "CartPole-v1", "gamma = 1.5")).contains("gamma 1.5"));
    assert!(err(base("dqn", "CartPole-v1", "learning_rate = 0.1")).contains("unknown field `learning_rate`"));
    assert!(
        err(base("dqn", "CartPole-v1", "[strategy]\nkind = \"sum\"\nweights = [1.0]"))
            .contains("1 weights for 2 signals")
    );
    assert!(err(base("dqn", "Nope-v0", "")).contains("unknown environment"));
    let borrowed = err(base("dqn", "CartPole-v1", "").replace("paper-cartpole", "paper-pendulum"));
    assert!(borrowed.contains("\"paper-pendulum\" is made for Pendulum-v1, not CartPole-v1"), "{borrowed}");
    assert!(err(base("dqn", "CartPole-v1", "target_tau = 0.01\ntarget_period = 100")).contains("exclude each other"));
    assert!(err(base("dqn", "CartPole-v1", "target_period = 0")).contains("target_period must be at least 1"));
    assert!(err(base("dqn", "CartPole-v1", "target_tau = 2.0")).contains("outside (0, 1]"));
    assert!(err(base("dqn", "CartPole-v1", "loss = \"l1\"")).contains("unknown variant `l1`"));
    let no_signals = "[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\n[strategy]\nkind = \"select\"\n";
    assert!(err(no_signals.into()).contains("needs at least one shaping signal"));
    assert!(
        err(base("dqn", "CartPole-v1", "[strategy]\nkind = \"none\"\nscale = 5.0")).contains("unknown field `scale`")
    );
    assert!(
        err(base("dqn", "CartPole-v1", "[strategy]\nkind = \"asr\"\ninterval = 0"))
            .contains("interval must be at least 1")
    );
    let extra = err(base("dqn", "CartPole-v1", "").replace(
        "signals = \"paper-cartpole\"",
        "signals = [{ name = \"a\", expr = \"-abs(pole_angle)\", weight = 2 }]",
    ));
    assert!(extra.contains("signal 1: unknown field `weight`, expected `name` or `expr`"), "{extra}");
    let unknown = err(base("dqn", "CartPole-v1", "[strategy]\nkind = \"best\""));
    assert!(unknown.contains("unknown strategy \"best\"") && unknown.contains("none, sum, select, asr"), "{unknown}");
    for (keys, expected) in [
        ("epsilon_decay_steps = 0", "epsilon_decay_steps must be at least 1"),
        ("max_grad_norm = 0.0", "max_grad_norm 0 must be positive"),
        ("max_grad_norm = nan", "max_grad_norm NaN must be positive"),
    ] {
        assert!(err(base("dqn", "CartPole-v1", keys)).contains(expected), "{keys}");
    }
    let pendulum =
        |agent: &str, keys: &str| base(agent, "Pendulum-v1", keys).replace("paper-cartpole", "paper-pendulum");
    assert!(err(pendulum("dqn", "")).contains("dqn needs discrete actions; Pendulum-v1 has continuous ones"));
    for (keys, expected) in [
        ("policy_delay = 0", "agent td3: policy_delay must be at least 1"),
        ("policy_noise = -0.1", "policy_noise -0.1 must be finite and at least 0"),
        ("tau = 0.0", "tau 0 is outside (0, 1]"),
        ("ou_sigma = 0.2", "unknown field `ou_sigma`"),
    ] {
        let message = err(pendulum("td3", &format!("{keys}\n[train]\nlearning_starts = 256")));
        assert!(message.contains(expected), "{keys}: {message}");
    }
    for (keys, expected) in [
        ("alpha = 0.0", "agent sac: alpha 0 must be positive and finite"),
        ("target_entropy = inf", "target_entropy inf must be finite"),
    ] {
        let message = err(pendulum("sac", &format!("{keys}\n[train]\nlearning_starts = 256")));
        assert!(message.contains(expected), "{keys}: {message}");
    }
    let unknown = err(base("ppo", "CartPole-v1", ""));
    assert!(unknown.contains("unknown agent kind \"ppo\": the agents are dqn, ddpg, td3, sac"), "{unknown}");
}

#[test]
fn hidden_widths_of_zero_below_or_beyond_memory_are_refused_for_every_learner_and_the_selector() {
    let config = |agent: &str, env: &str, signals: &str, hidden: &str, strategy: &str| {
        format!(
            "signals = \"{signals}\"\n[env]\nid = \"{env}\"\n[agent]\nkind = \"{agent}\"\nhidden = {hidden}\n\
             [strategy]\nkind = \"select\"\n{strategy}\n[train]\nlearning_starts = 256\n"
        )
    };
    let read = |text: String| RunConfig::from_toml(&text).and_then(rewardmux_learn::normalize);
    let learners = [
        ("dqn", "CartPole-v1", "paper-cartpole"),
        ("ddpg", "Pendulum-v1", "paper-pendulum"),
        ("td3", "Pendulum-v1", "paper-pendulum"),
        ("sac", "Pendulum-v1", "paper-pendulum"),
    ];
    for (agent, env, signals) in learners {
        // The widest allowed is only checked here, never built (1 GiB).
        read(config(agent, env, signals, "[16384, 16384]", "")).unwrap();
        for (hidden, expected) in [
            ("[0]", "hidden width 0 is outside 1 ..= 16384"),
            ("[64, -1]", "hidden width -1 is outside"),
            ("[100000000]", "hidden width 100000000 is outside"),
            ("[16384, 16384, 16384]", "hidden widths [16384, 16384, 16384] hold 536870912 weights between them"),
        ] {
            let error = read(config(agent, env, signals, hidden, "")).unwrap_err().to_string();
            assert!(error.contains(&format!("agent {agent}: {expected}")), "{agent} {hidden}: {error}");
        }
    }
    let error = read(config("dqn", "CartPole-v1", "paper-cartpole", "[64]", "hidden = [0]")).unwrap_err().to_string();
    assert!(error.contains("strategy select: selector hidden width 0 is outside 1 ..= 16384"), "{error}");
}

#[test]
fn settings_that_trained_backwards_aborted_or_never_returned_are_refused_by_name() {
    let read = |text: String| RunConfig::from_toml(&text).and_then(rewardmux_learn::normalize);
    let pendulum = |agent: &str, keys: &str| {
        format!(
            "signals = \"paper-pendulum\"\n[env]\nid = \"Pendulum-v1\"\n[agent]\nkind = \"{agent}\"\n{keys}\n\
             [train]\nlearning_starts = 256\n"
        )
    };
    let cartpole = |keys: &str| format!("signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n{keys}");
    // Every learning rate of every learner and of the selector; each accepted at a positive value.
    let rates = [
        (pendulum("ddpg", "critic_lr = -0.002"), "agent ddpg: critic_lr -0.002 must be positive and finite"),
        (pendulum("td3", "actor_lr = 0"), "agent td3: actor_lr 0 must be positive and finite"),
        (pendulum("sac", "alpha_lr = inf"), "agent sac: alpha_lr inf must be positive and finite"),
        (cartpole("[agent]\nkind = \"dqn\"\nlr = -1.0"), "agent dqn: lr -1 must be positive and finite"),
        (cartpole("[agent]\nkind = \"dqn\"\n[strategy]\nkind = \"select\"\nlr = 0.0"), "strategy select: lr 0 must be"),
    ];
    for (text, expected) in rates {
        let error = read(text.clone()).unwrap_err().to_string();
        assert!(error.contains(expected), "{expected}: {error}");
        read(
            text.replace("= -0.002", "= 0.002")
                .replace("= 0\n", "= 1\n")
                .replace("= inf", "= 0.001")
                .replace("= -1.0", "= 1.0")
                .replace("lr = 0.0", "lr = 0.5"),
        )
        .unwrap();
    }
    for (keys, expected) in [
        ("tau = 2.0", "agent ddpg: tau 2 is outside (0, 1]"),
        ("ou_theta = -0.15", "agent ddpg: ou_theta -0.15 must be finite and at least 0"),
        ("ou_dt = 0.0", "agent ddpg: ou_dt 0 must be positive and finite"),
        ("[strategy]\nkind = \"select\"\nc_eps = 0.0", "strategy select: c_eps 0 must be positive and finite"),
        ("[strategy]\nkind = \"select\"\nscale = nan", "strategy select: scale NaN must be finite"),
    ] {
        let error = read(pendulum("ddpg", keys)).unwrap_err().to_string();
        assert!(error.contains(expected), "{keys}: {error}");
    }
    read(pendulum("ddpg", "ou_sigma = 0.0")).unwrap();
    for (keys, expected) in [
        (
            "[agent]\nkind = \"dqn\"\nreplay_capacity = 1000000000000",
            "replay_capacity 1000000000000 is above 100000000",
        ),
        ("[agent]\nkind = \"dqn\"\n[train]\nreplay_ratio = 1e9", "replay_ratio 1000000000 is above 1024"),
        ("[agent]\nkind = \"dqn\"\n[train]\nnum_envs = 100000000", "num_envs 100000000 is above 4096"),
    ] {
        let error = read(cartpole(keys)).unwrap_err().to_string();
        assert!(error.contains(expected), "{keys}: {error}");
    }
}
