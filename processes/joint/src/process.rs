//! The joint process: the 1 kHz loop around [`JointStage`], woken by each joint state.

use crate::{Config, Inputs, JointStage};
use core::time::Duration;
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{ControlCommand, JointCommand, JointReference, JointState, Stage, topics};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// Runs the joint process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Joint, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
        if cfg.upper_limb {
            return run_arm(ctx, &cfg);
        }
        let mut stage = JointStage::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        let state = ctx.subscriber::<JointState>(topics::JOINT_STATE, Qos::Latest)?;
        let reference = ctx.subscriber::<JointReference>(topics::JOINT_REFERENCE, Qos::Latest)?;
        let control = ctx.subscriber::<ControlCommand>(topics::CONTROL, Qos::Queue(8))?;
        let mut command = ctx.publisher::<JointCommand>(topics::JOINT_COMMAND)?;
        let mut status = ctx.status()?;
        let budget_ns = (1e9 / cfg.rate_hz) as u64;
        // Without a joint state for state_timeout_ms the stage steps anyway and faults to zero
        // torque (the drives disable on their own too).
        let deadline = Duration::from_secs_f64(cfg.state_timeout_ms * 1e-3);
        event_loop::run(&[state.listener()], deadline, ctx.poll(), |now, _| {
            let s = state.latest();
            let r = reference.latest();
            let mut c = None;
            control.drain(|m| {
                if m.target == 0 || m.target == Stage::Joint as u16 {
                    c = Some(*m);
                }
            });
            let out = stage.step(
                &Inputs {
                    state: s.as_ref(),
                    reference: r.as_ref(),
                    control: c.as_ref(),
                },
                now,
            );
            if let Some(cmd) = out.command {
                command.publish(cmd, clock::now());
            }
            let done = clock::now();
            let work = done.0.saturating_sub(now.0);
            status.cycle(now, work);
            if work > budget_ns {
                status.overrun();
            }
            status.tick(done, &stage);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        status.finish(clock::now(), &stage);
        Ok(())
    })
}

/// The upper-limb loop: per joint state (1 kHz), the arm PD on the newest reference.
fn run_arm(ctx: &exo_runtime::StageContext, cfg: &Config) -> Result<(), StageError> {
    use crate::arm::ArmPd;
    use exo_models::kinematics::arm7::{ArmDynamics, JOINTS};
    use exo_types::{Header, JointMode, MonoTime, StageCounters, Telemetry};

    struct Counts(StageCounters, u8);
    impl Telemetry for Counts {
        fn counters(&self) -> &StageCounters {
            &self.0
        }
        fn mode_code(&self) -> u8 {
            self.1
        }
    }
    let state = ctx.subscriber::<JointState>(topics::JOINT_STATE, Qos::Latest)?;
    let reference = ctx.subscriber::<JointReference>(topics::JOINT_REFERENCE, Qos::Latest)?;
    let mut command = ctx.publisher::<JointCommand>(topics::JOINT_COMMAND)?;
    let mut status = ctx.status()?;
    let mut pd = ArmPd::new(cfg.arm, ArmDynamics::default());
    let mut counts = Counts(StageCounters::default(), JointMode::Inactive as u8);
    let mut seq = 0u64;
    let mut last_state_seq = 0u64;
    let mut newest_ref: Option<JointReference> = None;
    let deadline = Duration::from_secs_f64(cfg.state_timeout_ms * 1e-3);
    event_loop::run(&[state.listener()], deadline, ctx.poll(), |now, _| {
        let Some(s) = state.latest() else {
            status.tick(clock::now(), &counts);
            return Flow::Continue;
        };
        let fresh = s.header.seq != last_state_seq
            && now.0.saturating_sub(s.header.origin_ns) <= (cfg.state_timeout_ms * 1e6) as u64;
        if !fresh || usize::from(s.count) != JOINTS {
            // No fresh 7-joint state: no command (the drives time out and brake).
            counts.0.stale_inputs += 1;
            counts.1 = JointMode::Fault as u8;
            status.tick(clock::now(), &counts);
            return Flow::Continue;
        }
        last_state_seq = s.header.seq;
        let q: [f64; JOINTS] = std::array::from_fn(|i| s.angle_rad[i]);
        let qd: [f64; JOINTS] = std::array::from_fn(|i| s.velocity_radps[i]);
        // `latest()` yields only what arrived since the last call: keep the newest reference.
        if let Some(n) = reference
            .latest()
            .filter(|r| usize::from(r.count) == JOINTS)
        {
            newest_ref = Some(n);
        }
        let r = newest_ref;
        let (a, v, age) = match &r {
            Some(r) => (
                std::array::from_fn(|i| r.angle_rad[i]),
                std::array::from_fn(|i| r.velocity_radps[i]),
                MonoTime(now.0).secs_since(MonoTime(r.header.publish_ns)),
            ),
            None => ([0.0; JOINTS], [0.0; JOINTS], f64::INFINITY),
        };
        let tau = pd.step(&q, &qd, Some((&a, &v, age)));
        seq += 1;
        let mut c = JointCommand::zeroed();
        c.header = Header::derived(&s.header, Stage::Joint, seq);
        c.torque_nm[..JOINTS].copy_from_slice(&tau);
        c.count = JOINTS as u8;
        if let Some(r) = &r {
            c.reference_seq = r.header.seq;
            c.reference_origin_ns = r.header.origin_ns;
            c.reference_publish_ns = r.header.publish_ns;
        }
        let mode = if pd.holding() {
            JointMode::SafeHold
        } else {
            JointMode::Track
        };
        c.mode = mode as u8;
        counts.1 = mode as u8;
        command.publish(c, clock::now());
        counts.0.outputs += 1;
        counts.0.limited = pd.limited;
        let done = clock::now();
        status.cycle(now, done.0.saturating_sub(now.0));
        status.tick(done, &counts);
        Flow::Continue
    })
    .map_err(|e| StageError::Runtime(e.to_string()))?;
    status.finish(clock::now(), &counts);
    Ok(())
}
