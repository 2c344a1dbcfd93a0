//! The shipped scenarios (`scenarios/*.toml`): configuration overlays that reproduce the
//! thesis's exercises. Embedded in the binary, so `exo simulate a2` works from any folder; a
//! path to a file works too.

use crate::config::{ExoConfig, LoadError};

/// Name and text of every shipped scenario.
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "stand_to_sit",
        include_str!("../../scenarios/stand_to_sit.toml"),
    ),
    ("a1", include_str!("../../scenarios/a1.toml")),
    ("a2", include_str!("../../scenarios/a2.toml")),
    (
        "knees_then_hips",
        include_str!("../../scenarios/knees_then_hips.toml"),
    ),
    (
        "knees_then_hips_network",
        include_str!("../../scenarios/knees_then_hips_network.toml"),
    ),
    (
        "knees_and_hips_together",
        include_str!("../../scenarios/knees_and_hips_together.toml"),
    ),
    ("b1", include_str!("../../scenarios/b1.toml")),
    ("b2", include_str!("../../scenarios/b2.toml")),
    ("b3", include_str!("../../scenarios/b3.toml")),
    ("sts_cycle", include_str!("../../scenarios/sts_cycle.toml")),
];

/// The text of scenario `name` (a shipped name, or a path to a TOML file), with its origin.
pub fn text(name: &str) -> Result<(String, String), LoadError> {
    if let Some((n, t)) = SCENARIOS.iter().find(|(n, _)| *n == name) {
        return Ok((format!("scenario {n}"), (*t).to_string()));
    }
    let p = std::path::Path::new(name);
    if p.exists() {
        let t = std::fs::read_to_string(p).map_err(|source| LoadError::Read {
            path: name.to_string(),
            source,
        })?;
        return Ok((name.to_string(), t));
    }
    let names: Vec<&str> = SCENARIOS.iter().map(|(n, _)| *n).collect();
    Err(LoadError::UnknownScenario {
        name: name.to_string(),
        known: names.join(", "),
    })
}

/// The configuration of scenario `name`.
pub fn load(name: &str) -> Result<ExoConfig, LoadError> {
    let (origin, t) = text(name)?;
    ExoConfig::parse(&t, &origin)
}

/// A command's configuration: scenario `name`, or the `--config` file (or the defaults);
/// both at once is an error.
pub fn load_either(
    scenario: Option<&str>,
    config: Option<&std::path::Path>,
) -> Result<ExoConfig, LoadError> {
    match (scenario, config) {
        (Some(_), Some(_)) => Err(LoadError::ScenarioAndConfig),
        (Some(name), None) => load(name),
        (None, c) => ExoConfig::load(c),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_scenario_parses_and_validates() {
        for (n, _) in SCENARIOS {
            load(n).unwrap_or_else(|e| panic!("{n}: {e}"));
        }
        assert_eq!(load("stand_to_sit").unwrap(), ExoConfig::default());
    }

    #[test]
    fn unknown_scenarios_and_bad_fields_are_named() {
        let e = load("zz").unwrap_err().to_string();
        assert!(
            e.contains("unknown scenario \"zz\"") && e.contains("a2"),
            "{e}"
        );
        let e = ExoConfig::parse("[cartesian.exercise]\nduration_s = 15.0\n", "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing field `cog_x`"), "{e}");
        let e = load_either(Some("a1"), Some(std::path::Path::new("x.toml")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not both"), "{e}");
        assert_eq!(load_either(Some("a1"), None).unwrap(), load("a1").unwrap());
        assert_eq!(load_either(None, None).unwrap(), ExoConfig::default());
    }
}
