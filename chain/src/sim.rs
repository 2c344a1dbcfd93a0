//! Lock-step simulation: every stage's `step`, in chain order, on a virtual 1 kHz clock, in
//! one process. The same stage code the processes run; deterministic for a given config and
//! seed, and far faster than real time. Most tests drive the chain through this.

use crate::bus::Bus;
use crate::config::ExoConfig;
use crate::report::SignalRow;
use exo_cartesian::{Cartesian, ScoreSummary};
use exo_types::topology::{self, Node, Profile, Topic};
use exo_types::{
    BodyState, ImuSample, JointCommand, JointMode, JointReference, JointState, Message, MonoTime,
    PatientIntent, Stage, StageCounters, TaskState, Telemetry,
};

/// Whether `node` steps at `now`: a triggered node every tick (it sees what arrived), a
/// periodic one when its period has come round (`next_due` 0: the first tick).
pub fn due(node: &dyn Node, next_due: &mut u64, now: MonoTime) -> bool {
    match node.period_ns() {
        None => true,
        Some(p) => {
            if *next_due == 0 {
                *next_due = now.0;
            }
            if now.0 < *next_due {
                return false;
            }
            *next_due += p.max(1);
            true
        }
    }
}

/// Per-stage counters at the end of a simulation.
#[derive(Clone, Debug)]
pub struct StageReport {
    /// The stage.
    pub stage: Stage,
    /// Its counters.
    pub counters: StageCounters,
}

/// What a lock-step simulation produced.
#[derive(Clone, Debug)]
pub struct SimResult {
    /// The exercise outcome.
    pub score: ScoreSummary,
    /// One row per outer-loop cycle.
    pub rows: Vec<SignalRow>,
    /// Per-stage counters.
    pub stages: Vec<StageReport>,
    /// Largest |motor torque| commanded, N·m.
    pub peak_torque_nm: f64,
    /// Joint-loop mode at the end.
    pub final_mode: JointMode,
    /// Ticks simulated.
    pub ticks: u64,
    /// Whether the exercise's reference ZMP stays inside the support polygon.
    pub feasibility: exo_cartesian::Feasibility,
    /// The lumbar IMU as the chain saw it, with the plant's truth, one row per sample.
    pub imu: Vec<ImuRow>,
}

/// One IMU sample of a simulation: what acquisition delivered, the plant's true trunk motion
/// and the phase fusion published.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuRow {
    /// Sample time, s of simulated time (0 at the start).
    pub t_s: f64,
    /// Specific force, m/s², sensor frame (x forward, y left, z along the trunk).
    pub accel_mps2: [f64; 3],
    /// Angular rate, rad/s, sensor frame (with the simulated bias and noise).
    pub gyro_radps: [f64; 3],
    /// True trunk pitch (sum of the joint angles), rad; the sensor's rotation about its y axis.
    pub true_pitch_rad: f64,
    /// True trunk pitch rate, rad/s.
    pub true_pitch_rate_radps: f64,
    /// Sit-to-stand phase code fusion published for this sample ([`exo_types::StsPhase`]).
    pub sts_phase: u8,
}

impl ImuRow {
    /// CSV header, in the columns `exo imu fuse` and `exo imu sts` read (`quat_*`: the true
    /// orientation, sensor → ENU, with the plant's earth x pointing north).
    pub const HEADER: &'static str = "t_s,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,quat_w,quat_x,quat_y,quat_z,true_pitch_rad,true_pitch_rate_radps,sts_phase";

    /// The true orientation, sensor → ENU: a pitch about the sensor's y axis in the plant's
    /// north–west–up frame, then NWU → ENU.
    pub fn truth(&self) -> nalgebra::UnitQuaternion<f64> {
        use nalgebra::{UnitQuaternion, Vector3};
        exo_orientation::attitude::nwu_to_enu(&UnitQuaternion::from_axis_angle(
            &Vector3::y_axis(),
            self.true_pitch_rad,
        ))
    }
}

/// Writes the IMU rows as CSV.
pub fn write_imu_csv(mut w: impl std::io::Write, rows: &[ImuRow]) -> std::io::Result<()> {
    writeln!(w, "{}", ImuRow::HEADER)?;
    for r in rows {
        let q = r.truth();
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.t_s,
            r.accel_mps2[0],
            r.accel_mps2[1],
            r.accel_mps2[2],
            r.gyro_radps[0],
            r.gyro_radps[1],
            r.gyro_radps[2],
            q.w,
            q.i,
            q.j,
            q.k,
            r.true_pitch_rad,
            r.true_pitch_rate_radps,
            r.sts_phase
        )?;
    }
    Ok(())
}

/// The lower-limb chain of stages, stepped together through its table's mailboxes
/// ([`Bus`]), in the table's order, on a virtual clock of one plant period per tick.
pub struct Chain {
    /// Simulated plant.
    pub plant: exo_plant::Plant,
    /// Acquisition.
    pub acquisition: exo_acquisition::Acquisition,
    /// Fusion.
    pub fusion: exo_fusion::Fusion,
    /// Synergy.
    pub synergy: exo_synergy::Synergy,
    /// Outer loop.
    pub cartesian: Cartesian,
    /// Inner loop.
    pub joint: exo_joint::JointStage,
    bus: Bus,
    next_due: [u64; 6],
    tick: u64,
    period_ns: u64,
}

/// What one tick produced that a caller may want to see.
#[derive(Clone, Copy, Debug, Default)]
pub struct TickOutput {
    /// The task state, on outer-loop ticks.
    pub task: Option<exo_types::TaskState>,
    /// The joint reference, on outer-loop ticks.
    pub reference: Option<exo_types::JointReference>,
    /// The torque command of this tick.
    pub command: Option<JointCommand>,
    /// The body state, on sensor ticks.
    pub body: Option<exo_types::BodyState>,
    /// The IMU sample acquisition validated, on sensor ticks.
    pub imu: Option<exo_types::ImuSample>,
    /// The patient intent, on EMG frames.
    pub intent: Option<exo_types::PatientIntent>,
    /// The plant's joint state (encoders) of this tick.
    pub joint_state: Option<exo_types::JointState>,
}

impl Chain {
    /// Builds every stage from the configuration.
    pub fn new(cfg: &ExoConfig) -> Result<Self, exo_types::ConfigError> {
        let mut cfg = cfg.clone();
        cfg.bind_body()?;
        let cfg = &cfg;
        Ok(Self {
            plant: exo_plant::Plant::new(&cfg.plant)?,
            acquisition: exo_acquisition::Acquisition::new(&cfg.acquisition)?,
            fusion: exo_fusion::Fusion::new(&cfg.fusion)?,
            synergy: exo_synergy::Synergy::from_config(&cfg.synergy)?,
            cartesian: Cartesian::new(&cfg.cartesian)?,
            joint: exo_joint::JointStage::new(&cfg.joint)?,
            bus: Bus::new(topology::chain(Profile::LowerLimb)),
            next_due: [0; 6],
            tick: 0,
            period_ns: (1e9 / cfg.plant.rate_hz).round() as u64,
        })
    }

    /// Virtual time of the next tick.
    pub fn now(&self) -> MonoTime {
        // Start at 1 s so that no stamp is ever 0 ("never set").
        MonoTime(1_000_000_000 + self.tick * self.period_ns)
    }

    /// The mailboxes (what the last tick published, the wiring checks).
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// The mailboxes, to inject what comes from outside the chain (settings, commands).
    pub fn bus_mut(&mut self) -> &mut Bus {
        &mut self.bus
    }

    /// One plant period through the whole chain, in the table's order.
    pub fn tick(&mut self) -> TickOutput {
        self.tick_stalled(None)
    }

    /// One plant period in which `stalled` (when given) does not run, as a frozen process
    /// would not: its inputs wait in their mailboxes, its outputs stop (for fault tests).
    pub fn tick_stalled(&mut self, stalled: Option<Stage>) -> TickOutput {
        let now = self.now();
        self.tick += 1;
        self.bus.begin_tick();
        for (i, s) in self.bus.spec().stages.iter().enumerate() {
            let node: &mut dyn Node = match s.stage {
                Stage::Plant => &mut self.plant,
                Stage::Acquisition => &mut self.acquisition,
                Stage::Fusion => &mut self.fusion,
                Stage::Synergy => &mut self.synergy,
                Stage::Cartesian => &mut self.cartesian,
                Stage::Joint => &mut self.joint,
                Stage::Supervisor | Stage::Drives | Stage::Therapist => continue,
            };
            if stalled == Some(s.stage) {
                continue;
            }
            if !due(node, &mut self.next_due[i], now) {
                continue;
            }
            self.bus.step(s.stage, node, now);
        }
        let b = &self.bus;
        TickOutput {
            task: b.published(Topic::TaskState).and_then(TaskState::from_msg),
            reference: b
                .published(Topic::JointReference)
                .and_then(JointReference::from_msg),
            command: b
                .published(Topic::JointCommand)
                .and_then(JointCommand::from_msg),
            body: b.published(Topic::BodyState).and_then(BodyState::from_msg),
            imu: b.published(Topic::Imu).and_then(ImuSample::from_msg),
            intent: b.published(Topic::Intent).and_then(PatientIntent::from_msg),
            joint_state: b
                .published(Topic::JointState)
                .and_then(JointState::from_msg),
        }
    }

    /// Per-stage counters.
    pub fn stage_reports(&self) -> Vec<StageReport> {
        vec![
            StageReport {
                stage: Stage::Plant,
                counters: *self.plant.counters(),
            },
            StageReport {
                stage: Stage::Acquisition,
                counters: *self.acquisition.counters(),
            },
            StageReport {
                stage: Stage::Fusion,
                counters: *self.fusion.counters(),
            },
            StageReport {
                stage: Stage::Synergy,
                counters: *self.synergy.counters(),
            },
            StageReport {
                stage: Stage::Cartesian,
                counters: *self.cartesian.counters(),
            },
            StageReport {
                stage: Stage::Joint,
                counters: *self.joint.counters(),
            },
        ]
    }
}

/// Runs the configured exercise for `duration_s` of simulated time (the exercise's own
/// duration when `None`).
pub fn simulate(
    cfg: &ExoConfig,
    duration_s: Option<f64>,
) -> Result<SimResult, exo_types::ConfigError> {
    let mut chain = Chain::new(cfg)?;
    let duration = duration_s.unwrap_or(cfg.cartesian.exercise.duration_s);
    let ticks = (duration * cfg.plant.rate_hz).round() as u64;
    let mut score = cfg.exercise_score();
    let mut rows = Vec::with_capacity((duration * 130.0) as usize);
    let mut imu = Vec::with_capacity((duration * 130.0) as usize);
    let t0 = chain.now();
    let mut peak: f64 = 0.0;
    let mut last_ref = None;
    for _ in 0..ticks {
        let out = chain.tick();
        if let Some(c) = out.command {
            for t in &c.torque_nm[..3] {
                peak = peak.max(t.abs());
            }
        }
        if out.reference.is_some() {
            last_ref = out.reference;
        }
        if let Some(m) = out.imu {
            let truth = chain.plant.truth();
            imu.push(ImuRow {
                t_s: MonoTime(m.header.origin_ns).secs_since(t0),
                accel_mps2: m.accel_mps2,
                gyro_radps: m.gyro_radps,
                true_pitch_rad: truth.angle.sum(),
                true_pitch_rate_radps: truth.velocity.sum(),
                sts_phase: out.body.map_or(0, |b| b.phase),
            });
        }
        if let Some(task) = out.task {
            score.add(&task);
            let truth = chain.plant.truth();
            rows.push(SignalRow::new(
                &task,
                last_ref.as_ref(),
                out.command.as_ref(),
                truth.angle.into(),
                truth.velocity.into(),
            ));
        }
    }
    Ok(SimResult {
        score: score.summary(),
        rows,
        stages: chain.stage_reports(),
        peak_torque_nm: peak,
        final_mode: chain.joint.mode(),
        ticks,
        feasibility: *chain.cartesian.feasibility(),
        imu,
    })
}
