//! `rewardmux status`: the learner's counters once or as they change, as text or JSON, with the
//! selection shares named by their signals.

use std::io::Write;

use anyhow::Result;
use rewardmux_actor::RunConfig;
use rewardmux_proto::v1;
use rewardmux_service::transport::Client;
use rewardmux_worker::runtime;
use tokio_stream::StreamExt;

use crate::service_cmd::{Target, client};

fn print_status(out: &mut impl Write, s: &v1::LearnerStatus, signals: &[String], json: bool) -> std::io::Result<()> {
    if json {
        writeln!(out, "{}", status_json(s, signals))?;
        return Ok(());
    }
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
        selection_text(&s.selection_fraction, signals)
    )?;
    writeln!(
        out,
        "losses: td {:.4} actor {:.4} selector {:.4} | rate limiter: {}",
        s.td_loss, s.actor_loss, s.selector_loss, s.rate_limiter
    )?;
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
    Ok(())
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
        "selection_fraction": s.selection_fraction, "signal_names": signals, "td_loss": s.td_loss, "actor_loss": s.actor_loss,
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

/// Prints the learner's status once, or every second with `watch`.
pub fn status(target: &Target<'_>, watch: bool, json: bool) -> Result<()> {
    runtime()?.block_on(async move {
        let mut client = client(target).await?;
        let signals = signal_names(&mut client).await;
        if !watch {
            let status = client.get_status(v1::StatusRequest {}).await?.into_inner();
            return quiet_broken_pipe(print_status(&mut std::io::stdout().lock(), &status, &signals, json));
        }
        let mut stream = client.watch_status(v1::WatchStatusRequest { interval_ms: 1000 }).await?.into_inner();
        while let Some(s) = stream.next().await {
            quiet_broken_pipe(print_status(&mut std::io::stdout().lock(), &s?, &signals, json))?;
        }
        Ok(())
    })
}

/// The run's signal names, in the order of the status's selection shares, from its acting config
/// (none from a learner without `GetRunConfig`: the shares are then numbered).
async fn signal_names(client: &mut Client) -> Vec<String> {
    let Ok(reply) = client.get_run_config(v1::RunConfigRequest {}).await else { return Vec::new() };
    let config = RunConfig::from_toml(&reply.into_inner().acting_config_toml);
    config.and_then(|c| c.environment_shape()).map(|shape| shape.signal_names).unwrap_or_default()
}
