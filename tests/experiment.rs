//! `rewardmux experiment` and `rewardmux report` as real processes: a tiny grid runs, is skipped when
//! complete, survives a SIGKILL mid-run, and its report and figures come from the saved runs.

mod support;

use std::path::Path;
use std::time::{Duration, Instant};

use support::{bin, rewardmux};

fn configs() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper")
}

/// A grid of CartPole (none, select) and Reacher (select), `episodes` each, checkpoints every second.
fn write_experiment(dir: &Path, episodes: u64, seeds: &str) -> std::path::PathBuf {
    let base = configs();
    let text = format!(
        "seeds = {seeds}\ncheckpoint_seconds = 1\n\
         [[cells]]\nlabel = \"CartPole\"\nconfig = \"{}\"\nstrategies = [\"none\", \"select\"]\nepisodes = {episodes}\n\
         paper = {{ select = {{ episodes = 602, return = 1000.0 }} }}\n\
         [[cells]]\nlabel = \"Reacher\"\nconfig = \"{}\"\nstrategies = [\"select\"]\nepisodes = {episodes}\n",
        base.join("cartpole-select.toml").display(),
        base.join("reacher-select.toml").display()
    );
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[1..4], b"PNG", "{}", path.display());
    let be = |r: std::ops::Range<usize>| u32::from_be_bytes(bytes[r].try_into().unwrap());
    (be(16..20), be(20..24))
}

#[test]
fn a_tiny_grid_runs_skips_when_complete_and_reports_from_saved_runs() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_experiment(dir.path(), 3, "[0, 1]");
    let out = dir.path().join("out");
    let args = ["experiment", "--config", config.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let first = rewardmux(&args);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    assert!(String::from_utf8_lossy(&first.stdout).contains("6 runs in"), "{:?}", first);
    for run in ["CartPole-none-seed0", "CartPole-select-seed1", "Reacher-select-seed0"] {
        let folder = out.join("runs").join(run);
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(folder.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["episodes"], 3, "{run}");
        assert!(folder.join("networks.safetensors").exists(), "{run}");
        let rows = std::fs::read_to_string(folder.join("episodes.csv")).unwrap().lines().count();
        assert_eq!(rows, 4, "{run}: header and three episodes");
    }

    let second = rewardmux(&args);
    assert!(second.status.success());
    assert!(String::from_utf8_lossy(&second.stdout).contains("6 complete, 0 to run"), "{second:?}");

    // The report again from the saved runs alone, after removing what it wrote.
    for file in ["report.md", "learning-curves.png", "selector-map-Reacher.png"] {
        std::fs::remove_file(out.join(file)).unwrap();
    }
    let report = rewardmux(&["report", out.to_str().unwrap()]);
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    let text = std::fs::read_to_string(out.join("report.md")).unwrap();
    // Three episodes are fewer than the 50 of the moving average: no convergence yet, but the paper's
    // numbers and both seeds are listed.
    assert!(text.contains("| CartPole | select | 2 | 3 | – | – | – | 602, 1000.00 |"), "{text}");
    assert!(text.contains("| Reacher-select-seed1 | 3 | 150 |"), "{text}");
    // What trained the runs: the commit this binary was built from, this CPU, portable arithmetic.
    let cpu = rewardmux_learn::arithmetic::cpu_kind();
    let trained_by = format!("on {cpu}, portable arithmetic.");
    assert!(text.contains("**Trained by:** commit `") && text.contains(&trained_by), "{text}");
    // Both invocations wrote their line at the start and completed it at the end, in place: one line
    // each, with its wall time.
    let invocations = std::fs::read_to_string(out.join("invocations.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = invocations.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2, "{invocations}");
    assert!(lines.iter().all(|l| l["id"].is_string() && l["wall_seconds"].is_number()), "{invocations}");
    // Each run records what trained it too, so the report names it from the runs alone.
    std::fs::remove_file(out.join("invocations.jsonl")).unwrap();
    assert!(rewardmux(&["report", out.to_str().unwrap()]).status.success());
    let without = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(without.contains(&trained_by), "from the runs alone: {without}");
    std::fs::write(out.join("invocations.jsonl"), invocations).unwrap();
    assert_eq!(png_size(&out.join("learning-curves.png")), (1200, 420));
    let (width, height) = png_size(&out.join("selector-map-Reacher.png"));
    assert_eq!(width, 720, "two seeds, one panel each");
    assert!(height >= 380);
    let map = image::open(out.join("selector-map-Reacher.png")).unwrap().to_rgb8();
    let coloured = map.pixels().filter(|p| p.0 != [255, 255, 255] && p.0 != [0, 0, 0]).count();
    assert!(coloured > 50_000, "the maps are filled: {coloured} coloured pixels");

    // Declared hypotheses over the same runs: a gate two seeds cannot pass (one-sided p ≥ 1/4) leaves
    // the claim that names it untestable; a secondary row says it is unadjusted.
    let declared = std::fs::read_to_string(out.join("experiment.toml")).unwrap()
        + "\n[[comparisons]]\na = \"CartPole/select\"\nb = \"CartPole/none\"\nrole = \"gate\"\ntest = \"greater\"\nid = \"helps\"\n\
           [[comparisons]]\na = \"CartPole/select\"\nb = \"CartPole/none\"\ntest = \"non_inferior\"\nmargin = 5.0\n\
           gates = [\"helps\"]\nclaim = \"select at least none\"\n\
           [[comparisons]]\na = \"CartPole/none\"\nb = \"CartPole/select\"\nrole = \"secondary\"\ntest = \"equivalent\"\nmargin = 1.0\n";
    std::fs::write(out.join("experiment.toml"), declared).unwrap();
    let report = rewardmux(&["report", out.to_str().unwrap()]);
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    let text = std::fs::read_to_string(out.join("report.md")).unwrap();
    for expected in [
        "### Gates (one-sided, 0.05, not adjusted)",
        "| [helps] | CartPole/select − CartPole/none | mean return over the budget | a > b | 2 |",
        "### The confirmatory family (1 comparisons, Holm over these alone)",
        "a non-inferior to b, margin 5",
        "untestable: gate helps failed",
        "|a − b| < 1 (TOST)",
        "(unadjusted)",
    ] {
        assert!(text.contains(expected), "{expected:?} in\n{text}");
    }
}

#[test]
fn an_experiment_killed_mid_run_resumes_without_losing_or_repeating_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let cartpole = configs().join("cartpole-select.toml");
    let grid = |episodes: u64| {
        format!(
            "seeds = [0]\ncheckpoint_seconds = 1\n[[cells]]\nlabel = \"CartPole\"\nconfig = \"{}\"\n\
             strategies = [\"none\"]\nepisodes = {episodes}\n",
            cartpole.display()
        )
    };
    let config = dir.path().join("long.toml");
    std::fs::write(&config, grid(120)).unwrap();
    let out = dir.path().join("out");
    let args = ["experiment", "--config", config.to_str().unwrap(), "--out", out.to_str().unwrap(), "--parallel", "1"];
    let mut child =
        bin().args(args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
    let progress = out.join("runs/CartPole-none-seed0/progress.json");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !progress.exists() {
        assert!(Instant::now() < deadline, "no checkpoint within two minutes");
        std::thread::sleep(Duration::from_millis(100));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.join("runs/CartPole-none-seed0/summary.json").exists(), "killed before the run finished");
    // The rows the checkpoint covers, as written before the kill.
    let folder = out.join("runs/CartPole-none-seed0");
    let (checkpoint, _) = rewardmux_learn::run_dir::open_checkpoint(&folder.join("checkpoints")).unwrap();
    let trainer: serde_json::Value =
        serde_json::from_slice(&std::fs::read(checkpoint.join("trainer.json")).unwrap()).unwrap();
    let covered = trainer["progress"]["episodes"].as_u64().unwrap() as usize;
    let before: Vec<String> = std::fs::read_to_string(folder.join("episodes.csv"))
        .unwrap()
        .lines()
        .take(1 + covered)
        .map(String::from)
        .collect();
    assert_eq!(before.len(), 1 + covered, "the rows up to the checkpoint were on disk at the kill");

    // A second invocation with fewer episodes is a different experiment: refused, nothing touched.
    let other = dir.path().join("short.toml");
    std::fs::write(&other, grid(5)).unwrap();
    let refused = rewardmux(&["experiment", "--config", other.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("holds a different experiment"));

    let resumed = rewardmux(&args);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    let after = std::fs::read_to_string(folder.join("episodes.csv")).unwrap();
    let after: Vec<&str> = after.lines().take(before.len()).collect();
    assert_eq!(after, before, "the rows written before the kill survive unchanged");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(folder.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["resumes"], 1);
    let episodes: Vec<u64> = std::fs::read_to_string(folder.join("episodes.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(episodes, (1..=120).collect::<Vec<_>>(), "every episode once, in order");
}

fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn every_committed_report_is_what_the_report_code_writes_from_its_runs() {
    // The published numbers cannot silently disagree with the metrics code: each committed report is
    // regenerated from its saved runs alone and compared with the committed text.
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results");
    let mut checked = 0;
    for entry in std::fs::read_dir(&results).unwrap() {
        let folder = entry.unwrap().path();
        let committed = folder.join("report.md");
        if !committed.exists() {
            continue;
        }
        let copy = tempfile::tempdir().unwrap();
        copy_tree(&folder, copy.path());
        std::fs::remove_file(copy.path().join("report.md")).unwrap();
        let out = rewardmux(&["report", copy.path().to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let regenerated = std::fs::read_to_string(copy.path().join("report.md")).unwrap();
        assert!(regenerated == std::fs::read_to_string(&committed).unwrap(), "{} differs", committed.display());
        checked += 1;
    }
    assert!(checked >= 3, "the committed results are found ({checked})");
}

#[test]
fn an_experiment_refuses_a_folder_holding_a_plain_run_and_writes_nothing_there() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_experiment(dir.path(), 3, "[0]");
    let run = dir.path().join("run");
    let base = configs().join("cartpole-select.toml");
    let trained = rewardmux(&[
        "train",
        "--config",
        base.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--set",
        "train.budget={ episodes = 2 }",
    ]);
    assert!(trained.status.success(), "{}", String::from_utf8_lossy(&trained.stderr));
    let before: Vec<_> = std::fs::read_dir(&run).unwrap().map(|e| e.unwrap().file_name()).collect();
    let out = rewardmux(&["experiment", "--config", config.to_str().unwrap(), "--out", run.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("holds a run (config.toml, episodes.csv)"), "{stderr}");
    let after: Vec<_> = std::fs::read_dir(&run).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(before, after, "nothing written into the run's folder");
}

#[test]
fn every_index_run_as_its_own_process_gives_the_grid_a_normal_run_gives() {
    // What the Kubernetes Indexed Job does (deploy/k8s/experiment): one process per index of the plan, two
    // at a time on one folder, then the report; against the same grid run as one command.
    let dir = tempfile::tempdir().unwrap();
    let config = write_experiment(dir.path(), 3, "[0, 1]");
    let (whole, by_index) = (dir.path().join("whole"), dir.path().join("by-index"));
    let run = rewardmux(&["experiment", "--config", config.to_str().unwrap(), "--out", whole.to_str().unwrap()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let plan = rewardmux(&["experiment", "--plan", "--config", config.to_str().unwrap()]);
    let names: Vec<String> = String::from_utf8(plan.stdout)
        .unwrap()
        .lines()
        .enumerate()
        .map(|(i, line)| {
            let (index, name) = line.split_once(' ').unwrap();
            assert_eq!(index, i.to_string());
            name.to_owned()
        })
        .collect();
    assert_eq!(names.len(), 6);
    for pair in (0..names.len()).collect::<Vec<_>>().chunks(2) {
        let children: Vec<_> = pair
            .iter()
            .map(|i| {
                let args = ["experiment", "--config", config.to_str().unwrap(), "--out", by_index.to_str().unwrap()];
                let mut cmd = bin();
                cmd.args(args).args(["--only", &i.to_string()]);
                cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap()
            })
            .collect();
        for child in children {
            let out = child.wait_with_output().unwrap();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        }
    }
    assert!(!by_index.join("report.md").exists(), "--only writes no report");
    for name in &names {
        let read = |root: &Path| std::fs::read_to_string(root.join("runs").join(name).join("episodes.csv")).unwrap();
        assert_eq!(read(&by_index), read(&whole), "{name}: the same episodes");
    }
    let report = rewardmux(&["report", by_index.to_str().unwrap()]);
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    // The same tables (the invocations section at the end differs: other commands, other times).
    let tables = |root: &Path| {
        let text = std::fs::read_to_string(root.join("report.md")).unwrap();
        text[..text.find("## Runs").unwrap()].to_owned()
    };
    assert_eq!(tables(&by_index), tables(&whole));
}

#[test]
fn eval_and_report_on_the_wrong_folder_say_which_folder_they_want() {
    let dir = tempfile::tempdir().unwrap();
    let text = |args: &[&str]| {
        let out = support::rewardmux(args);
        assert!(!out.status.success(), "{args:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let empty = dir.path().to_str().unwrap();
    assert!(text(&["eval", empty]).contains("is not a run folder (it has no config.toml): give the folder"));
    assert!(text(&["report", empty]).contains("is not an experiment folder (it has no experiment.toml)"));
    std::fs::write(dir.path().join("config.toml"), "").unwrap();
    assert!(text(&["report", empty]).contains("it is a single run"));
    std::fs::write(dir.path().join("experiment.toml"), "").unwrap();
    std::fs::remove_file(dir.path().join("config.toml")).unwrap();
    assert!(text(&["eval", empty]).contains("it is an experiment: evaluate one of its runs"));
}

#[test]
fn config_check_on_an_experiment_file_says_how_to_check_one() {
    let file = configs().join("../experiments/acrobot.toml");
    let out = support::rewardmux(&["config", "check", file.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("is an experiment file, not a run config"), "{stderr}");
    let plan = support::rewardmux(&["experiment", "--config", file.to_str().unwrap(), "--plan"]);
    assert!(plan.status.success() && String::from_utf8_lossy(&plan.stdout).starts_with("0 "), "the advice works");
}
