//! `exo set` and `exo inject`: a running chain's therapist settings and fault injection
//! ([`exo_supervisor::set`], [`exo_supervisor::inject`]).

use super::{Outcome, SUCCESS, usage};
use crate::cli::{Cli, InjectArgs, SetArgs};
use exo_runtime::process::exit;
use exo_supervisor::set::{SetError, SetOutcome};

/// `exo set`: 0 applied, 1 refused by the stage, not answered or no pipeline, 2 invalid here.
pub fn set(cli: &Cli, a: &SetArgs) -> anyhow::Result<Outcome> {
    let Some(domain) = cli.domain.as_deref() else {
        return Err(usage(
            "--domain: say which running pipeline (exo run prints its domain at start)",
        ));
    };
    let req = exo_supervisor::set::SetArgs {
        beta: a.beta,
        patient_joints: a.patient_joints.clone(),
        automatic_tasks: a.automatic_tasks.clone(),
        exercise: a.exercise.clone(),
        timeout_s: a.timeout_s,
    };
    match exo_supervisor::set::set(domain, &req) {
        Ok(SetOutcome::Applied(what)) => {
            println!("{what}");
            Ok(SUCCESS)
        }
        Ok(SetOutcome::Refused(why) | SetOutcome::NoAnswer(why)) => {
            eprintln!("{why}");
            Ok(exit::STAGE_FAILED)
        }
        Err(SetError::NoPipeline(why)) => {
            eprintln!("error: {why}");
            Ok(exit::STAGE_FAILED)
        }
        Err(e @ (SetError::Invalid(_) | SetError::Scenario(_))) => Err(usage(e.to_string())),
        Err(e) => Err(e.into()),
    }
}

/// `exo inject` (needs `--domain`).
pub fn inject(cli: &Cli, a: &InjectArgs) -> anyhow::Result<Outcome> {
    exo_runtime::signals::install();
    let Some(domain) = cli.domain.as_deref() else {
        return Err(usage("exo inject needs --domain (printed by exo run)"));
    };
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        return Err(usage(format!("--seconds {} (must be > 0)", a.seconds)));
    }
    let n = exo_supervisor::inject::inject(domain, a.topic, a.fault, a.seconds)?;
    eprintln!("exo inject: {:?} on {:?}: {n} messages", a.fault, a.topic);
    Ok(SUCCESS)
}
