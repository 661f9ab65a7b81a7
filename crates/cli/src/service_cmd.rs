//! `rewardmux learner | worker | status | checkpoint | run`: the distributed service from the shell.

use std::net::SocketAddr;
use std::path::Path;

use anyhow::{Context, Result, bail};
use rewardmux_actor::RunConfig;
use rewardmux_experiment::local_run::{self, Ended, LocalRun};
use rewardmux_learn::run_dir::SUMMARY_FILE;
use rewardmux_learner::{LearnerOptions, start_learner};
use rewardmux_proto::v1;
use rewardmux_service::auth::load_token;
use rewardmux_service::transport::{Client, learner_client};
use rewardmux_worker::{TOKEN_ENV, cancel_on_signals, runtime, spawn_metrics};

/// Serves a learner until its budget, a `Shutdown` RPC or a signal; a run that reached its budget gets
/// the run folder's `summary.json` and `learning-curve.png`, as `rewardmux train` leaves them.
pub fn learner(options: LearnerOptions, listen: SocketAddr, metrics_listen: Option<SocketAddr>) -> Result<()> {
    let (config, run_dir) = (options.config.clone(), options.run_dir.clone());
    if config.train.eval_every > 0 {
        tracing::warn!(
            "train.eval_every = {} is not done by a learner (only `rewardmux train` evaluates as it goes): \
             evaluate the finished run with `rewardmux eval {}`",
            config.train.eval_every,
            run_dir.display()
        );
    }
    let metrics_tokens: Vec<String> = options.token.iter().chain(&options.admin_token).cloned().collect();
    if let Some(listen) = metrics_listen {
        // Before the learner writes anything: a refused start leaves no run folder behind.
        rewardmux_service::metrics::check_exposure(listen, !metrics_tokens.is_empty())?;
    }
    runtime()?.block_on(async move {
        let cancel = cancel_on_signals();
        let running = start_learner(options, listen, cancel.clone()).await?;
        // The first line of stdout: `rewardmux run` and scripts read the bound address from it.
        say!("listening on {}", running.addr);
        if let Some(listen) = metrics_listen {
            spawn_metrics(listen, running.metrics.clone(), metrics_tokens, cancel).await?;
        }
        running.run().await?;
        Ok::<_, anyhow::Error>(())
    })?;
    finish_run_folder(&config, &run_dir)
}

/// Finishes the run folder of a run that reached its budget, and says where it is.
fn finish_run_folder(config: &RunConfig, run_dir: &Path) -> Result<()> {
    if let Some(png) = rewardmux_experiment::folder::finish_learner_run(config, run_dir)? {
        say!("run folder: {} ({SUMMARY_FILE}, {})", run_dir.display(), png.display());
    }
    Ok(())
}

/// How a command reaches a learner: its URL, the token file (else `$REWARDMUX_TOKEN`), the TLS CA.
pub struct Target<'a> {
    /// The learner's URL (`https://` with TLS).
    pub url: &'a str,
    /// File holding the bearer token.
    pub token_file: Option<&'a Path>,
    /// PEM certificate authority for a TLS learner.
    pub tls_ca: Option<&'a Path>,
}

pub(crate) async fn client(target: &Target<'_>) -> Result<Client> {
    let token = load_token(target.token_file, TOKEN_ENV)?;
    learner_client(target.url, token.as_deref(), target.tls_ca).await.with_context(|| {
        format!(
            "no learner answers at {} (start one with `rewardmux run` or `rewardmux learner`, or give its \
                 address with --learner URL)",
            target.url
        )
    })
}

/// Asks the learner for a checkpoint now.
pub fn checkpoint(target: &Target<'_>) -> Result<()> {
    runtime()?.block_on(async move {
        let r = client(target).await?.checkpoint(v1::CheckpointRequest {}).await?.into_inner();
        say!("checkpoint {} at {} updates", r.path, r.updates);
        Ok(())
    })
}

/// Asks the learner to stop (it writes a final checkpoint first).
pub fn shutdown(target: &Target<'_>) -> Result<()> {
    runtime()?.block_on(async move {
        client(target).await?.shutdown(v1::ShutdownRequest {}).await?;
        say!("{} is stopping: a final checkpoint, then it exits", target.url);
        Ok(())
    })
}

/// The run's final counts, from its final checkpoint (the last status streamed may be a moment older).
fn final_counts(out: &Path, seconds: f64, updates_before: u64) -> Result<crate::ending::Counts> {
    let (progress, updates) = rewardmux_learner::final_progress(out)?;
    Ok(crate::ending::Counts {
        episodes: progress.episodes,
        env_steps: progress.env_steps,
        updates,
        updates_before,
        seconds,
    })
}

/// Starts a learner and `workers` workers as separate processes on loopback, shows progress, and stops
/// at the budget or on Ctrl-C (gracefully: the learner writes its final checkpoint). A new run that
/// fails before any transition was trained (a worker that cannot start, say) leaves only its worker
/// logs, so the same command can run again once the cause is fixed.
pub fn run(config: &RunConfig, workers: usize, out: &Path, listen: SocketAddr, resume: bool, json: bool) -> Result<()> {
    if workers == 0 {
        bail!("--workers must be at least 1");
    }
    if !resume {
        rewardmux_learn::run_dir::ensure_new(out)?;
    }
    let run = LocalRun { config, workers, out, listen, resume, stop_on_signals: true };
    // With --json, stdout holds the one object at the end.
    let announce = |line: &str| if json { eprintln!("{line}") } else { say!("{line}") };
    match local_run::train(&run, announce)? {
        Ended::Budget { seconds, updates_before } => {
            crate::ending::report(out, config, &final_counts(out, seconds, updates_before)?, json)
        }
        Ended::Interrupted => {
            bail!("stopped at its final checkpoint; continue with: rewardmux run --resume {}", out.display())
        }
    }
}
