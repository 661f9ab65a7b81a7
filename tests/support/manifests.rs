//! The repository's deploy/k8s manifests, read as the tests read them: through the validator's own
//! PyYAML (installed by scripts/setup.sh), as JSON values.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub fn k8s() -> PathBuf {
    root().join("deploy/k8s")
}

pub fn validator_bin(name: &str) -> PathBuf {
    let path = root().join(".native/k8s-validate/bin").join(name);
    assert!(path.exists(), "{} is missing: run scripts/setup.sh", path.display());
    path
}

/// Every manifest file but the kustomization.
pub fn manifest_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(k8s())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml") && !p.ends_with("kustomization.yaml"))
        .collect();
    files.sort();
    files
}

/// YAML documents of `files` as JSON, through the validator's own PyYAML (no YAML parser of ours).
pub fn load_yaml(files: &[PathBuf]) -> Vec<Value> {
    let script =
        "import json, sys, yaml\nprint(json.dumps([d for f in sys.argv[1:] for d in yaml.safe_load_all(open(f))]))";
    let out = Command::new(validator_bin("python")).arg("-c").arg(script).args(files).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice::<Vec<Value>>(&out.stdout).unwrap()
}
