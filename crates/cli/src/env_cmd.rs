//! `rewardmux env list` and `rewardmux env trace`.

use std::io::Write;

use anyhow::{Context, Result, bail};
use rewardmux_envs::{ENV_SPECS, Env, EnvConfig, SignalSet, SignalsConfig, make, signals::PRESETS};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// Prints every environment id with its spaces, state layout and features, then the signal presets.
pub fn list(out: &mut impl Write) -> Result<()> {
    for spec in ENV_SPECS {
        let env = make(&EnvConfig::new(spec.id))?;
        writeln!(out, "{}", spec.id)?;
        writeln!(out, "  observation: {}", env.observation_space().describe())?;
        writeln!(out, "  action:      {}", env.action_space().describe())?;
        writeln!(out, "  time limit:  {} steps", spec.max_episode_steps)?;
        writeln!(out, "  state:       [{}]", spec.state_layout.join(", "))?;
        writeln!(out, "  features:    {}", spec.features.join(", "))?;
    }
    writeln!(out, "signal presets")?;
    for preset in PRESETS {
        writeln!(out, "  {} ({}, {}):", preset.name, preset.env_id, preset.source)?;
        for (name, expr) in preset.signals {
            writeln!(out, "    {name} = {expr}")?;
        }
    }
    Ok(())
}

/// A signals file: `[[signals]]` tables with `name` and `expr`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SignalsFile {
    signals: SignalsConfig,
}

/// Reads `--signals`: a preset name, or a TOML file holding `signals = "preset"` or `[[signals]]`.
pub fn load_signals(env_id: &str, arg: Option<&str>) -> Result<SignalSet> {
    let config = match arg {
        None => SignalsConfig::default(),
        Some(arg) if std::path::Path::new(arg).is_file() => {
            let text = std::fs::read_to_string(arg).with_context(|| format!("reading {arg}"))?;
            toml::from_str::<SignalsFile>(&text).with_context(|| format!("parsing {arg}"))?.signals
        }
        // A path that is not there is a missing file, not an unknown preset.
        Some(missing) if missing.contains('/') || missing.ends_with(".toml") => {
            anyhow::bail!("--signals {missing}: no such file (or give a preset name: rewardmux env list)")
        }
        Some(preset) => SignalsConfig::Preset(preset.to_owned()),
    };
    Ok(SignalSet::compile(env_id, &config.definitions()?)?)
}

/// Sets `env_id` to `state`, applies `actions` and writes one JSON line per step; stops at the end of
/// the episode.
pub fn trace(
    env_id: &str,
    state_json: &str,
    actions_json: &str,
    signals: Option<&str>,
    out: &mut impl Write,
) -> Result<()> {
    let mut env = make(&EnvConfig::new(env_id))?;
    let signals = load_signals(env_id, signals)?;
    let state: Vec<f64> = serde_json::from_str(state_json)
        .with_context(|| format!("--state must be a JSON list of numbers, got {state_json:?}"))?;
    let actions: Vec<Value> = serde_json::from_str(actions_json)
        .with_context(|| format!("--actions must be a JSON list, got {actions_json:?}"))?;
    let action_dim = env.action_space().flat_dim();
    let actions = actions
        .iter()
        .enumerate()
        .map(|(i, a)| parse_action(a, action_dim).with_context(|| format!("action {}", i + 1)))
        .collect::<Result<Vec<_>>>()?;
    for (i, a) in actions.iter().enumerate() {
        env.action_space().check(a).with_context(|| format!("action {}", i + 1))?;
    }
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    env.set_state(&state, &mut obs)?;
    let mut features = vec![0.0f64; env.spec().features.len()];
    let mut phi = vec![0.0f32; signals.len()];
    for (t, action) in actions.iter().enumerate() {
        let step = env.step(action, &mut obs);
        env.features(&mut features);
        signals.evaluate(&features, &mut phi);
        let line = TraceLine {
            step: t + 1,
            obs: &obs,
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
            phi: &phi,
        };
        writeln!(out, "{}", serde_json::to_string(&line)?)?;
        if step.terminated || step.truncated {
            break;
        }
    }
    Ok(())
}

/// One line of `env trace`, fields in this order; float32 values print in their shortest form.
#[derive(Serialize)]
struct TraceLine<'a> {
    step: usize,
    obs: &'a [f32],
    reward: f64,
    terminated: bool,
    truncated: bool,
    phi: &'a [f32],
}

/// An action from JSON: an integer for a discrete space, a list of floats for a box.
fn parse_action(value: &Value, dim: usize) -> Result<Vec<f32>> {
    let action: Vec<f32> = match value {
        Value::Number(n) => vec![n.as_f64().context("not a number")? as f32],
        Value::Array(items) => {
            items.iter().map(|v| v.as_f64().map(|x| x as f32).context("not a number")).collect::<Result<_>>()?
        }
        other => bail!("expected a number or a list of numbers, got {other}"),
    };
    if action.len() != dim {
        bail!("expected {dim} value(s), got {}", action.len());
    }
    Ok(action)
}
