//! deploy/: the Kubernetes manifests are valid objects (checked offline against the Kubernetes schemas
//! by kubernetes-validate, installed by scripts/setup.sh), every port, probe and path in them is what
//! the binary serves, and the binary started with the manifests' own arguments serves the probes and
//! the metrics path.

mod support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use rewardmux_service::metrics::{DEFAULT_METRICS_PORT, METRICS_PATH};
use rewardmux_service::transport::DEFAULT_PORT as LEARNER_PORT;
use rewardmux_worker::status::DEFAULT_STATUS_PORT as WORKER_STATUS_PORT;
use serde_json::Value;
use support::manifests::{k8s, load_yaml, manifest_files, root, validator_bin};
use support::{bin, http_get, http_get_with, lean_worker, metrics_host, serving, spawn_announcing};

#[test]
fn manifests_are_valid_kubernetes_objects() {
    let files = manifest_files();
    assert!(files.len() >= 5, "{files:?}");
    let out = Command::new(validator_bin("kubernetes-validate")).arg("--strict").args(&files).output().unwrap();
    let report = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{report}");
    assert_eq!(report.matches(" passed for resource ").count(), load_yaml(&files).len(), "{report}");
    // The validator does catch mistakes (a misspelt field), so passing means something.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.yaml");
    std::fs::write(&bad, "apiVersion: v1\nkind: Service\nmetadata:\n  name: x\nspec:\n  portz: []\n").unwrap();
    let out = Command::new(validator_bin("kubernetes-validate")).arg("--strict").arg(&bad).output().unwrap();
    assert!(!out.status.success());
}

/// The manifests by kind (Secrets as `Secret/NAME`: there are two).
struct Manifests {
    by_kind: BTreeMap<String, Value>,
}

impl Manifests {
    fn load() -> Self {
        let mut by_kind = BTreeMap::new();
        for doc in load_yaml(&manifest_files()) {
            let mut kind = doc["kind"].as_str().unwrap().to_owned();
            if kind == "Secret" {
                kind = format!("Secret/{}", doc["metadata"]["name"].as_str().unwrap());
            }
            assert!(by_kind.insert(kind.clone(), doc).is_none(), "one {kind} expected");
        }
        Self { by_kind }
    }

    fn get(&self, kind: &str) -> &Value {
        self.by_kind.get(kind).unwrap_or_else(|| panic!("no {kind}"))
    }

    fn container(&self, kind: &str) -> &Value {
        &self.get(kind)["spec"]["template"]["spec"]["containers"][0]
    }
}

/// `--name=value` arguments (and bare flags, as "") of a container.
fn flags(container: &Value) -> BTreeMap<String, String> {
    // The learner's first argument is its subcommand; the lean worker has none.
    container["args"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a.as_str().unwrap().starts_with("--"))
        .map(|a| {
            let a = a.as_str().unwrap();
            let (name, value) = a.split_once('=').unwrap_or((a, ""));
            (name.to_owned(), value.to_owned())
        })
        .collect()
}

fn port_of(addr: &str) -> u16 {
    addr.rsplit_once(':').unwrap().1.parse().unwrap()
}

fn container_port(container: &Value, name: &str) -> u16 {
    let ports = container["ports"].as_array().unwrap();
    let port = ports.iter().find(|p| p["name"] == name).unwrap_or_else(|| panic!("no port {name}"));
    port["containerPort"].as_u64().unwrap() as u16
}

/// The mount path of `volume` and what backs it in the pod spec.
fn mount<'a>(pod: &'a Value, container: &Value, volume: &str) -> (String, Option<&'a Value>) {
    let mounts = container["volumeMounts"].as_array().unwrap();
    let path = mounts.iter().find(|m| m["name"] == volume).unwrap_or_else(|| panic!("no mount {volume}"));
    let source = pod["volumes"].as_array().and_then(|v| v.iter().find(|v| v["name"] == volume));
    (path["mountPath"].as_str().unwrap().to_owned(), source)
}

#[test]
fn every_port_probe_and_path_matches_what_the_binary_serves() {
    let m = Manifests::load();
    let kustomization = load_yaml(&[k8s().join("kustomization.yaml")]).remove(0);
    let listed: Vec<&str> =
        kustomization["resources"].as_array().unwrap().iter().map(|r| r.as_str().unwrap()).collect();
    for file in manifest_files() {
        let name = file.file_name().unwrap().to_str().unwrap();
        // The example Secret must never be applied: its token is public.
        assert_eq!(listed.contains(&name), name != "secret.example.yaml", "{name} in kustomization: {listed:?}");
    }

    let (sts, service) = (m.get("StatefulSet"), m.get("Service"));
    assert_eq!(service["spec"]["clusterIP"], "None", "headless, so workers dial the learner pod");
    assert_eq!(sts["spec"]["serviceName"], service["metadata"]["name"]);
    let pod_labels = &sts["spec"]["template"]["metadata"]["labels"];
    for (k, v) in service["spec"]["selector"].as_object().unwrap() {
        assert_eq!(&pod_labels[k], v, "the Service selects the learner pod");
    }
    let learner = m.container("StatefulSet");
    let args = flags(learner);
    assert_eq!(learner["args"][0], "learner");
    let grpc = port_of(&args["--listen"]);
    let metrics = port_of(&args["--metrics-listen"]);
    assert_eq!((grpc, metrics), (LEARNER_PORT, DEFAULT_METRICS_PORT), "the CLI's defaults");
    assert_eq!((container_port(learner, "grpc"), container_port(learner, "metrics")), (grpc, metrics));
    for probe in ["readinessProbe", "livenessProbe"] {
        assert_eq!(learner[probe]["grpc"]["port"].as_u64(), Some(u64::from(grpc)), "{probe}");
    }
    let service_ports: BTreeMap<&str, u64> = service["spec"]["ports"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["name"].as_str().unwrap(), p["port"].as_u64().unwrap()))
        .collect();
    assert_eq!(service_ports, BTreeMap::from([("grpc", u64::from(grpc)), ("metrics", u64::from(metrics))]));
    for pod in [sts, m.get("Deployment")] {
        let annotations = &pod["spec"]["template"]["metadata"]["annotations"];
        assert_eq!(annotations["prometheus.io/port"], metrics.to_string());
        assert_eq!(annotations["prometheus.io/path"], METRICS_PATH);
    }
    assert!(args.contains_key("--auto-resume"), "a restarted learner pod continues its run");

    // Paths: the config is the ConfigMap's key and equals configs/default.toml; the token is the Secret's
    // key; the run folder is on the claimed volume.
    let pod = &sts["spec"]["template"]["spec"];
    let (config_dir, config_volume) = mount(pod, learner, "config");
    let configmap = m.get("ConfigMap");
    assert_eq!(config_volume.unwrap()["configMap"]["name"], configmap["metadata"]["name"]);
    let key = args["--config"].strip_prefix(&format!("{config_dir}/")).expect("--config under the ConfigMap mount");
    let shipped = std::fs::read_to_string(root().join("configs/default.toml")).unwrap();
    assert_eq!(configmap["data"][key].as_str(), Some(shipped.as_str()), "the ConfigMap is configs/default.toml");
    let check_secret_file = |pod: &Value, container: &Value, args: &BTreeMap<String, String>, flag, volume| {
        let secret = m.get(&format!("Secret/rewardmux-{volume}"));
        let (dir, source) = mount(pod, container, volume);
        assert_eq!(source.unwrap()["secret"]["secretName"], secret["metadata"]["name"]);
        let key = args[flag].strip_prefix(&format!("{dir}/")).expect("the file under the Secret's mount");
        assert!(secret["stringData"][key].is_string(), "the Secret has key {key}");
    };
    let check_token = |pod, container, args| check_secret_file(pod, container, args, "--token-file", "token");
    check_token(pod, learner, &args);
    // The operator token is the learner's alone: a worker holds the run's token and cannot stop it.
    check_secret_file(pod, learner, &args, "--admin-token-file", "admin-token");
    let (data_dir, _) = mount(pod, learner, "data");
    assert_eq!(sts["spec"]["volumeClaimTemplates"][0]["metadata"]["name"], "data");
    assert!(args["--out"].starts_with(&format!("{data_dir}/")), "checkpoints on the persistent volume");

    let deployment = m.get("Deployment");
    let worker = m.container("Deployment");
    let worker_args = flags(worker);
    assert!(worker["args"][0].as_str().unwrap().starts_with("--"), "the lean binary takes no subcommand");
    let learner_url = format!(
        "http://{}-0.{}:{grpc}",
        sts["metadata"]["name"].as_str().unwrap(),
        service["metadata"]["name"].as_str().unwrap()
    );
    assert_eq!(worker_args["--learner"], learner_url, "the learner pod's stable DNS name");
    let status = port_of(&worker_args["--listen"]);
    assert_eq!((status, port_of(&worker_args["--metrics-listen"])), (WORKER_STATUS_PORT, DEFAULT_METRICS_PORT));
    assert_eq!((container_port(worker, "status"), container_port(worker, "metrics")), (status, DEFAULT_METRICS_PORT));
    for probe in ["readinessProbe", "livenessProbe"] {
        assert_eq!(worker[probe]["grpc"]["port"].as_u64(), Some(u64::from(status)), "{probe}");
    }
    check_token(&deployment["spec"]["template"]["spec"], worker, &worker_args);
    let worker_volumes = deployment["spec"]["template"]["spec"]["volumes"].as_array().unwrap();
    assert!(!worker_volumes.iter().any(|v| v["secret"]["secretName"] == "rewardmux-admin-token"));
    assert!(!worker_args.contains_key("--admin-token-file"));
    let tag = |image: &Value| image.as_str().unwrap().split_once(':').unwrap().1.to_owned();
    assert_eq!(worker["image"].as_str().unwrap().split(':').next(), Some("rewardmux-worker"));
    assert_eq!(tag(&learner["image"]), tag(&worker["image"]), "both images from one build");

    // Every image (each stage but the build) runs as the user the pods demand and exposes these ports.
    let dockerfile = std::fs::read_to_string(root().join("deploy/docker/Dockerfile")).unwrap();
    let user = pod["securityContext"]["runAsUser"].as_u64().unwrap();
    for image in ["FROM scratch AS worker", " AS python-worker", " AS runtime"] {
        let stage = dockerfile.split(image).nth(1).expect(image).split("\nFROM ").next().unwrap();
        assert!(stage.contains(&format!("USER {user}:{user}")), "{image} runs as {user}");
    }
    assert!(dockerfile.contains(&format!("EXPOSE {grpc} {status} {metrics}")));
    let worker_stage = &dockerfile[dockerfile.find("FROM scratch AS worker").expect("a worker target")..];
    assert!(worker_stage.contains(&format!("EXPOSE {status} {metrics}")));
    assert!(worker_stage.contains("ENTRYPOINT [\"/usr/local/bin/rewardmux-worker\"]"));
}

/// `arg` with the container's addresses and paths mapped onto this machine.
fn local(arg: &str, paths: &[(String, PathBuf)]) -> String {
    let Some((flag, value)) = arg.split_once('=') else { return arg.to_owned() };
    if value.starts_with("0.0.0.0:") {
        return format!("{flag}=127.0.0.1:0");
    }
    for (container_path, here) in paths {
        if let Some(rest) = value.strip_prefix(&format!("{container_path}/")) {
            return format!("{flag}={}", here.join(rest).display());
        }
    }
    arg.replace("$(POD_NAME)", "pod-0")
}

#[test]
fn the_binary_serves_the_probes_and_metrics_with_the_manifests_arguments() {
    let m = Manifests::load();
    let dir = tempfile::tempdir().unwrap();
    let (config_dir, token_dir, admin_dir, data_dir) =
        (dir.path().join("config"), dir.path().join("token"), dir.path().join("admin"), dir.path().join("data"));
    for d in [&config_dir, &token_dir, &admin_dir, &data_dir] {
        std::fs::create_dir_all(d).unwrap();
    }
    for (key, value) in m.get("ConfigMap")["data"].as_object().unwrap() {
        std::fs::write(config_dir.join(key), value.as_str().unwrap()).unwrap();
    }
    std::fs::write(token_dir.join("token"), "test-token").unwrap();
    std::fs::write(admin_dir.join("token"), "test-admin-token").unwrap();
    let pod = |kind: &str| &m.get(kind)["spec"]["template"]["spec"];
    let mounts = |kind: &str, container: &Value| -> Vec<(String, PathBuf)> {
        ["config", "token", "admin-token", "data"]
            .into_iter()
            .zip([&config_dir, &token_dir, &admin_dir, &data_dir])
            .filter(|(volume, _)| container["volumeMounts"].as_array().unwrap().iter().any(|v| v["name"] == *volume))
            .map(|(volume, here)| (mount(pod(kind), container, volume).0, here.clone()))
            .collect()
    };

    let learner = m.container("StatefulSet");
    let paths = mounts("StatefulSet", learner);
    let args: Vec<String> =
        learner["args"].as_array().unwrap().iter().map(|a| local(a.as_str().unwrap(), &paths)).collect();
    let (_learner, lines) = spawn_announcing(bin().args(&args), &["listening on ", "metrics on http://"]);
    let url = format!("http://{}", lines[0]);
    let learner_metrics = metrics_host(&lines[1]);

    let worker = m.container("Deployment");
    let paths = mounts("Deployment", worker);
    let worker_args: Vec<String> = worker["args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            let a = a.as_str().unwrap();
            if a.starts_with("--learner=") { format!("--learner={url}") } else { local(a, &paths) }
        })
        .collect();
    let (_worker, lines) =
        spawn_announcing(lean_worker().args(&worker_args), &["worker status on ", "metrics on http://"]);
    let worker_status = format!("http://{}", lines[0]);
    let worker_metrics = metrics_host(&lines[1]);

    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        assert!(serving(&url).await, "the learner answers its gRPC probe");
        assert!(serving(&worker_status).await, "the worker answers its gRPC probe");
    });
    // The worker registers under its pod name and streams with the token; the learner writes to the volume.
    let start = Instant::now();
    loop {
        let (status, _, body) = http_get_with(&learner_metrics, METRICS_PATH, Some("test-token"));
        assert!(status.contains("200"), "{status}");
        if body.contains("worker=\"1/pod-0\"") && support::parse_openmetrics(&body)["rewardmux_env_steps_total"] > 0.0 {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "the worker never streamed: {body}");
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(http_get_with(&worker_metrics, METRICS_PATH, Some("test-token")).0.contains("200"));
    // The metrics ports face the cluster: a scrape without the token is refused.
    for metrics in [&learner_metrics, &worker_metrics] {
        assert!(http_get(metrics, METRICS_PATH).0.contains("401"), "{metrics}");
    }
    assert!(data_dir.join("run/config.toml").exists(), "the run folder is on the data volume");
}

#[test]
fn the_image_copies_every_native_library_the_binary_loads() {
    // The runtime stage has no .native/: every library the binary resolves there must be in what
    // scripts/image-artifacts.sh assembles for it (the Dockerfile's build stage and scripts/images.sh).
    let out = Command::new("ldd").arg(env!("CARGO_BIN_EXE_rewardmux")).output().unwrap();
    assert!(out.status.success());
    let ldd = String::from_utf8(out.stdout).unwrap();
    let native: Vec<&str> = ldd
        .lines()
        .filter(|l| l.contains("/.native/"))
        .map(|l| l.split("=>").nth(1).unwrap().split_whitespace().next().unwrap())
        .collect();
    assert!(native.len() >= 5, "libtorch and MuJoCo resolve into .native: {ldd}");
    let artifacts = tempfile::tempdir().unwrap();
    let worker = lean_worker().get_program().to_owned();
    let mut assemble = Command::new(root().join("scripts/image-artifacts.sh"));
    let out = assemble.arg(env!("CARGO_BIN_EXE_rewardmux")).arg(worker).arg(artifacts.path()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for path in native {
        let name = Path::new(path).file_name().unwrap();
        assert!(artifacts.path().join("lib").join(name).exists(), "the image lacks {path}");
    }
    let dockerfile = std::fs::read_to_string(root().join("deploy/docker/Dockerfile")).unwrap();
    assert!(
        dockerfile.contains("scripts/image-artifacts.sh target/release/rewardmux target/release/rewardmux-worker /out")
    );
    assert!(dockerfile.contains("COPY --from=artifacts /out/lib/ /opt/rewardmux/lib/"));
}

#[test]
fn the_worker_image_root_streams_to_a_real_learner() {
    // The worker image is scratch plus what scripts/worker-image-root.sh assembles: run the worker from
    // that folder as its root (chroot, as root in CI), against a learner on loopback.
    let image = tempfile::tempdir().unwrap();
    let worker_bin = lean_worker().get_program().to_owned();
    let out =
        Command::new(root().join("scripts/worker-image-root.sh")).arg(&worker_bin).arg(image.path()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes: u64 = String::from_utf8(out.stdout).unwrap().trim().parse().unwrap();
    assert!(bytes < 60 << 20, "the worker image is {bytes} bytes");
    let run = tempfile::tempdir().unwrap();
    let config = root().join("configs/default.toml");
    let learner_args = ["learner", "--listen", "127.0.0.1:0", "--out"];
    let (_learner, lines) =
        spawn_announcing(bin().args(learner_args).arg(run.path()).arg("--config").arg(&config), &["listening on "]);
    let url = format!("http://{}", lines[0]);
    let mut chrooted = Command::new("chroot");
    chrooted.arg(image.path()).args(["/usr/local/bin/rewardmux-worker", "--learner", &url, "--name", "chrooted"]);
    let _worker = support::Proc(chrooted.env("LD_LIBRARY_PATH", "/opt/rewardmux/lib").spawn().unwrap());
    let start = Instant::now();
    loop {
        let out = bin().args(["status", "--json", "--learner", &url]).output().unwrap();
        let status: Value = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
        let streamed = status["workers"]
            .as_array()
            .is_some_and(|w| w.iter().any(|w| w["name"] == "chrooted" && w["env_steps"].as_u64().unwrap_or(0) > 0));
        if streamed {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "the chrooted worker never streamed: {status}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn the_experiment_job_is_valid_and_runs_every_index_of_the_plan() {
    let folder = k8s().join("experiment");
    let files: Vec<PathBuf> = ["pvc.yaml", "job.yaml", "report-job.yaml"].iter().map(|f| folder.join(f)).collect();
    let out = Command::new(validator_bin("kubernetes-validate")).arg("--strict").args(&files).output().unwrap();
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let docs = load_yaml(&files);
    let (pvc, job, report) = (&docs[0], &docs[1], &docs[2]);
    assert_eq!(job["spec"]["completionMode"], "Indexed");
    let container = &job["spec"]["template"]["spec"]["containers"][0];
    let args = flags(container);
    assert_eq!(args["--only"], "$(JOB_COMPLETION_INDEX)", "each pod runs its own index");
    // The image holds configs/ at /etc/rewardmux/configs (the Dockerfile's COPY).
    let dockerfile = std::fs::read_to_string(root().join("deploy/docker/Dockerfile")).unwrap();
    assert!(dockerfile.contains("COPY configs/ /etc/rewardmux/configs/"));
    let config = root().join(args["--config"].strip_prefix("/etc/rewardmux/").expect("a config of the image"));
    let plan = bin().args(["experiment", "--plan", "--config"]).arg(&config).output().unwrap();
    assert!(plan.status.success(), "{}", String::from_utf8_lossy(&plan.stderr));
    let runs = String::from_utf8(plan.stdout).unwrap().lines().count() as u64;
    assert_eq!(job["spec"]["completions"].as_u64(), Some(runs), "one completion per run of {}", config.display());
    // The runs and the report share one volume and one folder.
    let mount = container["volumeMounts"][0]["mountPath"].as_str().unwrap();
    assert!(args["--out"].starts_with(&format!("{mount}/")), "the runs are written to the shared volume");
    let report_container = &report["spec"]["template"]["spec"]["containers"][0];
    assert_eq!(report_container["args"][1].as_str(), Some(args["--out"].as_str()), "the report reads that folder");
    for pod in [&job["spec"]["template"]["spec"], &report["spec"]["template"]["spec"]] {
        assert_eq!(pod["volumes"][0]["persistentVolumeClaim"]["claimName"], pvc["metadata"]["name"]);
    }
    assert_eq!(pvc["spec"]["accessModes"][0], "ReadWriteMany", "pods on several nodes write to it");
}

#[test]
fn the_external_experiment_job_pairs_each_run_with_the_python_worker_its_config_names() {
    let folder = k8s().join("experiment");
    let file = folder.join("external-job.yaml");
    let out = Command::new(validator_bin("kubernetes-validate")).arg("--strict").arg(&file).output().unwrap();
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let job = &load_yaml(&[file])[0];
    let pod = &job["spec"]["template"]["spec"];
    let (run, worker) = (&pod["containers"][0], &pod["initContainers"][0]);
    assert_eq!(worker["restartPolicy"], "Always", "a native sidecar: stopped once the run's container exits");
    let (run_args, worker_args) = (flags(run), flags(worker));
    assert_eq!(run_args["--only"], "$(JOB_COMPLETION_INDEX)");
    // The worker reaches the run's learner over the pod's loopback.
    let listen = &run_args["--learner-listen"];
    assert!(listen.starts_with("127.0.0.1:"), "{listen}");
    assert_eq!(worker_args["--learner"], format!("http://{listen}"));
    // One completion per run of the plan, and every run's config names the worker the sidecar is.
    let experiment = root().join(run_args["--config"].strip_prefix("/etc/rewardmux/").unwrap());
    let plan = bin().args(["experiment", "--plan", "--config"]).arg(&experiment).output().unwrap();
    assert!(plan.status.success(), "{}", String::from_utf8_lossy(&plan.stderr));
    let runs = String::from_utf8(plan.stdout).unwrap().lines().count() as u64;
    assert_eq!(job["spec"]["completions"].as_u64(), Some(runs));
    let text = std::fs::read_to_string(&experiment).unwrap();
    let cells: toml::Table = toml::from_str(&text).unwrap();
    for cell in cells["cells"].as_array().unwrap() {
        let config = experiment.parent().unwrap().join(cell["config"].as_str().unwrap());
        let config: toml::Table = toml::from_str(&std::fs::read_to_string(&config).unwrap()).unwrap();
        let launch: Vec<&str> =
            config["env"]["external"]["worker"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
        assert_eq!(&launch[..3], ["python", "-m", "rewardmux_worker"], "the image's entrypoint");
        for pair in launch[3..].chunks(2) {
            assert_eq!(worker_args.get(pair[0]).map(String::as_str), Some(pair[1]), "the sidecar's {}", pair[0]);
            if pair[0] == "--signals" {
                assert!(root().join(pair[1]).exists(), "{} is in the image, relative to its WORKDIR", pair[1]);
            }
        }
    }
    // The sidecar's image: the Python worker package, run from the folder those paths are relative to.
    let dockerfile = std::fs::read_to_string(root().join("deploy/docker/Dockerfile")).unwrap();
    let stage = dockerfile.split("AS python-worker").nth(1).expect("a python-worker stage");
    for line in [
        "WORKDIR /opt/rewardmux",
        "COPY python/ /opt/rewardmux/python/",
        "ENTRYPOINT [\"python\", \"-m\", \"rewardmux_worker\"]",
    ] {
        assert!(stage.contains(line), "the python-worker stage lacks {line:?}");
    }
    assert_eq!(worker["startupProbe"]["grpc"]["port"].as_u64(), Some(port_of(&worker_args["--listen"]) as u64));
}
