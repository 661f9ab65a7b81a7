//! `rewardmux bench updates | train`: gradient updates per second alone (batch 64, one libtorch
//! thread), as a fraction of what this machine's matrix products allow, and end to end in training.

use std::io::Write;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rewardmux_actor::{RunConfig, Transitions};
use rewardmux_envs::{Env, make};
use rewardmux_learn::agent::LearnerConfig;
use rewardmux_learn::matmul::{Product, product_seconds};
use rewardmux_learn::replay::{ReplayBuffer, StagedBatch, TransitionShape};
use rewardmux_learn::strategy::{NAMES, StrategyConfig};
use rewardmux_learn::{Agent, Trainer};
use serde::Serialize;

use crate::Result;
use crate::peak::Peak;
use crate::rates::{Case, median_rates, random_actions};

/// The networks measured, for every registered learner at batch 64: 64- and 256-wide Q networks on
/// CartPole for one of discrete actions (the paper's DQN and a wider one), 2×256 networks on Pendulum
/// for one of continuous actions (the paper's DDPG). (name, environment, `[agent]` keys.)
fn update_cases() -> Vec<(String, &'static str, String)> {
    let mut cases = Vec::new();
    for kind in rewardmux_learn::agent::NAMES {
        let learner = LearnerConfig::default_named(kind).expect("a registered name");
        let (upper, keys) =
            (kind.to_uppercase(), |w: i64| format!("kind = \"{kind}\"\nhidden = [{w}, {w}]\nbatch_size = {BATCH}"));
        if learner.discrete() {
            cases.extend([64, 256].map(|w| (format!("{upper} 4-{w}-{w}-2"), "CartPole-v1", keys(w))));
        } else {
            cases.push((format!("{upper} 2x256 (Pendulum)"), "Pendulum-v1", keys(256)));
        }
    }
    cases
}

/// Every registered strategy over the paper's two signals (`none` first: the rows' baseline), then the
/// strategies of several value heads over four, whose cost grows with the heads.
fn strategy_cases() -> impl Iterator<Item = (&'static str, usize)> {
    let heads = NAMES.iter().filter(|s| StrategyConfig::default_named(s).is_some_and(|c| c.value_heads(4).is_some()));
    NAMES.iter().map(|&s| (s, 2)).chain(heads.map(|&s| (s, 4)))
}

/// The strategy rows of agent `name` to time, with their labels: those whose row name contains `only`,
/// and `none` first (their baseline) if any does; all without `only`.
fn timed_strategies(name: &str, only: Option<&str>) -> Vec<(&'static str, usize, String)> {
    let labelled: Vec<_> = strategy_cases()
        .map(|(strategy, signals)| {
            let label = if signals == 2 { strategy.to_string() } else { format!("{strategy} ({signals} signals)") };
            (strategy, signals, label)
        })
        .collect();
    let named = |label: &str| only.is_none_or(|only| format!("{name} {label}").contains(only));
    if !labelled.iter().any(|(_, _, label)| named(label)) {
        return Vec::new();
    }
    labelled.into_iter().filter(|(strategy, _, label)| *strategy == "none" || named(label)).collect()
}

/// The run's signals: the paper's two for the environment, or `count` potentials of the observation.
fn signals_toml(env_id: &str, count: usize) -> String {
    if count == 2 {
        let paper = if env_id == "CartPole-v1" { "paper-cartpole" } else { "paper-pendulum" };
        return format!("signals = \"{paper}\"");
    }
    // Both environments name their pole's angle so.
    let signals: Vec<String> =
        (1..=count).map(|k| format!("{{ name = \"s{k}\", expr = \"{k} * pole_angle * pole_angle\" }}")).collect();
    format!("signals = [{}]", signals.join(", "))
}

/// Minibatch size of every row.
const BATCH: i64 = 64;

/// The updates whose products a row's bound averages: a multiple of every delay in the configs timed
/// (TD3's actor steps every second update), so each kind of update counts in its share.
const BOUND_UPDATES: u64 = 12;

/// One row of `bench updates`.
#[derive(Serialize)]
struct UpdateRow {
    name: String,
    updates_per_s: f64,
    /// This row's time per update over its strategy's `none` row's.
    vs_none: f64,
    /// Floating-point operations of the matrix products of an update, on average.
    matmul_flop: f64,
    /// The update rate the matrix products alone would allow, at the product rates measured in this
    /// run on the same shapes.
    bound_per_s: f64,
    /// `updates_per_s / bound_per_s`.
    bound_fraction: f64,
    /// The products' floating-point operations per second: `updates_per_s × matmul_flop`.
    flop_per_s: f64,
    /// `flop_per_s` over the core's FMA peak measured in this run ([`crate::peak`]).
    peak_fraction: f64,
    /// The instructions the peak was measured with.
    peak_kind: &'static str,
}

/// A replay of 10 000 random transitions of `config`'s shapes, with `signals` signals.
fn random_replay(
    config: &RunConfig,
    signals: usize,
    rng: &mut ChaCha8Rng,
) -> Result<(ReplayBuffer, rewardmux_envs::Space)> {
    let env = make(&config.env)?;
    let space = env.action_space().clone();
    let shape = TransitionShape {
        obs_dim: env.observation_space().flat_dim(),
        action_dim: space.flat_dim(),
        num_signals: signals,
    };
    let mut replay = ReplayBuffer::new(shape, 10_000);
    for action in &random_actions(&space, 10_000, rng) {
        let mut floats = || -> Vec<f32> { (0..shape.obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect() };
        let (obs, next_obs) = (floats(), floats());
        let phi: Vec<f32> = (0..2 * signals).map(|_| rng.random_range(-1.0..1.0)).collect();
        replay.add(&Transitions {
            obs: &obs,
            action,
            reward: &[1.0],
            next_obs: &next_obs,
            terminated: &[rng.random_bool(0.05)],
            truncated: &[false],
            phi: &phi[..signals],
            next_phi: &phi[signals..],
        });
    }
    Ok((replay, space))
}

/// Gradient updates per second (batch 64, sampling and staging included) for each agent and strategy,
/// on a replay of random transitions of the environment's shapes; `seconds` per row. With `only`, the
/// rows whose name contains it, each with its agent's `none` row.
pub fn updates(seconds: f64, only: Option<&str>, json: bool, out: &mut impl Write) -> Result<()> {
    let (mut cases, mut products, mut none_rows) = (Vec::new(), Vec::new(), Vec::new());
    for (name, env_id, agent) in update_cases() {
        let none_row = cases.len();
        for (strategy, signals, label) in timed_strategies(&name, only) {
            let config = RunConfig::from_toml(&format!(
                "{}\n[env]\nid = \"{env_id}\"\n[agent]\n{agent}\n[strategy]\nkind = \"{strategy}\"\n",
                signals_toml(env_id, signals)
            ))?;
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let (replay, space) = random_replay(&config, signals, &mut rng)?;
            // Value heads fit discrete actions only: a continuous learner has no such row.
            let Ok(mut agent) = Agent::new(&config, replay.shape().obs_dim, &space, signals, 0) else { continue };
            products.push((1..=BOUND_UPDATES).map(|u| agent.matmul_products(BATCH, u)).collect::<Vec<_>>());
            none_rows.push(none_row);
            let (mut indices, mut staged) = (Vec::new(), StagedBatch::default());
            cases.push(Case {
                name: format!("{name} {label}"),
                per_call: 1,
                call: Box::new(move || {
                    replay.sample_indices(&mut rng, BATCH as usize, &mut indices);
                    replay.stage(&indices, &agent.stage_spec(), &mut staged);
                    agent.update(&staged, false);
                }),
            });
        }
    }
    let timed = product_seconds(products.iter().flatten().flatten().copied());
    let (peak, avx2) = (crate::peak::fma_peak(), crate::peak::avx2_peak());
    let rows = median_rates(cases, seconds);
    let rows: Vec<UpdateRow> = rows
        .iter()
        .zip(&products)
        .enumerate()
        .map(|(i, (row, products))| {
            let none = &rows[none_rows[i]];
            let updates = products.len() as f64;
            let bound_seconds = products.iter().flatten().map(|p| timed[p]).sum::<f64>() / updates;
            let matmul_flop = products.iter().flatten().map(Product::flop).sum::<f64>() / updates;
            UpdateRow {
                name: row.name.clone(),
                updates_per_s: row.steps_per_s,
                vs_none: none.steps_per_s / row.steps_per_s,
                matmul_flop,
                bound_per_s: 1.0 / bound_seconds,
                bound_fraction: row.steps_per_s * bound_seconds,
                flop_per_s: row.steps_per_s * matmul_flop,
                peak_fraction: row.steps_per_s * matmul_flop / peak.flop_per_s,
                peak_kind: peak.kind,
            }
        })
        .collect();
    if json {
        writeln!(out, "{}", serde_json::to_string(&rows)?)?;
        return Ok(());
    }
    write_update_table(out, peak, avx2, &rows)
}

/// `bench updates`' Markdown: the measured peaks, then a row per agent and strategy.
fn write_update_table(out: &mut impl Write, peak: Peak, avx2: Option<Peak>, rows: &[UpdateRow]) -> Result<()> {
    let gflop = peak.flop_per_s / 1e9;
    write!(out, "This core's FMA peak, measured: {gflop:.1} GFLOP/s ({}, one thread)", peak.kind)?;
    if let Some(avx2) = avx2 {
        let avx2_gflop = avx2.flop_per_s / 1e9;
        // The portable products run AVX-512 here, AVX2 with REWARDMUX_AVX512=0 (the same bytes).
        write!(out, "; with AVX2 FMA (the portable kernel's where REWARDMUX_AVX512=0): {avx2_gflop:.1} GFLOP/s")?;
    }
    writeln!(out, "\n")?;
    writeln!(
        out,
        "| agent, strategy | updates/s (1 thread) | vs none | MFLOP in products | bound/s | of bound | GFLOP/s | of peak |"
    )?;
    writeln!(out, "|---|---:|---:|---:|---:|---:|---:|---:|")?;
    for r in rows {
        writeln!(
            out,
            "| {} | {:.0} | {:.2} | {:.1} | {:.0} | {:.2} | {:.1} | {:.2} |",
            r.name,
            r.updates_per_s,
            r.vs_none,
            r.matmul_flop / 1e6,
            r.bound_per_s,
            r.bound_fraction,
            r.flop_per_s / 1e9,
            r.peak_fraction
        )?;
    }
    Ok(())
}

/// The configs `bench train` runs (the paper's, and TD3's and SAC's on Pendulum), with their update-bench
/// twin (the same networks).
const TRAIN_CASES: [(&str, &str); 6] = [
    ("CartPole DQN", "configs/paper/cartpole-select.toml"),
    ("Pendulum DDPG", "configs/paper/pendulum-select.toml"),
    ("MountainCarContinuous DDPG", "configs/paper/mountaincar-select.toml"),
    ("Reacher DDPG", "configs/paper/reacher-select.toml"),
    ("Pendulum TD3", "configs/pendulum-td3.toml"),
    ("Pendulum SAC", "configs/pendulum-sac.toml"),
];

/// One row of `bench train`.
#[derive(Serialize)]
struct TrainRow {
    name: String,
    updates_per_s: f64,
    /// The same agent's rate in the update benchmark (random replay of the same shapes), this run.
    update_bench_per_s: f64,
    fraction_of_update_bench: f64,
}

/// Updates per second of the in-process trainer on the paper configs (`none` and `select`), after
/// replay holds `learning_starts`, for `seconds` each, beside the update alone on the same networks.
pub fn train(seconds: f64, json: bool, out: &mut impl Write) -> Result<()> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut rows = Vec::new();
    for (name, file) in TRAIN_CASES {
        for strategy in ["none", "select"] {
            let mut config = rewardmux_learn::config_file::load(Some(&root.join(file)), &Default::default())?;
            if strategy == "none" {
                config.strategy = StrategyConfig::default_named("none").expect("registered").to_table();
            }
            config.train.budget = rewardmux_actor::config::Budget::Steps(u64::MAX);
            let mut trainer = Trainer::new(config.clone())?;
            while trainer.agent().updates() == 0 {
                trainer.step()?;
            }
            let (start, from) = (Instant::now(), trainer.agent().updates());
            while start.elapsed().as_secs_f64() < seconds {
                trainer.step()?;
            }
            let trained = (trainer.agent().updates() - from) as f64 / start.elapsed().as_secs_f64();
            let alone = update_rate(&config, seconds)?;
            // Each row takes twice `seconds`: say so as it goes (stderr: stdout is the table).
            eprintln!("{name} {strategy}: {trained:.0} updates/s training, {alone:.0} updating alone");
            rows.push(TrainRow {
                name: format!("{name} {strategy}"),
                updates_per_s: trained,
                update_bench_per_s: alone,
                fraction_of_update_bench: trained / alone,
            });
        }
    }
    if json {
        writeln!(out, "{}", serde_json::to_string(&rows)?)?;
        return Ok(());
    }
    writeln!(out, "| config, strategy | train updates/s | update alone/s | fraction |\n|---|---:|---:|---:|")?;
    for r in &rows {
        writeln!(
            out,
            "| {} | {:.0} | {:.0} | {:.2} |",
            r.name, r.updates_per_s, r.update_bench_per_s, r.fraction_of_update_bench
        )?;
    }
    Ok(())
}

/// Updates per second of `config`'s agent alone, on a random replay of its shapes.
fn update_rate(config: &RunConfig, seconds: f64) -> Result<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let signals = config.signal_set()?.len();
    let (replay, space) = random_replay(config, signals, &mut rng)?;
    let mut agent = Agent::new(config, replay.shape().obs_dim, &space, signals, 0)?;
    let batch = agent.settings().batch_size();
    let (mut indices, mut staged) = (Vec::new(), StagedBatch::default());
    let case = Case {
        name: String::new(),
        per_call: 1,
        call: Box::new(move || {
            replay.sample_indices(&mut rng, batch, &mut indices);
            replay.stage(&indices, &agent.stage_spec(), &mut staged);
            agent.update(&staged, false);
        }),
    };
    Ok(median_rates(vec![case], seconds)[0].steps_per_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(name: &str, only: Option<&str>) -> Vec<String> {
        timed_strategies(name, only).into_iter().map(|(_, _, label)| label).collect()
    }

    /// `--only` keeps the rows it names, each agent's `none` first as their baseline, and no agent
    /// whose rows it does not name.
    #[test]
    fn only_keeps_the_named_rows_and_their_baseline() {
        let all = labels("DQN 4-64-64-2", None);
        assert_eq!(all[0], "none");
        assert!(all.len() > 5 && all.contains(&"select".to_string()), "{all:?}");
        assert_eq!(labels("DQN 4-64-64-2", Some("4-64-64-2 select")), ["none", "select"]);
        assert_eq!(labels("DQN 4-64-64-2", Some("4-64-64-2 none")), ["none"]);
        assert!(labels("DQN 4-256-256-2", Some("4-64-64-2 select")).is_empty());
        let heads = labels("DQN 4-64-64-2", Some("(4 signals)"));
        assert!(heads.len() > 1 && heads[1..].iter().all(|l| l.ends_with("(4 signals)")), "{heads:?}");
    }
}
