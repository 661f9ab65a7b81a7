//! Committed runs retrain byte for byte in portable arithmetic (the default): a short CartPole DQN run
//! and a short Pendulum DDPG run, each trained on the CPU its `trained-by.json` names. Run on another CPU
//! kind, this test is the check that portable arithmetic repeats across machines; `scripts/fixtures.sh`
//! retrains the fixtures after a change to the arithmetic.

mod support;

use std::path::Path;

use support::bin;

#[test]
fn the_committed_fixtures_retrain_byte_for_byte() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/portable");
    let here = rewardmux_learn::arithmetic::cpu_kind();
    let mut checked = 0;
    for fixture in std::fs::read_dir(&fixtures).unwrap().map(|e| e.unwrap().path()) {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let mut train = bin();
        for variable in ["REWARDMUX_ARITHMETIC", "MKL_CBWR", "ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA"] {
            train.env_remove(variable);
        }
        let trained = train.arg("train").arg("--config").arg(fixture.join("config.toml")).arg("--out").arg(&out);
        let output = trained.output().unwrap();
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        let record = std::fs::read_to_string(fixture.join("trained-by.json")).unwrap();
        for file in ["episodes.csv", "updates.jsonl"] {
            let (committed, again) =
                (std::fs::read(fixture.join(file)).unwrap(), std::fs::read(out.join(file)).unwrap());
            assert!(
                committed == again,
                "{}/{file} differs: trained by {record}, retrained on {here}",
                fixture.display()
            );
        }
        eprintln!("{}: trained by {}, retrained on {here}: the same bytes", fixture.display(), record.trim());
        checked += 1;
    }
    assert_eq!(checked, 2, "a DQN and a DDPG fixture");
}
