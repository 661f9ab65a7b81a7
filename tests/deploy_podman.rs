//! deploy/ run for real on this machine: the two images built with podman from this build
//! (scripts/images.sh: no registry), and deploy/k8s's learner StatefulSet and worker Deployment played
//! with `podman kube play` through an overlay generated from those manifests, changed only where
//! podman 4.3 lacks what a cluster has: no Services, so both pods on the host network with the ports
//! moved to free ones (and no port mappings, which podman refuses there); no StatefulSet, so its pod
//! and its claim template's PersistentVolumeClaim; no Secret objects, so the manifest's Secret becomes
//! a podman secret, mounted as the manifests mount it. The non-root user, the read-only root
//! filesystem and the volume are the manifests'. A run trains to its budget and is read through the
//! learner's port; a second is killed mid-run and played again, continuing from its checkpoint with
//! the worker reconnecting by itself. What this cannot show: a scheduler, Service DNS, NetworkPolicy,
//! the Indexed Job (which podman 4.3 does not play).

mod support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use base64::prelude::{BASE64_STANDARD, Engine as _};
use serde_json::{Value, json};
use support::manifests::{k8s, load_yaml, root};
use support::{bin, episode_numbers, free_port, lean_worker};

/// podman with the settings this sandbox needs (crun's cgroup mode and RLIMIT_NPROC are refused
/// here), written by the test into its own containers.conf.
struct Podman {
    conf: tempfile::TempDir,
}

impl Podman {
    fn new() -> Self {
        for tool in ["podman", "runc", "mmdebstrap"] {
            let found = Command::new("sh").arg("-c").arg(format!("command -v {tool}")).output().unwrap();
            assert!(found.status.success(), "{tool} is missing: scripts/setup.sh installs it (as root, with apt-get)");
        }
        let conf = tempfile::tempdir().unwrap();
        let text = "[containers]\ndefault_ulimits = []\n[engine]\nruntime = \"runc\"\n";
        std::fs::write(conf.path().join("containers.conf"), text).unwrap();
        Self { conf }
    }

    fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut cmd = Command::new(program);
        cmd.env("CONTAINERS_CONF", self.conf.path().join("containers.conf"));
        cmd
    }

    /// `podman ARGS`, which must succeed; its stdout.
    fn run(&self, args: &[&str]) -> String {
        let output = self.command("podman").args(args).output().unwrap();
        assert!(output.status.success(), "podman {args:?}: {}", text(&output));
        String::from_utf8(output.stdout).unwrap()
    }

    /// The ids of the images no tag names.
    fn untagged_images(&self) -> std::collections::BTreeSet<String> {
        self.run(&["images", "--all", "--quiet", "--no-trunc", "--filter", "dangling=true"])
            .lines()
            .map(str::to_owned)
            .collect()
    }

    /// `podman ARGS`, whatever it says (teardown of what may not exist).
    fn quietly(&self, args: &[&str]) {
        let _ = self.command("podman").args(args).output();
    }
}

fn text(output: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr))
}

/// The manifests by kind, Secrets by name.
fn manifests() -> BTreeMap<String, Value> {
    let names = ["configmap.yaml", "secret.example.yaml", "learner-statefulset.yaml", "worker-deployment.yaml"];
    let files: Vec<PathBuf> = names.iter().map(|f| k8s().join(f)).collect();
    let key = |doc: &Value| match doc["kind"].as_str().unwrap() {
        "Secret" => doc["metadata"]["name"].as_str().unwrap().to_owned(),
        kind => kind.to_owned(),
    };
    load_yaml(&files).into_iter().map(|doc| (key(&doc), doc)).collect()
}

/// The podman secrets the learner and worker pods mount.
const SECRETS: [&str; 2] = ["rewardmux-token", "rewardmux-admin-token"];

/// `container`'s args with each `--flag=` value of `changes` replaced (each must be there).
fn with_args(container: &mut Value, changes: &[(&str, String)]) {
    let args = container["args"].as_array_mut().unwrap();
    for (flag, value) in changes {
        let arg = args.iter_mut().find(|a| a.as_str().unwrap().starts_with(&format!("{flag}="))).expect(flag);
        *arg = json!(format!("{flag}={value}"));
    }
}

/// Replaces `$(VAR)` in the arguments where VAR is the pod's own name by the downward API, as Kubernetes
/// does and podman 4.3 does not (the worker's `--name=$(POD_NAME)`, which the learner refuses unexpanded).
fn expand_pod_name(container: &mut Value, pod_name: &str) {
    let from_name = |e: &&Value| e["valueFrom"]["fieldRef"]["fieldPath"] == "metadata.name";
    let vars: Vec<String> = container["env"].as_array().map_or_else(Vec::new, |env| {
        env.iter().filter(from_name).map(|e| format!("$({})", e["name"].as_str().unwrap())).collect()
    });
    for arg in container["args"].as_array_mut().unwrap() {
        let mut text = arg.as_str().unwrap().to_owned();
        for var in &vars {
            text = text.replace(var, pod_name);
        }
        *arg = json!(text);
    }
}

/// A StatefulSet's or Deployment's pod template as a Pod named `name` on the host network.
fn pod(workload: &Value, name: &str, image: &str, args: &[(&str, String)], probe_port: u16) -> Value {
    let template = &workload["spec"]["template"];
    let mut spec = template["spec"].clone();
    spec["hostNetwork"] = json!(true);
    spec["restartPolicy"] = json!("Never");
    for volume in spec["volumes"].as_array_mut().unwrap() {
        if volume.get("secret").is_some() {
            volume["secret"]["optional"] = json!(false); // podman 4.3 dereferences it unset
        }
    }
    let container = &mut spec["containers"][0];
    let tag = container["image"].as_str().unwrap().rsplit_once(':').unwrap().0.to_owned();
    assert_eq!(tag, image.rsplit_once(':').unwrap().0.trim_start_matches("localhost/"), "the manifests' image");
    container["image"] = json!(image);
    container.as_object_mut().unwrap().remove("ports");
    with_args(container, args);
    expand_pod_name(container, name);
    for probe in ["readinessProbe", "livenessProbe"] {
        container[probe]["grpc"]["port"] = json!(probe_port);
    }
    json!({"apiVersion": "v1", "kind": "Pod", "metadata": {"name": name, "labels": template["metadata"]["labels"]}, "spec": spec})
}

/// One played deployment: its overlay files, ports and token; torn down when dropped.
struct Played<'a> {
    podman: &'a Podman,
    dir: tempfile::TempDir,
    grpc: u16,
    token: String,
}

const LEARNER: &str = "rewardmux-learner-0";
const WORKER: &str = "rewardmux-worker-0";
const VOLUME: &str = "data-rewardmux-learner-0";

impl<'a> Played<'a> {
    /// Plays the learner and the worker of deploy/k8s with the run's budget set to `budget`.
    fn start(podman: &'a Podman, tag: &str, budget: &str) -> Self {
        let mut docs = manifests();
        let (grpc, metrics, status, worker_metrics) = (free_port(), free_port(), free_port(), free_port());
        // podman 4.3 writes a Secret's `data` values into the mounted file as they are, undecoded: the
        // token is base64 text itself, so the value is the token whichever way it is read.
        let token = BASE64_STANDARD.encode(format!("played-{}-{grpc}", std::process::id()));
        let mut config = docs["ConfigMap"].clone();
        let run = config["data"]["run.toml"].as_str().unwrap();
        assert!(run.contains("budget = { episodes = 300 }"), "{run}");
        config["data"]["run.toml"] = json!(run.replace("budget = { episodes = 300 }", &format!("budget = {budget}")));
        let secrets: Vec<Value> = SECRETS
            .iter()
            .map(|name| {
                let mut secret = docs.remove(*name).unwrap();
                let value = if *name == "rewardmux-token" { token.clone() } else { BASE64_STANDARD.encode(name) };
                secret["data"] = json!({"token": value});
                secret.as_object_mut().unwrap().remove("stringData");
                secret
            })
            .collect();
        let set = &docs["StatefulSet"];
        let claim = &set["spec"]["volumeClaimTemplates"][0];
        let pvc = json!({"apiVersion": "v1", "kind": "PersistentVolumeClaim", "metadata": {"name": VOLUME}, "spec": claim["spec"]});
        let learner_args =
            [("--listen", format!("0.0.0.0:{grpc}")), ("--metrics-listen", format!("0.0.0.0:{metrics}"))];
        let mut learner = pod(set, LEARNER, &format!("localhost/rewardmux:{tag}"), &learner_args, grpc);
        let volumes = learner["spec"]["volumes"].as_array_mut().unwrap();
        volumes.push(json!({"name": claim["metadata"]["name"], "persistentVolumeClaim": {"claimName": VOLUME}}));
        let worker_args = [
            ("--learner", format!("http://127.0.0.1:{grpc}")),
            ("--listen", format!("0.0.0.0:{status}")),
            ("--metrics-listen", format!("0.0.0.0:{worker_metrics}")),
        ];
        let worker =
            pod(&docs["Deployment"], WORKER, &format!("localhost/rewardmux-worker:{tag}"), &worker_args, status);
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, docs: &[&Value]| {
            let text: Vec<String> = docs.iter().map(|d| d.to_string()).collect();
            std::fs::write(dir.path().join(name), text.join("\n---\n")).unwrap();
        };
        for secret in &secrets {
            write(&format!("{}.json", secret["metadata"]["name"].as_str().unwrap()), &[secret]);
        }
        write("all.yaml", &[&config, &pvc, &learner, &worker]);
        write("learner.yaml", &[&config, &learner]);
        let played = Self { podman, dir, grpc, token };
        played.down();
        for name in SECRETS {
            podman.run(&["secret", "create", name, played.file(&format!("{name}.json")).to_str().unwrap()]);
        }
        podman.run(&["kube", "play", played.file("all.yaml").to_str().unwrap()]);
        played
    }

    fn file(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// The learner's status through its port, with the token, or why there is none.
    fn status(&self) -> Result<Value, String> {
        let url = format!("http://127.0.0.1:{}", self.grpc);
        let out =
            bin().args(["status", "--json", "--learner", &url]).env("REWARDMUX_TOKEN", &self.token).output().unwrap();
        if !out.status.success() {
            return Err(text(&out));
        }
        serde_json::from_slice(&out.stdout).map_err(|e| format!("{e}: {}", text(&out)))
    }

    fn wait_for_status(&self, limit: Duration, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let (start, mut seen) = (Instant::now(), Vec::new());
        loop {
            let status = self.status();
            match status {
                Ok(status) if done(&status) => return status,
                Ok(status) => seen.push(status.to_string()),
                Err(why) if !seen.contains(&why) => seen.push(why),
                Err(_) => {}
            }
            assert!(start.elapsed() < limit, "{what}: {seen:?}\n{}", self.logs());
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    /// Both containers' state and logs, for a failure's message.
    fn logs(&self) -> String {
        let mut out = self.podman.command("podman").args(["ps", "-a"]).output().map(|o| text(&o)).unwrap_or_default();
        for container in [format!("{LEARNER}-learner"), format!("{WORKER}-worker")] {
            let logs = self.podman.command("podman").args(["logs", &container]).output();
            out += &format!("--- {container}\n{}", logs.map(|o| text(&o)).unwrap_or_default());
        }
        out
    }

    /// The exit code of `container` once it has exited (within `limit`).
    fn exit_code(&self, container: &str, limit: Duration) -> String {
        let out = self
            .podman
            .command("timeout")
            .arg(limit.as_secs().to_string())
            .args(["podman", "wait", container])
            .output();
        let out = out.unwrap();
        assert!(out.status.success(), "{container} did not exit within {limit:?}: {}{}", text(&out), self.logs());
        String::from_utf8(out.stdout).unwrap().trim().to_owned()
    }

    /// The run folder on the learner's volume, as the host sees it.
    fn run_folder(&self) -> PathBuf {
        let mount = self.podman.run(&["volume", "inspect", VOLUME, "--format", "{{.Mountpoint}}"]);
        Path::new(mount.trim()).join("run")
    }

    fn down(&self) {
        for pod in [LEARNER, WORKER] {
            self.podman.quietly(&["pod", "rm", "-f", pod]);
        }
        // podman keeps a ConfigMap's and a Secret's contents as volumes named after them.
        for volume in [VOLUME, "rewardmux-config"].into_iter().chain(SECRETS) {
            self.podman.quietly(&["volume", "rm", "-f", volume]);
        }
        for name in SECRETS {
            self.podman.quietly(&["secret", "rm", name]);
        }
    }
}

impl Drop for Played<'_> {
    fn drop(&mut self) {
        self.down();
    }
}

/// The two images of one tag, removed when dropped, so that a failing run does not leave ~700 MB.
struct Images<'a> {
    podman: &'a Podman,
    tag: &'a str,
}

impl Drop for Images<'_> {
    fn drop(&mut self) {
        for image in ["rewardmux", "rewardmux-worker"] {
            self.podman.quietly(&["rmi", &format!("{image}:{}", self.tag)]);
        }
    }
}

/// Held while the test runs: podman's images, pods, volumes and secrets are the machine's, not the test
/// process's, so a second test suite on the machine (a CI clone beside a developer's tree) would remove
/// this one's image and pods under it (seen: "Trying to pull localhost/rewardmux:played").
fn machine_lock() -> std::fs::File {
    let file = std::fs::File::create(std::env::temp_dir().join("rewardmux-podman-test.lock")).unwrap();
    file.lock().unwrap();
    file
}

#[test]
#[ignore = "full tier: builds the images and plays the manifests with podman, as root (cargo test --workspace -- --include-ignored)"]
fn the_images_build_and_the_played_manifests_train_a_run_and_resume_a_killed_one() {
    let _machine = machine_lock();
    let podman = Podman::new();
    let started = Instant::now();
    let tag = "played";
    let worker_bin = lean_worker().get_program().to_owned();
    let untagged_before = podman.untagged_images();
    let _images = Images { podman: &podman, tag };
    let mut images = podman.command(root().join("scripts/images.sh"));
    images.arg(tag).env("REWARDMUX_BIN", env!("CARGO_BIN_EXE_rewardmux")).env("REWARDMUX_WORKER_BIN", worker_bin);
    let built = images.output().unwrap();
    assert!(built.status.success(), "{}", text(&built));
    let left = podman.untagged_images().difference(&untagged_before).cloned().collect::<Vec<_>>();
    assert!(left.is_empty(), "the build left untagged images behind, which fill the disk build by build: {left:?}");
    let sizes = String::from_utf8(built.stdout).unwrap();
    let worker_bytes: u64 =
        sizes.lines().find(|l| l.starts_with("rewardmux-worker:")).unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    assert!(worker_bytes < 60 << 20, "{sizes}");
    eprintln!("images ({:.0} s): {sizes}", started.elapsed().as_secs_f64());

    // To the budget: status through the learner's port, the final checkpoint on the volume, written by
    // the manifests' user.
    let played = Played::start(&podman, tag, "{ steps = 60000 }");
    played.wait_for_status(Duration::from_secs(60), "status through the learner's port", |_| true);
    for container in [format!("{LEARNER}-learner"), format!("{WORKER}-worker")] {
        let settings =
            podman.run(&["inspect", "--format", "{{.HostConfig.ReadonlyRootfs}} {{.Config.User}}", &container]);
        assert_eq!(settings.trim(), "true 10001:10001", "{container}: the manifests' read-only root and user");
    }
    let url = format!("http://127.0.0.1:{}", played.grpc);
    let refused = bin().args(["status", "--learner", &url]).env_remove("REWARDMUX_TOKEN").output().unwrap();
    assert!(!refused.status.success(), "the learner asks for the Secret's token");
    assert_eq!(played.exit_code(&format!("{LEARNER}-learner"), Duration::from_secs(180)), "0");
    assert_eq!(played.exit_code(&format!("{WORKER}-worker"), Duration::from_secs(60)), "0", "told the run finished");
    let run = played.run_folder();
    assert!(run.join("checkpoints/latest").exists() && run.join("summary.json").exists());
    let owner = std::os::unix::fs::MetadataExt::uid(&std::fs::metadata(run.join("episodes.csv")).unwrap());
    assert_eq!(owner, 10001, "written by the manifests' non-root user");
    assert!(!episode_numbers(&run).is_empty());
    let used = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(used.contains("[train.budget]\nsteps = 60000"), "the overlay's ConfigMap is the run's config: {used}");
    drop(played);

    // Killed after a periodic checkpoint and played again: the worker reconnects, the run finishes.
    let played = Played::start(&podman, tag, "{ steps = 40000 }");
    let before =
        played.wait_for_status(Duration::from_secs(120), "a checkpoint", |s| s["updates"].as_u64() > Some(6000));
    podman.run(&["kill", "--signal", "KILL", &format!("{LEARNER}-learner")]);
    podman.run(&["pod", "rm", "-f", LEARNER]);
    podman.run(&["kube", "play", played.file("learner.yaml").to_str().unwrap()]);
    let resumed = played.wait_for_status(Duration::from_secs(60), "the learner played again", |_| true);
    assert!(resumed["updates"].as_u64() >= Some(5000), "continued from its checkpoint: {resumed} after {before}");
    assert_eq!(played.exit_code(&format!("{LEARNER}-learner"), Duration::from_secs(240)), "0");
    assert_eq!(played.exit_code(&format!("{WORKER}-worker"), Duration::from_secs(60)), "0", "the worker reconnected");
    let numbers = episode_numbers(&played.run_folder());
    assert_eq!(numbers, (1..=numbers.len() as u64).collect::<Vec<_>>(), "every episode once");
    drop(played);
    eprintln!("played and torn down in {:.0} s", started.elapsed().as_secs_f64());
}
