//! `exo set`: a therapist's settings to a running pipeline (β, which joints the patient drives,
//! which tasks stay automatic, the exercise). Checked here first, then by the cartesian stage,
//! which applies the whole setting or nothing and echoes the outcome in its task states.

use exo_cartesian::{Config as CartesianConfig, check_setting, encode_setting, mask_bits as bits};
use exo_runtime::clock;
use exo_runtime::domain::Domain;
use exo_runtime::topic::{PublisherPort, Qos, SubscriberPort};
use exo_types::setting::Refusal;
use exo_types::topology::Topic;
use exo_types::{MonoTime, TaskState, TherapistSetting};

/// A therapist's setting: what to change (`None`: leave as it is).
#[derive(Clone, Debug, Default)]
pub struct SetArgs {
    /// Patient involvement β in [0, 1].
    pub beta: Option<f64>,
    /// Joints the patient drives: a comma list of ankle, knee, hip, or none.
    pub patient_joints: Option<String>,
    /// Tasks the automatic loop keeps: a comma list of cog_x, cog_z, trunk, or none.
    pub automatic_tasks: Option<String>,
    /// A shipped scenario or a scenario file whose exercise to switch to.
    pub exercise: Option<String>,
    /// Seconds to wait for the cartesian stage's answer.
    pub timeout_s: f64,
}

/// Why a setting was not applied.
#[derive(Debug, thiserror::Error)]
pub enum SetError {
    /// Refused here before anything was sent (exit status 2).
    #[error("{0}")]
    Invalid(String),
    /// The exercise's scenario does not load (exit status 2).
    #[error(transparent)]
    Scenario(#[from] exo_chain::LoadError),
    /// No pipeline answers in the domain (exit status 1).
    #[error("{0}")]
    NoPipeline(String),
    /// The domain or a topic could not be set up (exit status 3).
    #[error(transparent)]
    Domain(#[from] exo_runtime::domain::DomainError),
    /// A topic could not be opened (exit status 3).
    #[error(transparent)]
    Topic(#[from] exo_runtime::topic::TopicError),
}

/// What became of a setting that was sent.
#[derive(Clone, Debug, PartialEq)]
pub enum SetOutcome {
    /// The cartesian stage applied it: what is now in effect.
    Applied(String),
    /// The cartesian stage refused it: why.
    Refused(String),
    /// No answer within the timeout.
    NoAnswer(String),
}

macro_rules! bail {
    ($($t:tt)*) => {
        return Err(SetError::Invalid(format!($($t)*)))
    };
}

const JOINTS: [&str; 3] = ["ankle", "knee", "hip"];
const TASKS: [&str; 3] = ["cog_x", "cog_z", "trunk"];

/// Parses `knee,hip` (or `none`) against the allowed names.
pub fn parse_set(text: &str, names: [&str; 3], what: &str) -> Result<[bool; 3], SetError> {
    let mut out = [false; 3];
    if text.trim() == "none" {
        return Ok(out);
    }
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        match names.iter().position(|n| *n == part) {
            Some(i) => out[i] = true,
            None => bail!(
                "{what}: unknown name {part:?}; use {} or none",
                names.join(", ")
            ),
        }
    }
    Ok(out)
}

/// The setting the arguments ask for, checked against the running state `task` (β and roles
/// in effect) as far as this side can; the cartesian stage checks it again.
pub fn build(
    args: &SetArgs,
    task: &TaskState,
    seq: u64,
    now_ns: u64,
) -> Result<TherapistSetting, SetError> {
    if let Some(b) = args.beta
        && !(0.0..=1.0).contains(&b)
    {
        bail!("--beta {b}: must be in [0, 1] (0 tutoring, 1 coordination); nothing was changed");
    }
    let roles = match (&args.patient_joints, &args.automatic_tasks) {
        (None, None) => None,
        (p, a) => Some((
            match a {
                Some(t) => parse_set(t, TASKS, "--automatic-tasks")?,
                None => bits(task.automatic_mask),
            },
            match p {
                Some(t) => parse_set(t, JOINTS, "--patient-joints")?,
                None => bits(task.patient_mask),
            },
        )),
    };
    let exercise = match &args.exercise {
        Some(name) => Some(exo_chain::scenario::load(name)?.cartesian),
        None => None,
    };
    if args.beta.is_none() && roles.is_none() && exercise.is_none() {
        bail!("nothing to set: give --beta, --patient-joints, --automatic-tasks or --exercise");
    }
    let msg = encode_setting(
        args.beta,
        roles,
        exercise.as_ref().map(|c| (&c.exercise, &c.gains, c.lambda)),
        seq,
        now_ns,
    );
    // The running roles and β, as the task state reports them, with this setting on top.
    let mut current = CartesianConfig::default();
    current.beta = task.beta;
    current.automatic_tasks = bits(task.automatic_mask);
    current.patient_joints = bits(task.patient_mask);
    if let Some(c) = &exercise {
        current.velocity_limit_radps = c.velocity_limit_radps;
    }
    check_setting(&current, Some(task), &msg)
        .map_err(|e| SetError::Invalid(format!("refused: {e}; nothing was changed")))?;
    Ok(msg)
}

/// Sends the setting to the chain running in `domain` and waits for the cartesian stage's
/// answer (echoed in its task states). Whatever happens, the domain's files are removed if no
/// pipeline turned out to be there.
pub fn set(domain: &str, args: &SetArgs) -> Result<SetOutcome, SetError> {
    let d = Domain::new(domain)?;
    let r = send(&d, args);
    if matches!(r, Err(SetError::NoPipeline(_))) {
        // Nobody lives in the domain: what this client created there (iceoryx2's node
        // management files) would stay in /dev/shm.
        d.remove_leftovers_if_unused();
    }
    r
}

fn send(domain: &Domain, args: &SetArgs) -> Result<SetOutcome, SetError> {
    let node = domain.node("exo-set")?;
    let tasks = SubscriberPort::<TaskState>::new(&node, Topic::TaskState.name(), Qos::Latest)?;
    let wait_task = |until: MonoTime| -> Option<TaskState> {
        loop {
            if let Some(t) = tasks.latest() {
                return Some(t);
            }
            if clock::now() >= until {
                return None;
            }
            clock::sleep_until(clock::now().plus_secs(0.01));
        }
    };
    let Some(task) = wait_task(clock::now().plus_secs(1.0)) else {
        return Err(SetError::NoPipeline(format!(
            "no running pipeline in domain {}: no task state within 1 s",
            domain.name()
        )));
    };
    let now = clock::now();
    let seq = now.0 / 1000;
    let msg = build(args, &task, seq, now.0)?;
    let mut publisher = PublisherPort::<TherapistSetting>::new(&node, Topic::Settings.name())?;
    let deadline = clock::now().plus_secs(args.timeout_s);
    let mut next_send = clock::now();
    loop {
        let now = clock::now();
        if now >= next_send {
            // Repeated until answered; the stage handles a sequence number once.
            publisher.publish(msg, now);
            next_send = now.plus_secs(0.1);
        }
        if let Some(t) = tasks.latest() {
            if t.settings_seq == seq {
                return Ok(SetOutcome::Applied(format!(
                    "applied (setting {seq}): beta {}, automatic tasks {:#05b}, patient joints {:#05b}",
                    t.beta, t.automatic_mask, t.patient_mask
                )));
            }
            if t.settings_refused_seq == seq {
                let why = Refusal::try_from(t.settings_refusal)
                    .ok()
                    .map_or("unknown reason", Refusal::describe);
                return Ok(SetOutcome::Refused(format!(
                    "refused by the cartesian stage: {why} (its log has the detail); nothing was changed"
                )));
            }
        }
        if now >= deadline {
            return Ok(SetOutcome::NoAnswer(format!(
                "no answer from the cartesian stage within {} s; the setting may not have arrived",
                args.timeout_s
            )));
        }
        clock::sleep_until(now.plus_secs(0.01));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> SetArgs {
        SetArgs {
            beta: None,
            patient_joints: None,
            automatic_tasks: None,
            exercise: None,
            timeout_s: 2.0,
        }
    }

    fn standing() -> TaskState {
        let mut t = TaskState::zeroed();
        t.cog_est_m = [0.0, 0.907];
        t.automatic_mask = 0b111;
        t
    }

    #[test]
    fn invalid_settings_are_refused_here_with_the_reason() {
        let t = standing();
        let mut a = args();
        assert!(
            build(&a, &t, 1, 1)
                .unwrap_err()
                .to_string()
                .contains("nothing to set")
        );
        a.beta = Some(1.5);
        assert!(
            build(&a, &t, 1, 1)
                .unwrap_err()
                .to_string()
                .contains("[0, 1]")
        );
        a.beta = Some(0.5);
        a.patient_joints = Some("hip".into());
        a.automatic_tasks = Some("cog_x".into());
        let e = build(&a, &t, 1, 1).unwrap_err().to_string();
        assert!(e.contains("COG_z is neither automatic nor driven"), "{e}");
        a.patient_joints = Some("hip,elbow".into());
        let e = build(&a, &t, 1, 1).unwrap_err().to_string();
        assert!(e.contains("unknown name \"elbow\""), "{e}");
        // An exercise that starts sitting is refused while the patient stands.
        let mut a = args();
        a.exercise = Some("knees_then_hips".into());
        assert!(build(&a, &t, 1, 1).is_ok());
        let mut sitting = standing();
        sitting.cog_est_m = [0.0, 0.8];
        let e = build(&a, &sitting, 1, 1).unwrap_err().to_string();
        assert!(e.contains("starts too far"), "{e}");
    }

    #[test]
    fn a_consistent_setting_is_encoded_with_only_its_fields() {
        let t = standing();
        let mut a = args();
        a.beta = Some(1.0);
        a.patient_joints = Some("hip".into());
        a.automatic_tasks = Some("cog_x,cog_z".into());
        let m = build(&a, &t, 7, 1).unwrap();
        assert_eq!(
            m.fields,
            exo_types::setting::BETA | exo_types::setting::ROLES
        );
        assert_eq!(
            (m.beta, m.automatic_mask, m.patient_mask),
            (1.0, 0b011, 0b100)
        );
        assert_eq!(m.header.seq, 7);
        assert_eq!(parse_set("none", JOINTS, "x").unwrap(), [false; 3]);
    }
}
