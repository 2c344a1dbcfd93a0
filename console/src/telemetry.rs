//! What the page plots and shows, from the chain's messages: the newest of every topic kept,
//! sampled at the console's own rate into series (what a screen needs: the 1 kHz joint state
//! is one point per sample, never every message), and sent as one JSON frame per period.
//! Pure: the server feeds it messages and its clock.

use exo_types::topology::Msg;
use exo_types::{
    BodyState, IntentSource, JointCommand, JointMode, JointReference, JointState, MonoTime,
    PatientIntent, ProcessStatus, Stage, StsPhase, TaskState, drive, flags,
};
use serde_json::{Value, json};

/// One stage's health as the page shows it.
#[derive(Clone, Debug, Default)]
struct Health {
    status: Option<ProcessStatus>,
    seen_ns: u64,
    /// Cycles and time of the status one rate window ago.
    window: Option<(u64, u64)>,
    rate_hz: f64,
    pids: Vec<u32>,
}

/// The newest of each topic, the series sampled from them, the stages' health.
#[derive(Debug)]
pub struct Telemetry {
    start: MonoTime,
    task: Option<TaskState>,
    joint_state: Option<JointState>,
    reference: Option<JointReference>,
    command: Option<JointCommand>,
    intent: Option<PatientIntent>,
    body: Option<BodyState>,
    health: Vec<(Stage, Health)>,
    series: Series,
    messages: u64,
}

/// Points sampled since the last frame, one per [`Telemetry::sample`]; `None` where the
/// topic has not been seen (sent as JSON null: the plot leaves a gap).
#[derive(Debug, Default)]
struct Series {
    t: Vec<f64>,
    scalar: Vec<[Option<f64>; SCALARS]>,
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    q_ref: Vec<Vec<f64>>,
    qd_ref: Vec<Vec<f64>>,
    envelope: Vec<Vec<f64>>,
    activation: Vec<Vec<f64>>,
}

/// The scalar series of a frame, by their JSON names.
pub const SCALAR_NAMES: [&str; SCALARS] = [
    "cog_x_m",
    "cog_x_ref_m",
    "cog_z_m",
    "cog_z_ref_m",
    "zmp_x_m",
    "zmp_x_ref_m",
    "trunk_rad",
    "trunk_ref_rad",
];
const SCALARS: usize = 8;

/// How long a stage's rate is averaged over, s.
const RATE_WINDOW_S: f64 = 1.0;

impl Telemetry {
    /// An empty one whose time axis starts at `start`.
    pub fn new(start: MonoTime) -> Self {
        Self {
            start,
            task: None,
            joint_state: None,
            reference: None,
            command: None,
            intent: None,
            body: None,
            health: Vec::new(),
            series: Series::default(),
            messages: 0,
        }
    }

    /// Takes one message (the newest replaces what it supersedes); `now` is when it was read.
    pub fn take(&mut self, msg: Msg, now: MonoTime) {
        self.messages += 1;
        match msg {
            Msg::TaskState(m) => self.task = Some(m),
            Msg::JointState(m) => self.joint_state = Some(m),
            Msg::JointReference(m) => self.reference = Some(m),
            Msg::JointCommand(m) => self.command = Some(m),
            Msg::PatientIntent(m) => self.intent = Some(m),
            Msg::BodyState(m) => self.body = Some(m),
            Msg::ProcessStatus(s) => self.status(s, now),
            _ => {}
        }
    }

    fn status(&mut self, s: ProcessStatus, now: MonoTime) {
        let Ok(stage) = Stage::try_from(s.header.source) else {
            return;
        };
        let i = match self.health.iter().position(|(st, _)| *st == stage) {
            Some(i) => i,
            None => {
                self.health.push((stage, Health::default()));
                self.health.len() - 1
            }
        };
        let h = &mut self.health[i].1;
        if h.pids.last() != Some(&s.pid) {
            h.pids.push(s.pid);
            h.window = None;
        }
        match h.window {
            None => h.window = Some((s.cycles, now.0)),
            Some((c0, t0)) => {
                let dt = MonoTime(now.0).secs_since(MonoTime(t0));
                if dt >= RATE_WINDOW_S {
                    h.rate_hz = s.cycles.saturating_sub(c0) as f64 / dt;
                    h.window = Some((s.cycles, now.0));
                }
            }
        }
        h.status = Some(s);
        h.seen_ns = now.0;
    }

    /// Appends one point to every series from the newest values, at `now`.
    pub fn sample(&mut self, now: MonoTime) {
        let s = &mut self.series;
        s.t.push(now.secs_since(self.start));
        let task = self.task.as_ref();
        let f = |v: Option<f64>| v.filter(|x| x.is_finite());
        s.scalar.push([
            f(task.map(|t| t.cog_est_m[0])),
            f(task.map(|t| t.cog_ref_m[0])),
            f(task.map(|t| t.cog_est_m[1])),
            f(task.map(|t| t.cog_ref_m[1])),
            f(task.map(|t| t.zmp_est_x_m)),
            f(task.map(|t| t.zmp_ref_x_m)),
            f(task.map(|t| t.trunk_est_rad)),
            f(task.map(|t| t.trunk_ref_rad)),
        ]);
        let js = self.joint_state.as_ref();
        let n = js.map_or(0, |j| usize::from(j.count).min(j.angle_rad.len()));
        s.q.push(js.map_or(vec![], |j| j.angle_rad[..n].to_vec()));
        s.qd.push(js.map_or(vec![], |j| j.velocity_radps[..n].to_vec()));
        let r = self.reference.as_ref();
        let nr = r.map_or(0, |r| usize::from(r.count).min(r.angle_rad.len()));
        s.q_ref
            .push(r.map_or(vec![], |r| r.angle_rad[..nr].to_vec()));
        s.qd_ref
            .push(r.map_or(vec![], |r| r.velocity_radps[..nr].to_vec()));
        let i = self.intent.as_ref();
        s.envelope.push(i.map_or(vec![], |i| {
            i.envelope[..usize::from(i.channels).min(i.envelope.len())].to_vec()
        }));
        s.activation.push(i.map_or(vec![], |i| {
            i.activation[..usize::from(i.synergies).min(i.activation.len())].to_vec()
        }));
    }

    /// The newest values as one point of the session's report, at `now`.
    pub fn point(&self, now: MonoTime) -> crate::report::Point {
        let t = self.task.as_ref();
        let pair = |f: fn(&TaskState) -> [f64; 2]| t.map_or([f64::NAN; 2], f);
        crate::report::Point {
            t_s: now.secs_since(self.start),
            cog_x: pair(|t| [t.cog_est_m[0], t.cog_ref_m[0]]),
            cog_z: pair(|t| [t.cog_est_m[1], t.cog_ref_m[1]]),
            zmp_x: pair(|t| [t.zmp_est_x_m, t.zmp_ref_x_m]),
            trunk: pair(|t| [t.trunk_est_rad, t.trunk_ref_rad]),
            mode: self.command.map_or(255, |c| c.mode),
            stopped: self.command.is_some_and(|c| c.header.has(flags::STOPPED)),
        }
    }

    /// Fusion's newest sit-to-stand phase, if it reported one.
    pub fn phase(&self) -> Option<StsPhase> {
        self.body.and_then(|b| StsPhase::try_from(b.phase).ok())
    }

    /// Messages taken so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// The frame of everything sampled since the last one (the series then start afresh),
    /// with the newest state and every stage's health at `now`. `console` is the server's
    /// own counters, passed through.
    pub fn frame(&mut self, now: MonoTime, console: Value) -> Value {
        let s = std::mem::take(&mut self.series);
        let mut series = serde_json::Map::new();
        series.insert("t_s".into(), json!(s.t));
        for (k, name) in SCALAR_NAMES.iter().enumerate() {
            let col: Vec<Option<f64>> = s.scalar.iter().map(|p| p[k]).collect();
            series.insert((*name).into(), json!(col));
        }
        series.insert("q_rad".into(), json!(s.q));
        series.insert("qd_radps".into(), json!(s.qd));
        series.insert("q_ref_rad".into(), json!(s.q_ref));
        series.insert("qd_ref_radps".into(), json!(s.qd_ref));
        series.insert("envelope".into(), json!(s.envelope));
        series.insert("activation".into(), json!(s.activation));
        json!({
            "kind": "frame",
            "t_s": now.secs_since(self.start),
            "series": series,
            "state": self.state(now),
            "health": self.health_json(now),
            "console": console,
        })
    }

    fn state(&self, now: MonoTime) -> Value {
        let age = |ns: u64| {
            if ns == 0 {
                Value::Null
            } else {
                json!(now.secs_since(MonoTime(ns)).max(0.0))
            }
        };
        let task = self.task.map(|t| {
            json!({
                "exercise_time_s": t.exercise_time_s,
                "beta": t.beta,
                "patient_mask": t.patient_mask,
                "automatic_mask": t.automatic_mask,
                "settings_seq": t.settings_seq,
                "settings_refused_seq": t.settings_refused_seq,
                "settings_refusal": exo_types::setting::Refusal::try_from(t.settings_refusal)
                    .map_or("unknown", |r| r.name()),
                "age_s": age(t.header.publish_ns),
            })
        });
        let joint = self.command.map(|c| {
            json!({
                "mode": JointMode::try_from(c.mode).map_or("unknown", |m| m.name()),
                "stopped": c.header.has(flags::STOPPED),
                "age_s": age(c.header.publish_ns),
            })
        });
        let drives = self.joint_state.map(|s| {
            json!({
                "enabled": s.drive_flags & drive::ENABLED != 0,
                "off_why": drive::why_off(s.drive_flags),
            })
        });
        let intent = self.intent.map(|i| {
            json!({
                "source": IntentSource::try_from(i.source).map_or("unknown", |s| s.name()),
                "age_s": age(i.header.publish_ns),
            })
        });
        json!({ "task": task, "joint": joint, "drives": drives, "intent": intent })
    }

    fn health_json(&self, now: MonoTime) -> Value {
        let rows: Vec<Value> = self
            .health
            .iter()
            .filter_map(|(stage, h)| {
                let s = h.status.as_ref()?;
                Some(json!({
                    "stage": stage.lower(),
                    "pid": s.pid,
                    "rate_hz": h.rate_hz,
                    "late_wakeups": s.late_wakeups,
                    "overruns": s.overruns,
                    "stale_inputs": s.stale_inputs,
                    "rejections": s.rejections.iter().sum::<u64>(),
                    "restarts": h.pids.len().saturating_sub(1),
                    "exited": s.exiting != 0,
                    "mode": if *stage == Stage::Joint {
                        JointMode::try_from(s.mode).map_or("unknown", |m| m.name())
                    } else {
                        ""
                    },
                    "seen_s_ago": now.secs_since(MonoTime(h.seen_ns)).max(0.0),
                }))
            })
            .collect();
        json!(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_types::Header;

    fn at(ms: u64) -> MonoTime {
        MonoTime(ms * 1_000_000)
    }

    #[test]
    fn a_frame_holds_one_point_per_sample_from_the_newest_messages() {
        let mut t = Telemetry::new(at(1000));
        // Before anything arrived: gaps, not zeros.
        t.sample(at(1020));
        let mut task = TaskState::zeroed();
        task.header = Header::new(Stage::Cartesian, 1, at(1030).0);
        task.header.publish_ns = at(1030).0;
        task.cog_est_m = [0.01, 0.9];
        task.cog_ref_m = [0.0, 0.907];
        task.zmp_est_x_m = f64::NAN;
        task.beta = 0.25;
        t.take(Msg::TaskState(task), at(1031));
        // A thousand joint states between two samples: one point, the newest.
        for k in 0..1000u64 {
            let mut s = JointState::zeroed();
            s.count = 3;
            s.angle_rad[1] = -(k as f64) * 1e-3;
            s.drive_flags = drive::ENABLED;
            t.take(Msg::JointState(s), at(1031));
        }
        let mut c = JointCommand::zeroed();
        c.mode = JointMode::SafeHold as u8;
        c.header.flags = flags::STOPPED;
        c.header.publish_ns = at(1035).0;
        t.take(Msg::JointCommand(c), at(1035));
        t.sample(at(1040));
        let f = t.frame(at(1050), json!({"clients": 1}));
        let s = &f["series"];
        assert_eq!(s["t_s"], json!([0.02, 0.04]));
        assert_eq!(s["cog_x_m"], json!([null, 0.01]));
        assert_eq!(s["cog_z_ref_m"], json!([null, 0.907]));
        // A non-finite estimate is a gap, never a NaN in the JSON.
        assert_eq!(s["zmp_x_m"], json!([null, null]));
        assert_eq!(s["q_rad"][0], json!([]));
        assert_eq!(s["q_rad"][1], json!([0.0, -0.999, 0.0]));
        assert_eq!(f["state"]["task"]["beta"], json!(0.25));
        assert_eq!(f["state"]["joint"]["mode"], json!("SafeHold"));
        assert_eq!(f["state"]["joint"]["stopped"], json!(true));
        assert_eq!(f["state"]["drives"]["enabled"], json!(true));
        assert_eq!(f["console"]["clients"], json!(1));
        assert_eq!(t.messages(), 1002);
        // The next frame starts afresh.
        let g = t.frame(at(1060), Value::Null);
        assert_eq!(g["series"]["t_s"], json!([]));
        assert!(serde_json::to_string(&f).unwrap().len() < 4000);
    }

    #[test]
    fn a_stages_rate_comes_from_its_cycles_and_a_new_pid_is_a_restart() {
        let mut t = Telemetry::new(at(0));
        let status = |cycles: u64, pid: u32| {
            let mut s = ProcessStatus::zeroed();
            s.header = Header::new(Stage::Fusion, cycles, 0);
            s.cycles = cycles;
            s.pid = pid;
            Msg::ProcessStatus(s)
        };
        // 120 cycles a second, heartbeats every 100 ms.
        for k in 0..=20u64 {
            t.take(status(12 * k, 7), at(100 * k));
        }
        let f = t.frame(at(2000), Value::Null);
        let h = &f["health"][0];
        assert_eq!(h["stage"], json!("fusion"));
        assert!((h["rate_hz"].as_f64().unwrap() - 120.0).abs() < 1e-9, "{h}");
        assert_eq!(h["restarts"], json!(0));
        t.take(status(3, 8), at(2100));
        let f = t.frame(at(2100), Value::Null);
        assert_eq!(f["health"][0]["restarts"], json!(1));
        assert_eq!(f["health"][0]["pid"], json!(8));
        // A status from no stage is ignored.
        let mut bad = ProcessStatus::zeroed();
        bad.header.source = 999;
        t.take(Msg::ProcessStatus(bad), at(2200));
        assert_eq!(
            t.frame(at(2200), Value::Null)["health"]
                .as_array()
                .unwrap()
                .len(),
            1
        );
    }
}
