//! What the supervisor watches of the lower-limb chain: the exercise (its score and one signal
//! row per outer cycle), the joint loop's safety transitions and the drives', the two hop
//! latencies, and the re-enable the joint stage needs to leave its safe hold once the chain is
//! whole again.

use crate::summary::{Latency, LowerLimbSummary, SafetyEvent, new_histogram};
use crate::{Monitor, RunObserver};
use exo_cartesian::ExerciseScore;
use exo_chain::config::ExoConfig;
use exo_chain::report::{SignalRow, write_csv, write_plots};
use exo_runtime::topic::{PublisherPort, Qos, SubscriberPort, TopicError};
use exo_types::topology::{ChainSpec, Delivery, Topic};
use exo_types::{
    BodyState, Command, ControlCommand, Header, JointCommand, JointMode, JointReference,
    JointState, Message, MonoTime, PatientIntent, Stage, TaskState,
};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use std::collections::VecDeque;
use std::path::Path;

/// A subscriber of the supervisor's table inputs.
pub(crate) fn tap<T: Message>(
    node: &Node<ipc::Service>,
    spec: &ChainSpec,
    topic: Topic,
) -> Result<SubscriberPort<T>, TopicError> {
    let depth = spec
        .supervisor_inputs
        .iter()
        .find(|i| i.topic == topic)
        .map_or(64, |i| i.delivery.depth());
    debug_assert_eq!(T::KIND, topic.kind());
    SubscriberPort::new(
        node,
        topic.name(),
        match depth {
            1 => Qos::Latest,
            n => Qos::Queue(n),
        },
    )
}

/// The lower-limb monitor.
pub(crate) struct LowerLimb {
    tasks: SubscriberPort<TaskState>,
    bodies: SubscriberPort<BodyState>,
    references: SubscriberPort<JointReference>,
    commands: SubscriberPort<JointCommand>,
    drive_states: SubscriberPort<JointState>,
    intents: SubscriberPort<PatientIntent>,
    control: PublisherPort<ControlCommand>,
    score: ExerciseScore,
    rows: Vec<SignalRow>,
    recent_bodies: VecDeque<BodyState>,
    last_reference: Option<JointReference>,
    reference_times: VecDeque<u64>,
    last_command: Option<JointCommand>,
    mode: JointMode,
    drive_enabled: bool,
    safety: Vec<SafetyEvent>,
    peak_torque: f64,
    peak_applied: f64,
    torque_while_off: u64,
    sensor_to_reference: hdrhistogram::Histogram<u64>,
    state_to_command: hdrhistogram::Histogram<u64>,
    reenables: u32,
    last_reenable: MonoTime,
    t0: MonoTime,
    support_x_m: [f64; 2],
    sensor_budget_us: f64,
    joint_budget_us: f64,
    torque_limit_nm: f64,
    exercise_duration_s: f64,
}

impl LowerLimb {
    pub(crate) fn new(
        node: &Node<ipc::Service>,
        spec: &ChainSpec,
        cfg: &ExoConfig,
    ) -> Result<Self, TopicError> {
        debug_assert!(
            spec.supervisor_inputs
                .iter()
                .all(|i| matches!(i.delivery, Delivery::Queue(_)))
        );
        Ok(Self {
            tasks: tap(node, spec, Topic::TaskState)?,
            bodies: tap(node, spec, Topic::BodyState)?,
            references: tap(node, spec, Topic::JointReference)?,
            // The 1 kHz pair's messages, from their copies off the 1 kHz loop.
            commands: tap(node, spec, Topic::JointCommandCopy)?,
            // The drive side's view (safety layer 2): when did the drives stop?
            drive_states: tap(node, spec, Topic::JointStateCopy)?,
            intents: tap(node, spec, Topic::Intent)?,
            control: PublisherPort::new(node, Topic::Control.name())?,
            score: cfg.exercise_score(),
            rows: Vec::new(),
            recent_bodies: VecDeque::with_capacity(256),
            last_reference: None,
            reference_times: VecDeque::with_capacity(64),
            last_command: None,
            mode: JointMode::Inactive,
            drive_enabled: false,
            safety: Vec::new(),
            peak_torque: 0.0,
            peak_applied: 0.0,
            torque_while_off: 0,
            sensor_to_reference: new_histogram(),
            state_to_command: new_histogram(),
            reenables: 0,
            last_reenable: MonoTime(0),
            t0: MonoTime(0),
            support_x_m: cfg.cartesian.support_x_m,
            sensor_budget_us: 1e6 / cfg.plant.sensor_rate_hz,
            joint_budget_us: 1e6 / cfg.joint.rate_hz,
            torque_limit_nm: cfg.joint.torque_limit_nm,
            exercise_duration_s: cfg.cartesian.exercise.duration_s,
        })
    }
}

impl Monitor for LowerLimb {
    fn chain_up(&mut self, t0: MonoTime) {
        self.t0 = t0;
    }

    fn drain(&mut self, _now: MonoTime, _counting: bool, obs: &mut dyn RunObserver) {
        self.bodies.drain(|b| {
            if self.recent_bodies.len() == self.recent_bodies.capacity() {
                self.recent_bodies.pop_front();
            }
            self.recent_bodies.push_back(*b);
        });
        self.references.drain(|r| {
            obs.reference(r);
            self.last_reference = Some(*r);
            let _ = self.sensor_to_reference.record(
                r.header
                    .publish_ns
                    .saturating_sub(r.header.origin_ns)
                    .max(1),
            );
            if self.reference_times.len() == self.reference_times.capacity() {
                self.reference_times.pop_front();
            }
            self.reference_times.push_back(r.header.publish_ns);
        });
        let t0 = self.t0;
        self.commands.drain(|c| {
            obs.command(c);
            if c.header.origin_ns > 0 {
                let _ = self.state_to_command.record(
                    c.header
                        .publish_ns
                        .saturating_sub(c.header.origin_ns)
                        .max(1),
                );
            }
            for t in &c.torque_nm[..usize::from(c.count).min(3)] {
                self.peak_torque = self.peak_torque.max(t.abs());
            }
            if let Ok(m) = JointMode::try_from(c.mode) {
                let mode = self.mode;
                let after_start =
                    mode != JointMode::Inactive && mode != JointMode::Hold || m != JointMode::Track;
                if m != mode
                    && matches!(m, JointMode::SafeHold | JointMode::Fault | JointMode::Track)
                    && after_start
                {
                    let at = c.header.publish_ns;
                    let last_ref = self
                        .reference_times
                        .iter()
                        .rev()
                        .find(|t| **t <= at)
                        .copied()
                        .unwrap_or(0);
                    self.safety.push(SafetyEvent {
                        mode: m.name().to_string(),
                        at_s: MonoTime(at).secs_since(t0),
                        after_last_reference_ms: MonoTime(at).secs_since(MonoTime(last_ref)) * 1e3,
                    });
                }
                self.mode = m;
            }
            self.last_command = Some(*c);
        });
        self.drive_states.drain(|s| {
            obs.state(s);
            let enabled = s.drive_flags & exo_types::drive::ENABLED != 0;
            let applied = s.torque_nm[..usize::from(s.count).min(3)]
                .iter()
                .fold(0.0f64, |m, t| m.max(t.abs()));
            if enabled {
                self.peak_applied = self.peak_applied.max(applied);
            } else if applied > 0.0 {
                self.torque_while_off += 1;
            }
            if self.drive_enabled && !enabled {
                let at = s.header.origin_ns;
                let why = exo_types::drive::why_off(s.drive_flags).unwrap_or("off");
                self.safety.push(SafetyEvent {
                    mode: format!("DrivesDisabled ({why})"),
                    at_s: MonoTime(at).secs_since(t0),
                    // Since the drives took their newest command (the state says when): the
                    // command's age when they acted, never negative.
                    after_last_reference_ms: at.saturating_sub(s.command_rx_ns) as f64 * 1e-6,
                });
            }
            self.drive_enabled = enabled;
        });
        self.intents.drain(|i| obs.intent(i));
        self.tasks.drain(|t| {
            obs.task(t);
            self.score.add(t);
            let (angle, velocity) = self
                .recent_bodies
                .iter()
                .rev()
                .find(|b| b.header.origin_ns == t.header.origin_ns)
                .map(|b| {
                    (
                        [b.angle_rad[0], b.angle_rad[1], b.angle_rad[2]],
                        [
                            b.velocity_radps[0],
                            b.velocity_radps[1],
                            b.velocity_radps[2],
                        ],
                    )
                })
                .unwrap_or_default();
            self.rows.push(SignalRow::new(
                t,
                self.last_reference.as_ref(),
                self.last_command.as_ref(),
                angle,
                velocity,
            ));
        });
    }

    fn after(&mut self, now: MonoTime, sup: &crate::launch::Supervisor) -> bool {
        // Re-arm the joint loop once the whole chain is alive again.
        if self.mode == JointMode::SafeHold
            && sup.all_fresh(now, 0.3)
            && now.secs_since(sup.last_restart) > 0.2
            && now.secs_since(self.last_reenable) > 0.5
        {
            let mut c = ControlCommand::zeroed();
            self.reenables += 1;
            c.header = Header::new(Stage::Supervisor, u64::from(self.reenables), now.0);
            c.command = Command::Reenable as u16;
            c.target = Stage::Joint as u16;
            self.control.publish(c, now);
            self.last_reenable = now;
        }
        self.mode == JointMode::Track
    }

    fn finish(
        self: Box<Self>,
        cfg: &ExoConfig,
        report: Option<&Path>,
    ) -> std::io::Result<crate::summary::LimbSummary> {
        let s = LowerLimbSummary {
            latency: vec![
                Latency::from_histogram(
                    "sensor sample -> joint reference",
                    &self.sensor_to_reference,
                    self.sensor_budget_us,
                ),
                Latency::from_histogram(
                    "joint state -> torque command",
                    &self.state_to_command,
                    self.joint_budget_us,
                ),
            ],
            safety_events: self.safety,
            reenables: self.reenables,
            peak_torque_nm: self.peak_torque,
            peak_applied_torque_nm: self.peak_applied,
            torque_while_drives_off_states: self.torque_while_off,
            torque_limit_nm: self.torque_limit_nm,
            exercise: self.score.summary(),
            exercise_duration_s: self.exercise_duration_s,
        };
        if let Some(dir) = report {
            let f = std::fs::File::create(dir.join("signals.csv"))?;
            write_csv(std::io::BufWriter::new(f), &self.rows)?;
            write_plots(dir, &self.rows, self.support_x_m)?;
        }
        let _ = cfg;
        Ok(crate::summary::LimbSummary::Lower(s))
    }
}
