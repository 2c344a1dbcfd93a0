//! The cartesian stage on the chain (`exo_types::topology`): what it takes and publishes by
//! topic, for its process, the lock-step simulator and the benchmark's transports alike.
//!
//! - Lower limb: [`Cartesian`] applies the therapist settings that arrived (each whole or not
//!   at all, noted either way), then steps on the newest body state and patient intent and
//!   publishes the joint reference and the task state.
//! - Upper limb: [`ArmOuter`], the reaching exercise ([`ArmTask`]) on its own period, started
//!   from the first measured joint state (the arm's mirror), seven joint references per cycle; a pose refused on the way holds (the reference flagged
//!   `DEGRADED`, noted once per refusal).

use crate::Cartesian;
use crate::arm::{ArmReference, ArmStatus, ArmTask, ArmTaskConfig, Refusal};
use exo_kinematics::arm7::{Arm7, JOINTS};
use exo_types::topology::{Io, Node, Topic};
use exo_types::{
    BodyState, Header, JointReference, JointState, MonoTime, PatientIntent, Stage, StageCounters,
    Telemetry, TherapistSetting, flags,
};

impl Node for Cartesian {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        while let Some(s) = io.take_as::<TherapistSetting>(Topic::Settings) {
            match self.apply_setting(&s) {
                Ok(()) => {
                    io.note(format_args!("therapist setting {} applied", s.header.seq));
                    if !self.feasibility().feasible() {
                        io.note(format_args!("exercise: {}", self.feasibility()));
                    }
                }
                Err(e) => io.note(format_args!(
                    "therapist setting {} refused: {e}",
                    s.header.seq
                )),
            }
        }
        let body = io.take_as::<BodyState>(Topic::BodyState);
        let intent = io.take_as::<PatientIntent>(Topic::Intent);
        let out = self.step(
            &crate::Inputs {
                body: body.as_ref(),
                intent: intent.as_ref(),
            },
            now,
        );
        if let Some(r) = out.reference {
            io.send(Topic::JointReference, r);
        }
        if let Some(t) = out.task {
            io.send(Topic::TaskState, t);
        }
    }
}

/// The upper-limb outer loop as a periodic node.
#[derive(Clone, Debug)]
pub struct ArmOuter {
    task: ArmTask,
    period_ns: u64,
    start: Option<MonoTime>,
    last_t: Option<f64>,
    was_holding: bool,
    seq: u64,
    last: Option<ArmReference>,
    counters: StageCounters,
    measured: Option<([f64; JOINTS], MonoTime)>,
    far_since: Option<MonoTime>,
    replan_beyond_rad: f64,
    replan_after_s: f64,
    replans: u64,
}

impl ArmOuter {
    /// The exercise of `cfg` at `rate_hz`; a target the arm cannot take is refused here.
    pub fn new(cfg: &ArmTaskConfig, rate_hz: f64) -> Result<Self, Refusal> {
        Ok(Self {
            task: ArmTask::new(Arm7::default(), cfg)?,
            period_ns: (1e9 / rate_hz).round() as u64,
            start: None,
            last_t: None,
            was_holding: false,
            seq: 0,
            last: None,
            counters: StageCounters::default(),
            measured: None,
            far_since: None,
            replan_beyond_rad: cfg.replan_beyond_rad,
            replan_after_s: cfg.replan_after_s,
            replans: 0,
        })
    }

    /// Times the exercise restarted from the measured pose after the arm stayed away from
    /// its reference.
    pub fn replans(&self) -> u64 {
        self.replans
    }

    /// The task (its exercise's duration, the targets).
    pub fn task(&self) -> &ArmTask {
        &self.task
    }

    /// The last cycle's output (the hand target and the human-like φ beside the references).
    pub fn last(&self) -> Option<&ArmReference> {
        self.last.as_ref()
    }
}

impl Telemetry for ArmOuter {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
}

impl Node for ArmOuter {
    fn period_ns(&self) -> Option<u64> {
        Some(self.period_ns)
    }

    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        let measured = io
            .take_as::<JointState>(Topic::JointStateCopy)
            .filter(|s| {
                usize::from(s.count) == JOINTS
                    && s.angle_rad[..JOINTS].iter().all(|a| a.is_finite())
            })
            .map(|s| core::array::from_fn::<f64, JOINTS, _>(|i| s.angle_rad[i]));
        if let Some(q) = measured {
            self.measured = Some((q, now));
        }
        // The arm far from what this loop asks (the joint loop refused a jump and holds, or
        // the arm was moved): after replan_after_s, the exercise restarts from where it is.
        if let (Some((q, _)), Some(r)) = (self.measured, &self.last) {
            let far = (0..JOINTS).any(|i| {
                exo_kinematics::arm::wrap(q[i] - r.angle_rad[i]).abs() > self.replan_beyond_rad
            });
            match (far, self.far_since) {
                (false, _) => self.far_since = None,
                (true, None) => self.far_since = Some(now),
                (true, Some(t)) if now.secs_since(t) >= self.replan_after_s => {
                    io.note(format_args!(
                        "arm: the arm is away from its reference; the exercise restarts from the measured pose"
                    ));
                    self.start = None;
                    self.far_since = None;
                    self.replans += 1;
                }
                (true, Some(_)) => {}
            }
        }
        let start = match self.start {
            Some(s) => s,
            None => {
                // The exercise starts from the arm as measured: nothing is sent before the
                // first valid seven-joint state.
                let Some((q, _)) = self.measured else {
                    return;
                };
                self.task.begin_at(&q);
                self.last_t = None;
                io.note(format_args!("arm: exercise starts from the measured pose"));
                *self.start.insert(now)
            }
        };
        let t = now.secs_since(start);
        let r = self.task.step(t, self.last_t.map_or(0.0, |l| t - l));
        self.last_t = Some(t);
        let holding = matches!(r.status, ArmStatus::Holding(_));
        if let ArmStatus::Holding(why) = r.status
            && !self.was_holding
        {
            io.note(format_args!("arm: holding: {why}"));
            self.counters.stale_inputs += 1;
        }
        self.was_holding = holding;
        self.seq += 1;
        let mut m = JointReference::zeroed();
        m.header = Header::new(Stage::Cartesian, self.seq, now.0);
        if holding {
            m.header.flags |= flags::DEGRADED;
        }
        m.angle_rad[..JOINTS].copy_from_slice(&r.angle_rad);
        m.velocity_radps[..JOINTS].copy_from_slice(&r.velocity_radps);
        m.exercise_time_s = t;
        m.count = JOINTS as u8;
        self.last = Some(r);
        self.counters.outputs += 1;
        io.send(Topic::JointReference, m);
    }
}
