//! The run's configuration: one TOML file, `[runtime]` plus a section per stage.
//!
//! Every section and every key is optional (defaults in each stage's `impl Default`, checked in
//! as `config/default.toml`); an unknown section or key is an error naming it.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole configuration of a run.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ExoConfig {
    /// Settings every process shares.
    pub runtime: exo_runtime::RuntimeConfig,
    /// The simulated plant.
    pub plant: exo_plant::Config,
    /// Acquisition.
    pub acquisition: exo_acquisition::Config,
    /// Fusion.
    pub fusion: exo_fusion::Config,
    /// Synergy.
    pub synergy: exo_synergy::Config,
    /// The outer loop.
    pub cartesian: exo_cartesian::Config,
    /// The inner loop.
    pub joint: exo_joint::Config,
}

impl ExoConfig {
    /// Parses and validates a configuration text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> anyhow::Result<Self> {
        let cfg: ExoConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        Ok(cfg)
    }

    /// Loads `path`, or the defaults when `path` is `None`.
    pub fn load(path: Option<&Path>) -> anyhow::Result<Self> {
        match path {
            None => Ok(Self::default()),
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", p.display()))?;
                Self::parse(&text, &p.display().to_string())
            }
        }
    }

    /// The configuration as TOML (what `exo config show` prints).
    pub fn to_toml(&self) -> anyhow::Result<String> {
        Ok(toml::to_string(self)?)
    }

    /// Checks every section.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.runtime.validate().map_err(anyhow::Error::msg)?;
        self.plant.validate()?;
        self.acquisition.validate()?;
        self.fusion.validate()?;
        self.synergy.validate()?;
        self.cartesian.validate()?;
        self.joint.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[ignore = "writes config/default.toml; run by hand after changing a default"]
    fn regenerate_default_toml() {
        let text = format!(
            "# exo-pipeline: every setting and its default (units in the key names).\n\
             # Generated from the code's defaults; a test keeps the two equal.\n\
             # Regenerate: cargo test -p exo --lib regenerate_default_toml -- --ignored\n\n{}",
            ExoConfig::default().to_toml().unwrap()
        );
        std::fs::write(
            concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/default.toml"),
            text,
        )
        .unwrap();
    }

    #[test]
    fn checked_in_default_toml_equals_the_code_defaults() {
        let text = include_str!("../../../config/default.toml");
        let parsed = ExoConfig::parse(text, "config/default.toml").unwrap();
        assert_eq!(parsed, ExoConfig::default());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let e = ExoConfig::parse("[joint]\nrate_hz = 0.0\n", "x.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml: joint.rate_hz = 0 (must be finite and > 0)"
        );
        let e = ExoConfig::parse("[joint]\nrate_hzz = 10.0\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("unknown field `rate_hzz`"), "{e}");
        let e = ExoConfig::parse("[jiont]\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("unknown field `jiont`"), "{e}");
        let e = ExoConfig::parse("[cartesian]\nbeta = 2.0\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("cartesian.beta = 2"), "{e}");
    }
}
