//! Every experiment file shipped in configs/experiments plans its whole grid.

#[test]
fn every_shipped_experiment_plans_its_grid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/experiments");
    let mut planned = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let experiment = rewardmux_experiment::config::ExperimentConfig::from_toml(&text)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let runs = experiment.plan(&dir).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let per_cell: usize = experiment.cells.iter().map(|c| c.strategies.len()).sum();
        assert_eq!(runs.len(), per_cell * experiment.seeds.len(), "{}", path.display());
        planned += 1;
    }
    assert!(planned >= 4);
}
