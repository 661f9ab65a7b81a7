//! One run trained into its folder, the loop `rewardmux train` and the experiment runner share: stopped
//! by its flag with a checkpoint, refused on resume with a changed config, resumed with a larger budget
//! from where it stopped.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rewardmux_actor::RunConfig;
use rewardmux_learn::threads::init_torch_threads;
use rewardmux_learn::{Checkpointing, FolderRun, LearnError};

fn cartpole(episodes: u64, lr: &str) -> RunConfig {
    init_torch_threads(Default::default());
    let text = format!(
        "[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\nhidden = [16]\nlr = {lr}\nbatch_size = 32\n\
         [strategy]\nkind = \"none\"\n[train]\nseed = 3\nlearning_starts = 32\nbudget = {{ episodes = {episodes} }}\n"
    );
    RunConfig::from_toml(&text).unwrap()
}

/// Every minute, the newest two: these runs checkpoint only when they stop.
const CHECKPOINTING: Checkpointing = Checkpointing { every: Duration::from_secs(60), keep: 2 };

fn returns(dir: &std::path::Path) -> Vec<f64> {
    rewardmux_learn::run_dir::read_returns(&dir.join("episodes.csv")).unwrap()
}

#[test]
fn a_run_stopped_by_its_flag_keeps_its_episodes_and_resumes_with_a_larger_budget() {
    let (stopped, whole) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (mut run, note) = FolderRun::open(cartpole(6, "0.001"), stopped.path(), false, CHECKPOINTING).unwrap();
    assert_eq!(note, None);
    let stop = AtomicBool::new(false);
    let mut checkpoints = 0;
    let end = run
        .train(
            &stop,
            |trainer, _| stop.store(trainer.summary().episodes >= 3, Ordering::Relaxed),
            |_| {
                checkpoints += 1;
                Ok(())
            },
        )
        .unwrap();
    assert!(!end.done && end.checkpoint.exists() && checkpoints == 1, "{end:?}");
    assert_eq!(returns(stopped.path()).len(), 3);
    drop(run);

    // Only the budget may change on resume: a learning rate is another run.
    let refused = FolderRun::open(cartpole(12, "0.01"), stopped.path(), true, CHECKPOINTING).err().unwrap();
    assert!(matches!(refused, LearnError::Resume(_)) && refused.to_string().contains("agent.lr"), "{refused}");

    let (mut run, _) = FolderRun::open(cartpole(12, "0.001"), stopped.path(), true, CHECKPOINTING).unwrap();
    let never = AtomicBool::new(false);
    assert!(run.train(&never, |_, _| {}, |_| Ok(())).unwrap().done);
    assert_eq!(run.trainer.summary().episodes, 12);
    drop(run);
    let (mut run, _) = FolderRun::open(cartpole(12, "0.001"), whole.path(), false, CHECKPOINTING).unwrap();
    assert!(run.train(&never, |_, _| {}, |_| Ok(())).unwrap().done);
    // Episodes in progress at the stop restart, so the runs part there: the first three are the same.
    let (resumed, uninterrupted) = (returns(stopped.path()), returns(whole.path()));
    assert_eq!((resumed.len(), &resumed[..3]), (12, &uninterrupted[..3]));
    let kept = std::fs::read_dir(stopped.path().join("checkpoints")).unwrap().count();
    assert!(kept <= 3, "the newest two and the pointer to the latest: {kept}");
}
