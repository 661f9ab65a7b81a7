use super::*;
use rewardmux_learn::agent::LearnerConfig;

fn strategy_of(run: &PlannedRun) -> StrategyConfig {
    StrategyConfig::of(&run.config).unwrap()
}

const BASE: &str = r#"
    signals = "paper-cartpole"
    [env]
    id = "CartPole-v1"
    [agent]
    kind = "dqn"
    [strategy]
    kind = "select"
    lr = 0.005
    [train]
    budget = { episodes = 1000 }
"#;

#[test]
fn plans_every_cell_strategy_and_seed_from_the_base_config() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("base.toml"), BASE).unwrap();
    let experiment = ExperimentConfig::from_toml(
        r#"
        seeds = [3, 4]
        [[cells]]
        label = "CartPole"
        config = "base.toml"
        strategies = ["none", "select", "asr"]
        episodes = 20
        paper = { select = { episodes = 602, return = 1000.0 } }
        "#,
    )
    .unwrap();
    let runs = experiment.plan(dir.path()).unwrap();
    let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(names.len(), 6);
    assert_eq!(names[..3], ["CartPole-none-seed3", "CartPole-none-seed4", "CartPole-select-seed3"]);
    assert!(runs.iter().all(|r| r.config.train.budget == Budget::Episodes(20)));
    assert_eq!(runs[1].config.train.seed, 4);
    assert_eq!(strategy_of(&runs[0]), StrategyConfig::default_named("none").unwrap());
    // The base's own strategy keeps its settings; another strategy starts from its defaults.
    assert!(matches!(strategy_of(&runs[2]), StrategyConfig::Select(c) if c.lr == 0.005));
    assert_eq!(strategy_of(&runs[4]), StrategyConfig::Asr(Default::default()));
    assert_eq!(experiment.cells[0].paper["select"].episodes, 602);
}

#[test]
fn overrides_change_one_key_of_the_base_and_references_name_a_cell() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("base.toml"), BASE).unwrap();
    let experiment = ExperimentConfig::from_toml(
        r#"
        seeds = [0]
        [[cells]]
        label = "paper"
        config = "base.toml"
        strategies = ["select"]
        [[cells]]
        label = "no-floor"
        config = "base.toml"
        strategies = ["select"]
        reference = "paper"
        overrides = { agent = { epsilon_min = 0.0 }, strategy = { denominator = "printed" } }
        "#,
    )
    .unwrap();
    let runs = experiment.plan(dir.path()).unwrap();
    let (paper, ablated) = (&runs[0].config, &runs[1].config);
    let parsed = |c: &RunConfig| LearnerConfig::from_table(&c.agent).unwrap();
    let (LearnerConfig::Dqn(a), LearnerConfig::Dqn(b)) = (parsed(paper), parsed(ablated)) else { panic!() };
    assert_eq!((a.epsilon_min, b.epsilon_min), (0.01, 0.0));
    assert_eq!(b.epsilon_decay, a.epsilon_decay, "the rest of [agent] is the base's");
    let strategy = ablated.strategy.0.clone();
    assert_eq!(
        (strategy["lr"].as_float(), strategy["denominator"].as_str()),
        (Some(0.005), Some("printed")),
        "merged into the base's strategy"
    );
    let bad = "seeds = [0]\n[[cells]]\nlabel = \"a\"\nconfig = \"x\"\nstrategies = [\"none\"]\nreference = \"b\"";
    assert!(ExperimentConfig::from_toml(bad).unwrap_err().to_string().contains("another cell's label"));
}

#[test]
fn rejects_what_would_make_an_ambiguous_grid() {
    let cell = |label: &str, strategies: &str| {
        format!("[[cells]]\nlabel = {label:?}\nconfig = \"x.toml\"\nstrategies = {strategies}\n")
    };
    let cases = [
        (format!("seeds = [1, 1]\n{}", cell("a", r#"["none"]"#)), "seeds repeat"),
        (format!("seeds = [1]\n{}{}", cell("a", r#"["none"]"#), cell("a", r#"["sum"]"#)), "labels repeat"),
        (format!("seeds = [1]\n{}", cell("a/b", r#"["none"]"#)), "must be letters"),
        (format!("seeds = [1]\n{}", cell("a", r#"["none", "none"]"#)), "once each"),
        (format!("seeds = [1]\n{}", cell("a", r#"["greedy"]"#)), "unknown strategy"),
        ("seeds = []\ncells = []".to_owned(), "at least one seed"),
    ];
    for (text, expected) in cases {
        let error = ExperimentConfig::from_toml(&text).unwrap_err().to_string();
        assert!(error.contains(expected), "{text}\n→ {error}");
    }
}

#[test]
fn a_table_whose_kind_changes_is_replaced_and_comparisons_name_real_arms() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("base.toml"), BASE).unwrap();
    let cell = "[[cells]]\nlabel = \"c\"\nconfig = \"base.toml\"\nstrategies = [\"sum\", \"select\"]\n\
                thresholds = [475.0]\noverrides = { strategy = { kind = \"sum\", weights = [1.0, 0.0] } }\n";
    let experiment = ExperimentConfig::from_toml(&format!(
        "seeds = [0]\noverrides = {{ train = {{ eval_every = 50 }} }}\n{cell}\
         [[comparisons]]\na = \"c/select\"\nb = \"c/sum\"\nmetric = \"episodes_to:475\"\n"
    ))
    .unwrap();
    let runs = experiment.plan(dir.path()).unwrap();
    // The base's select table (lr = 0.005) is replaced, not merged: sum has no lr.
    let StrategyConfig::Sum(sum) = strategy_of(&runs[0]) else { panic!() };
    assert_eq!((sum.weights, sum.scale), (Some(vec![1.0, 0.0]), 1.0));
    assert_eq!(runs[0].config.train.eval_every, 50, "experiment-wide overrides reach every run");
    assert_eq!(experiment.comparison_metric(&experiment.comparisons[0]), Ok(Metric::EpisodesTo(475.0)));
    let with = |comparison: &str| ExperimentConfig::from_toml(&format!("seeds = [0]\n{cell}{comparison}"));
    let cases = [
        ("[[comparisons]]\na = \"c/asr\"\nb = \"c/sum\"", "names no arm"),
        ("[[comparisons]]\na = \"c/sum\"\nb = \"c/sum\"", "against itself"),
        ("[[comparisons]]\na = \"c/select\"\nb = \"c/sum\"\nmetric = \"auc\"", "unknown metric"),
        ("[[comparisons]]\na = \"c/select\"\nb = \"c/sum\"\nmetric = \"episodes_to:200\"", "thresholds"),
    ];
    for (comparison, expected) in cases {
        let error = with(comparison).unwrap_err().to_string();
        assert!(error.contains(expected), "{comparison}\n→ {error}");
    }
}

#[test]
fn a_missing_base_config_names_the_cell_and_the_path() {
    let experiment = ExperimentConfig::from_toml(
        "seeds = [0]\n[[cells]]\nlabel = \"a\"\nconfig = \"nope.toml\"\nstrategies = [\"none\"]",
    )
    .unwrap();
    let error = experiment.plan(Path::new("/nonexistent")).unwrap_err().to_string();
    assert!(error.contains("cell a") && error.contains("nope.toml"), "{error}");
}
