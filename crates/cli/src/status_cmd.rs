//! `rewardmux status`: the learner's counters once or as they change, as text or JSON, with the
//! selection shares named by their signals.

use std::io::{IsTerminal, Write};

use anyhow::Result;
use rewardmux_actor::RunConfig;
use rewardmux_proto::v1;
use rewardmux_service::transport::Client;
use rewardmux_worker::runtime;
use tokio_stream::StreamExt;

use crate::service_cmd::{Target, client};

/// What the status client knows of the run besides the status itself (from its acting config).
struct RunFacts {
    /// Signal names, in the order of the selection shares.
    signals: Vec<String>,
    /// Whether the policy is an actor (continuous actions), so an actor loss means something.
    has_actor: bool,
}

/// The status as the lines `rewardmux status` prints.
fn status_text(s: &v1::LearnerStatus, run: &RunFacts) -> Result<String, std::fmt::Error> {
    use std::fmt::Write;
    let mut out = String::new();
    writeln!(
        out,
        "env steps {} | updates {} | episodes {} | {} | replay {}/{}",
        s.env_steps,
        s.updates,
        s.episodes,
        moving_average_text(s),
        s.replay_len,
        s.replay_capacity
    )?;
    writeln!(
        out,
        "ingest {:.0}/s | updates {:.0}/s | weights v{} | rejected {} | selection {}",
        s.ingest_per_s,
        s.updates_per_s,
        s.weights_version,
        s.rejected_batches,
        selection_text(&s.selection_fraction, &run.signals)
    )?;
    // Only the losses of networks the run has: no "actor 0.0000" under DQN. A selector's cross-entropy
    // is positive, so 0 means the strategy has none.
    let mut losses = format!("losses: td {:.4}", s.td_loss);
    if run.has_actor {
        write!(losses, " actor {:.4}", s.actor_loss)?;
    }
    if s.selector_loss > 0.0 {
        write!(losses, " selector {:.4}", s.selector_loss)?;
    }
    writeln!(out, "{losses} | rate limiter: {}", s.rate_limiter)?;
    for w in &s.workers {
        writeln!(
            out,
            "  worker {} {:<20} {} envs {} steps {} lag {}",
            w.worker_id,
            w.name,
            if w.connected { "connected   " } else { "disconnected" },
            w.num_envs,
            w.env_steps,
            w.policy_lag
        )?;
    }
    Ok(out)
}

/// The 50-episode moving average and its peak, or what it waits for (the wire says NaN and −1 then).
fn moving_average_text(s: &v1::LearnerStatus) -> String {
    if s.recent_mean_return.is_nan() {
        let window = rewardmux_learn::metrics::CONVERGENCE_WINDOW;
        return format!("moving avg after {window} episodes");
    }
    format!(
        "moving avg {:.1} (best {:.1}, peak at episode {})",
        s.recent_mean_return, s.best_mean_return, s.convergence_episode
    )
}

/// `pole_angle 62.5 %, cart_position 37.5 %` (signal `k` where the names are unknown); `–` when the
/// strategy chooses no signal.
fn selection_text(fractions: &[f64], signals: &[String]) -> String {
    if fractions.is_empty() {
        return "–".into();
    }
    let name = |k: usize| signals.get(k).cloned().unwrap_or_else(|| format!("signal {k}"));
    fractions.iter().enumerate().map(|(k, f)| format!("{} {:.1} %", name(k), 100.0 * f)).collect::<Vec<_>>().join(", ")
}

fn status_json(s: &v1::LearnerStatus, signals: &[String]) -> serde_json::Value {
    let finite = |x: f64| if x.is_finite() { serde_json::json!(x) } else { serde_json::Value::Null };
    serde_json::json!({
        "env_steps": s.env_steps, "updates": s.updates, "episodes": s.episodes,
        "recent_mean_return": finite(s.recent_mean_return), "best_mean_return": finite(s.best_mean_return),
        "convergence_episode": s.convergence_episode, "replay_len": s.replay_len, "replay_capacity": s.replay_capacity,
        "ingest_per_s": s.ingest_per_s, "updates_per_s": s.updates_per_s, "rate_limiter": s.rate_limiter,
        "selection_fraction": s.selection_fraction, "signal_names": signals,
        "selection": signals.iter().zip(&s.selection_fraction).map(|(n, f)| (n.clone(), serde_json::json!(f)))
            .collect::<serde_json::Map<_, _>>(),
        "td_loss": s.td_loss, "actor_loss": s.actor_loss,
        "selector_loss": s.selector_loss, "weights_version": s.weights_version, "rejected_batches": s.rejected_batches,
        "workers": s.workers.iter().map(|w| serde_json::json!({
            "worker_id": w.worker_id, "name": w.name, "connected": w.connected,
            "last_seen_unix_ms": w.last_seen_unix_ms, "env_steps": w.env_steps, "policy_lag": w.policy_lag,
            "num_envs": w.num_envs,
        })).collect::<Vec<_>>(),
    })
}

/// A reader that stopped reading (`rewardmux status --watch | head`) ends the command quietly.
fn quiet_broken_pipe(written: std::io::Result<()>) -> Result<()> {
    if let Err(e) = &written {
        crate::end_if_broken_pipe(e);
    }
    Ok(written?)
}

/// Prints the learner's status once, or every second with `watch`: at a terminal the screen is
/// cleared and the new status drawn, as `watch` does (moving up by lines miscounts the ones a narrow
/// terminal wraps); into a pipe or with `--json` each is appended, for whatever reads it.
pub fn status(target: &Target<'_>, watch: bool, json: bool) -> Result<()> {
    runtime()?.block_on(async move {
        let mut client = client(target).await?;
        let run = run_facts(&mut client).await;
        let print = |s: &v1::LearnerStatus, redraw: bool| -> Result<()> {
            let text = if json { format!("{}\n", status_json(s, &run.signals)) } else { status_text(s, &run)? };
            let mut out = std::io::stdout().lock();
            // Home, clear the screen, draw.
            let written = if redraw { write!(out, "\x1b[H\x1b[2J{text}") } else { write!(out, "{text}") };
            quiet_broken_pipe(written.and_then(|()| out.flush()))
        };
        if !watch {
            return print(&client.get_status(v1::StatusRequest {}).await?.into_inner(), false);
        }
        let redraw = !json && std::io::stdout().is_terminal();
        let mut stream = client.watch_status(v1::WatchStatusRequest { interval_ms: 1000 }).await?.into_inner();
        while let Some(s) = stream.next().await {
            print(&s?, redraw)?;
        }
        Ok(())
    })
}

/// The run's signal names and whether it has an actor, from its acting config (nothing from a learner
/// without `GetRunConfig`: the shares are then numbered and the actor loss shown).
async fn run_facts(client: &mut Client) -> RunFacts {
    let acting = client.get_run_config(v1::RunConfigRequest {}).await.ok().map(|r| r.into_inner().acting_config_toml);
    let shape = acting.and_then(|text| RunConfig::from_toml(&text).and_then(|c| c.environment_shape()).ok());
    match shape {
        Some(shape) => RunFacts {
            has_actor: !matches!(shape.action_space, rewardmux_envs::Space::Discrete { .. }),
            signals: shape.signal_names,
        },
        None => RunFacts { signals: Vec::new(), has_actor: true },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_json_status_keys_each_signals_share_by_its_name() {
        let status = v1::LearnerStatus { selection_fraction: vec![0.25, 0.75], ..Default::default() };
        let json = status_json(&status, &["pole_angle".to_owned(), "cart_position".to_owned()]);
        assert_eq!(json["selection"], serde_json::json!({ "pole_angle": 0.25, "cart_position": 0.75 }));
        // The parallel arrays stay, for readers of earlier versions.
        assert_eq!(json["signal_names"][1], "cart_position");
    }
}
