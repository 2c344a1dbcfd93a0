//! The cartesian process: woken by each body state, with the newest patient intent.

use crate::{Cartesian, Config, Inputs};
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{
    BodyState, JointReference, PatientIntent, Stage, TaskState, TherapistSetting, topics,
};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// Runs the cartesian process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Cartesian, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
        if cfg.upper_limb {
            return run_arm(ctx, &cfg);
        }
        let mut stage = Cartesian::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        if !stage.feasibility().feasible() {
            tracing::warn!("exercise: {}", stage.feasibility());
        }
        let settings = ctx.subscriber::<TherapistSetting>(topics::SETTINGS, Qos::Queue(8))?;
        let body = ctx.subscriber::<BodyState>(topics::BODY_STATE, Qos::Latest)?;
        let intent = ctx.subscriber::<PatientIntent>(topics::INTENT, Qos::Latest)?;
        let mut reference = ctx.publisher::<JointReference>(topics::JOINT_REFERENCE)?;
        let mut task = ctx.publisher::<TaskState>(topics::TASK_STATE)?;
        let mut status = ctx.status()?;
        event_loop::run(&[body.listener()], ctx.poll(), ctx.poll(), |now, _| {
            settings.drain(|s| match stage.apply_setting(s) {
                Ok(()) => {
                    tracing::info!("therapist setting {} applied", s.header.seq);
                    if !stage.feasibility().feasible() {
                        tracing::warn!("exercise: {}", stage.feasibility());
                    }
                }
                Err(e) => tracing::warn!("therapist setting {} refused: {e}", s.header.seq),
            });
            let b = body.latest();
            let i = intent.latest();
            let out = stage.step(
                &Inputs {
                    body: b.as_ref(),
                    intent: i.as_ref(),
                },
                now,
            );
            if let Some(r) = out.reference {
                reference.publish(r, clock::now());
                let done = clock::now();
                status.cycle(now, done.0.saturating_sub(now.0));
            }
            if let Some(t) = out.task {
                task.publish(t, clock::now());
            }
            status.tick(clock::now(), &stage);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        status.finish(clock::now(), &stage);
        Ok(())
    })
}

/// The upper-limb outer loop: the reaching exercise on absolute deadlines at `arm_rate_hz`,
/// seven joint references per cycle. A target refused at start is a configuration error; a
/// pose refused on the way holds (logged once per refusal).
fn run_arm(ctx: &exo_runtime::StageContext, cfg: &Config) -> Result<(), StageError> {
    use crate::arm::{ArmStatus, ArmTask};
    use exo_models::kinematics::arm7::{Arm7, JOINTS};
    use exo_runtime::clock::Periodic;
    use exo_types::{Header, StageCounters, Telemetry};

    struct Counts(StageCounters);
    impl Telemetry for Counts {
        fn counters(&self) -> &StageCounters {
            &self.0
        }
    }
    if !(cfg.arm_rate_hz.is_finite() && (10.0..=1000.0).contains(&cfg.arm_rate_hz)) {
        return Err(StageError::Invalid(format!(
            "cartesian.arm_rate_hz = {} (10 to 1000)",
            cfg.arm_rate_hz
        )));
    }
    let mut task = ArmTask::new(Arm7::default(), &cfg.arm)
        .map_err(|e| StageError::Invalid(format!("cartesian.arm: {e}")))?;
    let mut reference = ctx.publisher::<JointReference>(topics::JOINT_REFERENCE)?;
    let mut status = ctx.status()?;
    let mut counts = Counts(StageCounters::default());
    let period_ns = (1e9 / cfg.arm_rate_hz).round() as u64;
    let start = clock::now();
    let mut periodic = Periodic::new(start, period_ns, period_ns / 4);
    let mut seq = 0u64;
    let mut last_t: Option<f64> = None;
    let mut was_holding = false;
    while !exo_runtime::signals::requested() {
        if !clock::sleep_until(periodic.next_deadline()) {
            continue;
        }
        let now = clock::now();
        let tick = periodic.woke(now);
        let t = tick.secs_since(start);
        let r = task.step(t, last_t.map_or(0.0, |l| t - l));
        last_t = Some(t);
        let holding = matches!(r.status, ArmStatus::Holding(_));
        if let ArmStatus::Holding(why) = r.status
            && !was_holding
        {
            tracing::warn!("arm: holding: {why}");
            counts.0.stale_inputs += 1;
        }
        was_holding = holding;
        seq += 1;
        let mut m = JointReference::zeroed();
        m.header = Header::new(Stage::Cartesian, seq, tick.0);
        if holding {
            m.header.flags |= exo_types::flags::DEGRADED;
        }
        m.angle_rad[..JOINTS].copy_from_slice(&r.angle_rad);
        m.velocity_radps[..JOINTS].copy_from_slice(&r.velocity_radps);
        m.exercise_time_s = t;
        m.count = JOINTS as u8;
        reference.publish(m, clock::now());
        counts.0.outputs += 1;
        let done = clock::now();
        status.cycle(now, done.0.saturating_sub(now.0));
        periodic.done(done, 5);
        status.set_periodic(periodic.late_wakeups, periodic.overruns);
        status.tick(done, &counts);
    }
    status.finish(clock::now(), &counts);
    Ok(())
}
