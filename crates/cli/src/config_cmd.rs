//! The run-config flags every command shares, and `rewardmux config check` and `config defaults`.

use std::path::Path;

use anyhow::Result;
use rewardmux_actor::RunConfig;
use rewardmux_learn::config_file;

/// Changes to a run config from the command line.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Overrides {
    /// The run's seed (`train.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Set one setting, by its dotted name: `--set agent.lr=0.0005 --set strategy.kind=\"sum\"`
    /// (a TOML value; a bare word is taken as a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl Overrides {
    fn library(&self) -> config_file::Overrides {
        config_file::Overrides { seed: self.seed, set: self.set.clone() }
    }
}

/// [`config_file::load`] with the command's overrides.
pub fn load(path: Option<&Path>, overrides: &Overrides) -> Result<RunConfig> {
    Ok(config_file::load(path, &overrides.library())?)
}

/// [`config_file::resumed`] with the command's overrides.
pub fn resumed(dir: &Path, given: Option<&Path>, overrides: &Overrides) -> Result<RunConfig> {
    Ok(config_file::resumed(dir, given, &overrides.library())?)
}

/// `rewardmux config check [FILE]`: the config as a run would use it, every default written out.
pub fn check(path: Option<&Path>, overrides: &Overrides) -> Result<()> {
    let config = config_file::load_run_config(path, &overrides.library())?;
    print!("{}", toml::to_string(&config)?);
    Ok(())
}

/// `rewardmux config defaults --agent KIND`: [`crate::config_template::defaults`].
pub fn defaults(kind: &str) -> Result<String> {
    Ok(crate::config_template::defaults(kind)?)
}
