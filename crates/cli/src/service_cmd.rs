//! `rewardmux learner | worker | status | checkpoint | run`: the distributed service from the shell.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rewardmux_actor::RunConfig;
use rewardmux_actor::config::Budget;
use rewardmux_experiment::supervise::{
    ChildGuard, let_workers_exit, spawn_learner, spawn_worker, worker_command, workers_gone,
};
use rewardmux_learn::run_dir::{EPISODES_FILE, SUMMARY_FILE, read_returns};
use rewardmux_learner::{LearnerOptions, start_learner};
use rewardmux_proto::v1;
use rewardmux_service::auth::load_token;
use rewardmux_service::transport::{Client, learner_client};
use rewardmux_worker::{TOKEN_ENV, cancel_on_signals, runtime, spawn_metrics};
use tokio_stream::StreamExt;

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

/// `summary.json` and `learning-curve.png` of a run that reached its budget (nothing otherwise: an
/// interrupted run is not complete, and experiments skip only complete ones).
fn finish_run_folder(config: &RunConfig, run_dir: &Path) -> Result<()> {
    let (progress, updates) = rewardmux_learner::final_progress(run_dir)?;
    if !config.train.budget.spent(progress.episodes, progress.env_steps) {
        return Ok(());
    }
    // Transitions a worker dropped as non-finite never reach the learner: each worker counts its own.
    rewardmux_learn::RunSummary::of(config, &progress, updates, 0).write(run_dir)?;
    let returns = read_returns(&run_dir.join(EPISODES_FILE))?;
    let png = rewardmux_experiment::plot::run_folder_curve(run_dir, config, &returns)?;
    say!("run folder: {} ({}, {})", run_dir.display(), SUMMARY_FILE, png.display());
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

/// Shows the learner's progress toward `budget` until the run ends; Ctrl-C asks it to shut down
/// gracefully (final checkpoint) instead, and so does every worker failing. True when interrupted.
fn follow_progress(url: &str, budget: Budget, children: &mut [ChildGuard], out: &Path) -> Result<bool> {
    runtime()?.block_on(async {
        let cancel = cancel_on_signals();
        let mut client = client(&Target { url, token_file: None, tls_ca: None }).await?;
        let bar = ProgressBar::new(budget.total());
        bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} [{elapsed_precise}<{eta_precise}]")?);
        let mut stream = client.watch_status(v1::WatchStatusRequest { interval_ms: 500 }).await?.into_inner();
        let mut workers_checked = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                next = stream.next() => match next {
                    Some(Ok(s)) => {
                        bar.set_position(budget.used(s.episodes, s.env_steps));
                        bar.set_message(format!("avg return {:.1} | {:.0} updates/s | {:.0} steps/s", s.recent_mean_return, s.updates_per_s, s.ingest_per_s));
                    }
                    _ => break,
                },
                () = cancel.cancelled() => {
                    bar.set_message("stopping: final checkpoint…");
                    // The learner may already be gone; the wait below tells how it ended.
                    let _ = client.shutdown(v1::ShutdownRequest {}).await;
                    bar.finish_and_clear();
                    return Ok(true);
                }
                _ = workers_checked.tick() => {
                    if let Some(why) = workers_gone(children, out) {
                        bar.finish_and_clear();
                        let _ = client.shutdown(v1::ShutdownRequest {}).await;
                        bail!("{why}");
                    }
                }
            }
        }
        bar.finish_and_clear();
        Ok(false)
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
    if resume {
        return run_processes(config, workers, out, listen, true, json);
    }
    crate::train_cmd::ensure_new_run_dir(out)?;
    let before = entries(out)?;
    let outcome = run_processes(config, workers, out, listen, false, json);
    match outcome {
        // Ctrl-C: the run's final checkpoint stays, and the message says how to resume it.
        Err(error) if !error.is::<Interrupted>() && untrained(out) => {
            remove_what_the_run_wrote(out, &before)?;
            Err(error.context(format!("nothing was trained: {} keeps only the worker logs", out.display())))
        }
        outcome => outcome,
    }
}

/// Whether nothing of the run in `out` was trained: no checkpoint with a transition in it, and no
/// episode or update row (a learner that died before its first checkpoint may have written rows).
fn untrained(out: &Path) -> bool {
    let rows = |name: &str| std::fs::read_to_string(out.join(name)).map_or(0, |text| text.lines().count());
    let checkpointed = rewardmux_learner::final_progress(out).is_ok_and(|(progress, _)| progress.env_steps > 0);
    !checkpointed && rows("episodes.csv") <= 1 && rows("updates.jsonl") == 0
}

/// A run stopped by Ctrl-C or SIGTERM at its final checkpoint.
#[derive(Debug)]
struct Interrupted(PathBuf);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stopped at its final checkpoint; continue with: rewardmux run --resume {}", self.0.display())
    }
}

impl std::error::Error for Interrupted {}

/// The names in `dir`.
fn entries(dir: &Path) -> Result<std::collections::BTreeSet<std::ffi::OsString>> {
    Ok(std::fs::read_dir(dir)?.map(|e| e.map(|e| e.file_name())).collect::<std::io::Result<_>>()?)
}

/// Removes what the run wrote into `out` (every entry not in `before`) but its `worker-K.log` files.
fn remove_what_the_run_wrote(out: &Path, before: &std::collections::BTreeSet<std::ffi::OsString>) -> Result<()> {
    for name in entries(out)?.difference(before) {
        let text = name.to_string_lossy();
        if text.starts_with("worker-") && text.ends_with(".log") {
            continue;
        }
        let path = out.join(name);
        if path.is_dir() { std::fs::remove_dir_all(&path)? } else { std::fs::remove_file(&path)? }
    }
    Ok(())
}

/// The learner and its workers of [`run`], from a folder made ready for them.
fn run_processes(
    config: &RunConfig,
    workers: usize,
    out: &Path,
    listen: SocketAddr,
    resume: bool,
    json: bool,
) -> Result<()> {
    // The config as resolved (file, --set, --seed), for the learner process to read.
    let config_file = out.join("run-config.toml");
    std::fs::write(&config_file, toml::to_string(config)?)?;
    let exe = std::env::current_exe()?;
    let launch = worker_command(config, &exe)?;
    let updates_before =
        if resume { rewardmux_learner::final_progress(out).map_or(0, |(_, updates)| updates) } else { 0 };
    // Resuming, the learner continues from the newest checkpoint (or starts there if it has none yet).
    let extra: &[&str] = if resume { &["--auto-resume"] } else { &[] };
    let (mut learner, url) = spawn_learner(&exe, &config_file, out, listen, extra)?;
    let watch = format!("learner at {url} (watch it: rewardmux status --watch --learner {url})");
    // With --json, stdout holds the one object at the end.
    if json {
        eprintln!("{watch}")
    } else {
        say!("{watch}")
    }
    let mut children: Vec<ChildGuard> =
        (0..workers).map(|i| spawn_worker(&launch, &url, i, out)).collect::<Result<_, _>>()?;
    let start = std::time::Instant::now();
    let followed = follow_progress(&url, config.train.budget, &mut children, out);
    // Asked to stop (or at its budget), the learner writes its final checkpoint and exits.
    let status = learner.0.wait()?;
    let interrupted = followed?;
    let_workers_exit(&mut children)?;
    if !status.success() {
        bail!("the learner exited with {status}");
    }
    if interrupted {
        return Err(Interrupted(out.to_owned()).into());
    }
    let counts = final_counts(out, start.elapsed().as_secs_f64(), updates_before)?;
    crate::ending::report(out, config, &counts, json)
}
