//! The synergy workflows around the stage library: the training protocol of digest 003 §9 run
//! in the lock-step simulator, evaluation of a model in simulation, and EMG recordings from CSV
//! (the column layout of `shared/data/emg-lower-limb`).
//!
//! **Protocol** (§9: "each joint is controlled autonomously by the patient, one at a time …
//! the remaining tasks stay under automatic posture control"): for each joint, a mixed-control
//! exercise in which the patient drives that joint (`R_p`, the motion imposed as the
//! admittance output, as the thesis's simulations do, while the simulated patient produces the
//! EMG of that intention from its synergies) and the automatic loop holds the other tasks,
//! as in appendices B1 (knees; COG_x and trunk automatic), B2 (hips; COG_x and COG_z) and B3
//! (ankles; COG_z and trunk). Each joint goes out and back, at several amplitudes and speeds
//! with both the arctan and the smooth primitive. The labels are the *measured* velocities of
//! all three joints, so the network learns the patient's joint together with the automatic
//! loop's coordinated compensation.

use anyhow::{Context, bail};
use exo_cartesian::{PatientMotion, Transition, TransitionShape};
use exo_chain::config::ExoConfig;
use exo_chain::sim::Chain;
use exo_synergy::train::{Setup, TrainingData};
use exo_types::LOWER_LIMB_JOINTS;
use std::path::Path;

/// The simulated patient's muscles, in EMG channel order (plant `EMG_MUSCLES`).
pub const MUSCLES: [&str; 6] = [
    "tibialis_anterior",
    "soleus",
    "biceps_femoris",
    "rectus_femoris",
    "external_oblique",
    "longissimus",
];

/// One exercise of the protocol.
#[derive(Clone, Debug)]
pub struct Task {
    /// A name for progress and plots.
    pub name: String,
    /// The joint the patient drives.
    pub joint: usize,
    /// The configuration to simulate.
    pub config: ExoConfig,
    /// Simulated seconds.
    pub duration_s: f64,
}

/// The joint motion of one task: out to `amplitude` over `go_s` from 1 s, back after a 1.5 s
/// pause.
fn excursion(amplitude: f64, go_s: f64, shape: TransitionShape) -> Transition {
    let t0 = 1.0;
    Transition {
        shape,
        back_start_s: Some(t0 + go_s + 1.5),
        back_end_s: Some(t0 + 2.0 * go_s + 1.5),
        ..Transition::arctan(0.0, amplitude, t0, t0 + go_s)
    }
}

/// The protocol's exercises on top of `base` (its plant, sensors and EMG chain), `repetitions`
/// rounds with different amplitudes, speeds, primitives and noise seeds.
pub fn protocol(base: &ExoConfig, repetitions: usize, seed: u64) -> anyhow::Result<Vec<Task>> {
    // (joint, scenario the automatic part follows, amplitude range in rad: the B1/B2/B3 ones)
    let joints: [(usize, &str, f64); 3] = [
        (1, "b1", -90f64.to_radians()),
        (2, "b2", 60f64.to_radians()),
        (0, "b3", 8f64.to_radians()),
    ];
    let mut tasks = Vec::new();
    for rep in 0..repetitions {
        for (joint, scenario, full) in joints {
            let mut cfg = exo_chain::scenario::load(scenario)?;
            cfg.runtime = base.runtime.clone();
            cfg.plant = base.plant.clone();
            cfg.acquisition = base.acquisition.clone();
            cfg.fusion = base.fusion.clone();
            cfg.synergy = base.synergy.clone();
            cfg.synergy.model.clear();
            // Velocity mode (eq. 2.1) without gravity feed-forward lets a flexed knee sag under
            // the body's weight at up to 0.5 rad/s while the EMG is at rest: labels no EMG can
            // explain. The protocol's joint loop compensates gravity.
            cfg.joint.gravity_feedforward = true;
            // The patient's velocity is bounded by the joint loop's limit, not the
            // admittance's default 1 rad/s (what a model's evaluation compares).
            cfg.synergy.velocity_limit_radps = cfg.cartesian.velocity_limit_radps;
            cfg.plant.noise.seed = seed.wrapping_add(101 * rep as u64 + joint as u64);
            // The posture held automatically: standing, upright, knee task at the start pose.
            let ex = &mut cfg.cartesian.exercise;
            ex.cog_x = Transition::constant(0.0);
            ex.cog_z = Transition::constant(0.907);
            ex.trunk = Transition::constant(0.0);
            ex.knee = Transition::constant(0.0);
            let (scale, go_s, shape) = match rep % 4 {
                0 => (1.0, 8.0, TransitionShape::Arctan),
                1 => (0.6, 3.0, TransitionShape::Smooth),
                2 => (0.8, 5.0, TransitionShape::Arctan),
                _ => (0.4, 2.0, TransitionShape::Smooth),
            };
            let motion = excursion(full * scale, go_s, shape);
            let duration = 1.0 + 2.0 * go_s + 1.5 + 1.5;
            ex.duration_s = duration;
            let mut pm = PatientMotion::default();
            match joint {
                0 => pm.ankle = Some(motion),
                1 => pm.knee = Some(motion),
                _ => pm.hip = Some(motion),
            }
            // The patient intends the motion (EMG) and the cartesian stage imposes it.
            cfg.cartesian.patient_motion = pm;
            cfg.plant.patient.motion = pm;
            cfg.validate()
                .with_context(|| format!("protocol task {scenario} round {rep}"))?;
            tasks.push(Task {
                name: format!(
                    "{} round {} ({:.0}° in {go_s} s)",
                    ["ankle", "knee", "hip"][joint],
                    rep + 1,
                    (full * scale).to_degrees()
                ),
                joint,
                config: cfg,
                duration_s: duration,
            });
        }
    }
    Ok(tasks)
}

/// One simulated recording: per EMG frame the envelopes (fraction of the configured MVC, the
/// six channels) and the encoder velocities of the newest joint state, rad/s; plus the frame
/// time (s) and the velocity the synergy stage published.
#[derive(Clone, Debug)]
pub struct Recording {
    /// Frame time, s since the start.
    pub t_s: Vec<f64>,
    /// Envelopes, fraction of MVC.
    pub envelopes: Vec<Vec<f64>>,
    /// Measured joint velocities, rad/s.
    pub velocities: Vec<[f64; LOWER_LIMB_JOINTS]>,
    /// The synergy stage's patient velocity, rad/s.
    pub intent_radps: Vec<[f64; LOWER_LIMB_JOINTS]>,
    /// The intent source code per frame.
    pub source: Vec<u8>,
    /// Joint angles (the plant's truth), rad.
    pub angle_rad: Vec<[f64; LOWER_LIMB_JOINTS]>,
    /// The joint loop's mode at the end.
    pub final_mode: exo_types::JointMode,
}

impl Recording {
    /// Trunk pitch per frame (the sum of the joint angles), rad.
    pub fn trunk_rad(&self) -> impl Iterator<Item = f64> + '_ {
        self.angle_rad.iter().map(|q| q.iter().sum())
    }
}

/// Simulates `cfg` for `duration_s` and records every EMG frame.
pub fn record(cfg: &ExoConfig, duration_s: f64) -> anyhow::Result<Recording> {
    let mut chain = Chain::new(cfg)?;
    let t0 = chain.now();
    let ticks = (duration_s * cfg.plant.rate_hz).round() as u64;
    let mut last_velocity = [0.0; LOWER_LIMB_JOINTS];
    let mut rec = Recording {
        t_s: Vec::new(),
        envelopes: Vec::new(),
        velocities: Vec::new(),
        intent_radps: Vec::new(),
        source: Vec::new(),
        angle_rad: Vec::new(),
        final_mode: exo_types::JointMode::Inactive,
    };
    let channels = usize::from(cfg.synergy.channels);
    for _ in 0..ticks {
        let out = chain.tick();
        if let Some(js) = out.joint_state {
            last_velocity.copy_from_slice(&js.velocity_radps[..LOWER_LIMB_JOINTS]);
        }
        if let Some(i) = out.intent {
            rec.t_s
                .push(exo_types::MonoTime(i.header.origin_ns).secs_since(t0));
            rec.envelopes.push(i.envelope[..channels].to_vec());
            rec.velocities.push(last_velocity);
            let mut v = [0.0; LOWER_LIMB_JOINTS];
            v.copy_from_slice(&i.velocity_radps[..LOWER_LIMB_JOINTS]);
            rec.intent_radps.push(v);
            rec.source.push(i.source);
            let q = chain.plant.truth().angle;
            rec.angle_rad.push([q[0], q[1], q[2]]);
        }
    }
    rec.final_mode = chain.joint.mode();
    Ok(rec)
}

/// Runs the whole protocol and gathers the training set; `progress(task index, task count)`.
pub fn record_protocol(
    tasks: &[Task],
    progress: &mut dyn FnMut(usize, usize, &str),
) -> anyhow::Result<TrainingData> {
    let mut data = TrainingData::default();
    for (i, task) in tasks.iter().enumerate() {
        progress(i, tasks.len(), &task.name);
        let r = record(&task.config, task.duration_s)?;
        data.frame_rate_hz = task.config.plant.sensor_rate_hz;
        data.starts.push(data.envelopes.len());
        data.envelopes.extend(r.envelopes);
        data.velocities.extend(r.velocities);
    }
    progress(tasks.len(), tasks.len(), "done");
    Ok(data)
}

/// The same exercise with the motion the simulated patient intends imposed as the admittance
/// output (the thesis's simulations) instead of decoded from EMG; no model.
pub fn imposed(cfg: &ExoConfig) -> ExoConfig {
    let mut c = cfg.clone();
    c.cartesian.patient_motion = c.plant.patient.motion;
    c.synergy.model.clear();
    c
}

/// The EMG set-up of a configuration, for training.
pub fn setup(cfg: &exo_synergy::Config) -> Setup {
    let m = usize::from(cfg.channels);
    Setup {
        sample_rate_hz: cfg.sample_rate_hz,
        chain: cfg.chain.clone(),
        channel_names: (0..m)
            .map(|c| MUSCLES.get(c).map_or(format!("ch{c}"), |s| s.to_string()))
            .collect(),
        channel_map: (0..m as u8).collect(),
        mvc_envelope_v: cfg.mvc_envelope_v[..m.min(6)].to_vec(),
    }
}

/// An EMG recording read from CSV.
#[derive(Clone, Debug)]
pub struct EmgCsv {
    /// Sample rate, Hz (from the time column).
    pub sample_rate_hz: f64,
    /// Channel names (the `emg_*` columns).
    pub names: Vec<String>,
    /// Samples per channel, V.
    pub channels: Vec<Vec<f64>>,
}

/// Reads a CSV with a `t_s` column and `emg_*_mV` (or `emg_*_V`) columns; other columns are
/// ignored. `.gz` files are decompressed. Every row must parse; time must increase evenly.
pub fn read_emg_csv(path: &Path) -> anyhow::Result<EmgCsv> {
    let file =
        std::fs::File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let reader: Box<dyn std::io::Read> = if path.extension().is_some_and(|e| e == "gz") {
        Box::new(flate2::read::GzDecoder::new(file))
    } else {
        Box::new(file)
    };
    let mut csv = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(reader);
    let headers = csv
        .headers()
        .with_context(|| format!("{}: no header row", path.display()))?
        .clone();
    let t_col = headers.iter().position(|h| h == "t_s").with_context(|| {
        format!(
            "{}: no t_s column (columns: {})",
            path.display(),
            headers.iter().collect::<Vec<_>>().join(",")
        )
    })?;
    let mut cols = Vec::new();
    for (i, h) in headers.iter().enumerate() {
        if let Some(rest) = h.strip_prefix("emg_") {
            let (name, scale) = if let Some(n) = rest.strip_suffix("_mV") {
                (n, 1e-3)
            } else if let Some(n) = rest.strip_suffix("_V") {
                (n, 1.0)
            } else {
                bail!(
                    "{}: column {h:?}: EMG columns must end in _mV or _V",
                    path.display()
                );
            };
            cols.push((i, name.to_string(), scale));
        }
    }
    if cols.is_empty() {
        bail!("{}: no emg_*_mV columns", path.display());
    }
    let mut t = Vec::new();
    let mut channels = vec![Vec::new(); cols.len()];
    for (row, rec) in csv.records().enumerate() {
        let line = row + 2;
        let rec = rec.with_context(|| format!("{}: line {line}", path.display()))?;
        let parse = |i: usize, what: &str| -> anyhow::Result<f64> {
            let s = rec.get(i).unwrap_or("");
            let v: f64 = s.parse().with_context(|| {
                format!(
                    "{}: line {line}: {what} = {s:?} is not a number",
                    path.display()
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{}: line {line}: {what} = {s:?} is not finite",
                    path.display()
                );
            }
            Ok(v)
        };
        t.push(parse(t_col, "t_s")?);
        for (k, (i, name, scale)) in cols.iter().enumerate() {
            channels[k].push(parse(*i, name)? * scale);
        }
    }
    if t.len() < 100 {
        bail!("{}: {} rows; need at least 100", path.display(), t.len());
    }
    let dt = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    if !(dt > 0.0) {
        bail!("{}: t_s does not increase", path.display());
    }
    if let Some(i) = t
        .windows(2)
        .position(|w| ((w[1] - w[0]) - dt).abs() > 0.1 * dt)
    {
        bail!(
            "{}: uneven sampling at line {}: step {} s against {dt} s on average",
            path.display(),
            i + 3,
            t[i + 1] - t[i]
        );
    }
    Ok(EmgCsv {
        sample_rate_hz: 1.0 / dt,
        names: cols.into_iter().map(|c| c.1).collect(),
        channels,
    })
}
