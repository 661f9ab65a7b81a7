//! The template `rewardmux config defaults --agent KIND` prints: a whole run config of one agent kind
//! with every default written out, the settings unset by default commented where they would go, and
//! the other strategies' tables, all read from the registries.

use rewardmux_actor::RunConfig;
use rewardmux_actor::config::ConfigError;

use rewardmux_learn::agent::LearnerConfig;
use rewardmux_learn::strategy::StrategyConfig;

/// The smallest run of `learner` (CartPole for discrete actions, Pendulum for continuous ones): what
/// `config defaults` fills in around `[agent] kind`.
fn minimal(learner: &LearnerConfig) -> String {
    let (signals, env) =
        if learner.discrete() { ("paper-cartpole", "CartPole-v1") } else { ("paper-pendulum", "Pendulum-v1") };
    format!("signals = \"{signals}\"\n[env]\nid = \"{env}\"\n[agent]\nkind = \"{}\"\n", learner.name())
}

/// The settings outside `[agent]` unset by default, as commented lines at the end of their table: an
/// example value and what leaving it out means. (table, the actions it is for: "discrete",
/// "continuous" or "" for both, setting, meaning.) Each agent's own come from its registration.
const UNSET: &[(&str, &str, &str, &str)] = &[
    ("env", "", "max_episode_steps = 1000", "Gymnasium's limit for the id"),
    ("env", "", "aliases = [\"my-wrapper\"]", "workers register under `id` only"),
    (
        "env",
        "continuous",
        "continuous_car_reward = \"minus_one_per_step\"",
        "Gymnasium's (MountainCarContinuous-v0 only)",
    ),
    ("env", "", "[env.external]", "a built-in environment; for one a Python worker steps:"),
    ("env", "", "obs_dim = 6", "set for an external environment"),
    ("env", "discrete", "action = { discrete = 3 }", "set for an external environment"),
    ("env", "continuous", "action = { low = [-1.0], high = [1.0] }", "set for an external environment"),
    ("env", "", "signals = [\"tip_height\"]", "the run's [[signals]] expressions"),
    ("env", "", "features = [\"cos_theta1\"]", "observations named obs_0, obs_1, …"),
    (
        "env",
        "",
        "worker = [\"python\", \"-m\", \"rewardmux_worker\", \"--env\", \"Acrobot-v1\"]",
        "workers start apart",
    ),
    ("env", "", "worker_dir = \"../..\"", "the config file's folder (worker's relative paths start there)"),
    ("train", "", "return_threshold = 475.0", "Gymnasium's reward_threshold for the id"),
    ("train", "", "lockstep = true", "workers act ahead, within the rate limiter"),
    ("train", "", "selection_log_every = 100", "no selection.csv (select: per-transition δ, ΔΦ, distances)"),
    ("train.budget", "", "steps = 100000", "a budget of episodes, as above (one or the other)"),
];

/// `rewardmux config defaults --agent KIND`: one whole run config of that kind (CartPole for an agent
/// of discrete actions, Pendulum for one of continuous actions, from its signals, `[env] id` and
/// `[agent] kind` alone) with every default written out and every setting unset by default commented
/// at the end of its table; then every other strategy's `[strategy]`, commented. The text is a valid
/// config as it stands (`config check` reads it).
pub fn defaults(kind: &str) -> Result<String, ConfigError> {
    let Some(learner) = LearnerConfig::default_named(kind) else {
        let known = rewardmux_learn::agent::NAMES.join(", ");
        return Err(ConfigError::Invalid(format!("unknown agent kind {kind:?} (known: {known})")));
    };
    let config = rewardmux_learn::normalize(RunConfig::from_toml(&minimal(&learner))?)?;
    let mut out = format!(
        "# Every setting of a {kind} run with its default (`rewardmux config defaults --agent {kind}`;\n\
         # docs/configuration.md says what each means). The run needs only `signals`, [env] id and [agent]\n\
         # kind; settings unset by default are commented at the end of their table.\n\n"
    );
    let strategy = StrategyConfig::of(&config)?;
    out += &with_unset_lines(&toml::to_string(&config).expect("a checked config serialises"), &learner, &strategy);
    out += "\n# The other strategies, each a [strategy] to put in place of the one above:\n";
    #[derive(serde::Serialize)]
    struct Strategy<T> {
        strategy: T,
    }
    for name in rewardmux_learn::strategy::NAMES.iter().filter(|n| **n != config.strategy.kind()) {
        let strategy = StrategyConfig::default_named(name).expect("a registered name");
        let mut text =
            toml::to_string(&Strategy { strategy: strategy.to_table() }).expect("a strategy's table serialises");
        for (setting, why) in strategy.unset_settings() {
            text += &unset_line(setting, why)[2..];
        }
        out += "#\n";
        out.extend(text.lines().filter(|l| !l.is_empty()).map(|l| format!("# {l}\n")));
    }
    Ok(out)
}

/// `# SETTING   # unset: WHY`, the comments aligned.
fn unset_line(setting: &str, why: &str) -> String {
    format!("# {setting:<40} # unset: {why}\n")
}

/// `text` (TOML as toml writes it: tables in blocks) with the unset lines of [`UNSET`] and of
/// `learner`'s and `strategy`'s registrations after each table.
fn with_unset_lines(text: &str, learner: &LearnerConfig, strategy: &StrategyConfig) -> String {
    let mut out = String::new();
    let mut table = String::new();
    let actions = if learner.discrete() { "discrete" } else { "continuous" };
    let flush = |table: &str, out: &mut String| {
        for (_, _, setting, why) in UNSET.iter().filter(|(t, k, ..)| *t == table && (k.is_empty() || *k == actions)) {
            out.push_str(&unset_line(setting, why));
        }
        let registered = match table {
            "agent" => learner.unset_settings(),
            "strategy" => strategy.unset_settings(),
            _ => &[],
        };
        for (setting, why) in registered {
            out.push_str(&unset_line(setting, why));
        }
    };
    for line in text.lines() {
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            // The blank line before the header ends the table above: its unset lines go before it.
            if out.ends_with("\n\n") {
                out.pop();
            }
            flush(&table, &mut out);
            out.push('\n');
            table = header.to_owned();
        }
        out.push_str(line);
        out.push('\n');
    }
    flush(&table, &mut out);
    out
}
