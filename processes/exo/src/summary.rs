//! The run summary: what `exo run` prints and writes as `summary.json`.

use exo_cartesian::ScoreSummary;
use exo_types::Reject;
use serde::Serialize;

/// One process of the chain, over the whole run (all its instances).
#[derive(Clone, Debug, Default, Serialize)]
pub struct ProcessSummary {
    /// Stage name.
    pub stage: String,
    /// Operating-system process ids, one per instance (restarts add more).
    pub pids: Vec<u32>,
    /// Output cycles over all instances.
    pub cycles: u64,
    /// Achieved rate, Hz: cycles over the time between first and last cycle, per instance.
    pub rate_hz: f64,
    /// Nominal rate, Hz.
    pub nominal_hz: f64,
    /// Whether the achieved rate is within 2 % of nominal.
    pub rate_within_2_percent: bool,
    /// Periodic loop: wake-ups later than a quarter period.
    pub late_wakeups: u64,
    /// Deadline misses: cycles whose work overran their period.
    pub deadline_misses: u64,
    /// Inputs found stale.
    pub stale_inputs: u64,
    /// Rejected inputs, by reason (only reasons that occurred).
    pub rejections: std::collections::BTreeMap<String, u64>,
    /// Limiter or solver interventions.
    pub limited: u64,
    /// Longest cycle work, µs.
    pub max_work_us: f64,
    /// Times the supervisor restarted it.
    pub restarts: u32,
    /// Real-time settings applied (names).
    pub realtime: Vec<String>,
}

/// A fault the supervisor saw.
#[derive(Clone, Debug, Serialize)]
pub struct Fault {
    /// The stage.
    pub stage: String,
    /// Its process id.
    pub pid: u32,
    /// What happened: `killed by signal N`, `exited with status N`, `frozen (no heartbeat for N ms)`.
    pub what: String,
    /// Run time at detection, s.
    pub at_s: f64,
    /// Whether the supervisor restarted the stage.
    pub restarted: bool,
    /// Whether the chain came back to tracking afterwards.
    pub recovered: bool,
}

/// A safety transition: of the joint loop (`SafeHold`, `Fault`, `Track`) or of the drives
/// (`DrivesDisabled`).
#[derive(Clone, Debug, Serialize)]
pub struct SafetyEvent {
    /// The joint mode entered, or `DrivesDisabled ...`.
    pub mode: String,
    /// Run time, s (publish time of the first command in that mode; for the drives, the
    /// joint-state sample that first shows them off).
    pub at_s: f64,
    /// Joint modes: time since the last joint reference was published, ms (its age when the
    /// watchdog acted). Drives: time since the last torque command was published, ms.
    pub after_last_reference_ms: f64,
}

/// Latency of one hop of the chain, from header stamps on the shared monotonic clock.
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
pub struct Latency {
    /// What is measured, from which stamp to which.
    pub hop: String,
    /// Samples.
    pub samples: u64,
    /// The budget, µs.
    pub budget_us: f64,
    /// Share of samples inside the budget, %.
    pub within_budget_percent: f64,
    /// Median, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// 99.99th percentile, µs.
    pub p9999_us: f64,
    /// Largest, µs.
    pub max_us: f64,
    /// Samples over the budget (deadline misses).
    pub misses: u64,
}

impl Latency {
    /// Summarises a histogram of nanoseconds against a budget in µs.
    pub fn from_histogram(hop: &str, h: &hdrhistogram::Histogram<u64>, budget_us: f64) -> Self {
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
        let n = h.len();
        let within = h.count_between(0, (budget_us * 1e3) as u64);
        Self {
            hop: hop.to_string(),
            samples: n,
            budget_us,
            within_budget_percent: if n > 0 {
                within as f64 / n as f64 * 100.0
            } else {
                0.0
            },
            p50_us: us(0.5),
            p90_us: us(0.9),
            p99_us: us(0.99),
            p999_us: us(0.999),
            p9999_us: us(0.9999),
            max_us: h.max() as f64 / 1e3,
            misses: n - within,
        }
    }
}

/// The whole summary.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// The domain of the run.
    pub domain: String,
    /// Run time from the chain being up to the stop, s.
    pub run_s: f64,
    /// Why the run stopped.
    pub stop_reason: String,
    /// The exit status `exo run` returns.
    pub exit_code: u8,
    /// Every process.
    pub processes: Vec<ProcessSummary>,
    /// Every fault.
    pub faults: Vec<Fault>,
    /// Hop latencies (sensor sample → joint reference; joint state → torque command).
    pub latency: Vec<Latency>,
    /// Joint-loop safety transitions after the start-up.
    pub safety_events: Vec<SafetyEvent>,
    /// Re-enable commands the supervisor sent.
    pub reenables: u32,
    /// Largest |motor torque| commanded, N·m.
    pub peak_torque_nm: f64,
    /// The joint loop's torque limit, N·m.
    pub torque_limit_nm: f64,
    /// The exercise outcome.
    pub exercise: ScoreSummary,
    /// The exercise's configured duration, s.
    pub exercise_duration_s: f64,
    /// Shared-memory files of the domain the supervisor had to remove after the run.
    pub shm_files_removed: Vec<String>,
    /// Shared-memory files of the domain still present at exit.
    pub shm_files_left: usize,
}

/// Names of rejection reasons with non-zero counts.
pub fn rejection_names(r: &[u64]) -> std::collections::BTreeMap<String, u64> {
    Reject::ALL
        .iter()
        .zip(r)
        .filter(|(_, n)| **n > 0)
        .map(|(k, n)| (k.name().to_string(), *n))
        .collect()
}

/// Prints the exercise outcome.
pub fn print_score(s: &ScoreSummary, duration_s: f64) {
    println!(
        "exercise: {:.1} of {:.1} s{}",
        s.exercise_time_s,
        duration_s,
        if s.completed {
            ", completed"
        } else {
            ", not completed"
        }
    );
    let patient = "n/a (patient-driven)";
    let cog_z = if s.automatic_tasks[1] {
        format!(
            "{:.1} mm (after start-up {:.1} mm, RMS {:.1} mm)",
            s.cog_z_max_error_m * 1e3,
            s.cog_z_max_error_after_settle_m * 1e3,
            s.cog_z_rms_error_m * 1e3
        )
    } else {
        patient.to_string()
    };
    let cog_x = if s.automatic_tasks[0] {
        format!("{:.1} mm", s.cog_x_max_error_m * 1e3)
    } else {
        patient.to_string()
    };
    let trunk = if s.automatic_tasks[2] {
        format!("{:.2}°", s.trunk_max_error_rad.to_degrees())
    } else {
        patient.to_string()
    };
    println!("  COG_z max error {cog_z}");
    println!("  COG_x max error {cog_x}, trunk max error {trunk}");
    println!(
        "  trunk in [{:.1}°, {:.1}°]; max inhibition {:.2}",
        s.trunk_min_rad.to_degrees(),
        s.trunk_max_rad.to_degrees(),
        s.max_inhibition
    );
    println!(
        "  ZMP x in [{:.3}, {:.3}] m: {} ({:.2} s outside the support polygon)",
        s.zmp_min_x_m,
        s.zmp_max_x_m,
        if s.zmp_inside_polygon {
            "inside"
        } else {
            "LEFT the polygon"
        },
        s.time_outside_polygon_s
    );
}

impl RunSummary {
    /// Prints the summary as tables.
    pub fn print(&self) {
        println!(
            "exo run: domain {}, {:.1} s, stopped: {}",
            self.domain, self.run_s, self.stop_reason
        );
        println!(
            "{:<12} {:>8} {:>9} {:>9} {:>8} {:>6} {:>7} {:>6} {:>7} {:>9} {:>8}",
            "process",
            "cycles",
            "rate Hz",
            "nominal",
            "rate ok",
            "late",
            "misses",
            "stale",
            "reject",
            "max µs",
            "restarts"
        );
        for p in &self.processes {
            println!(
                "{:<12} {:>8} {:>9.2} {:>9.1} {:>8} {:>6} {:>7} {:>6} {:>7} {:>9.0} {:>8}",
                p.stage,
                p.cycles,
                p.rate_hz,
                p.nominal_hz,
                if p.rate_within_2_percent { "yes" } else { "NO" },
                p.late_wakeups,
                p.deadline_misses,
                p.stale_inputs,
                p.rejections.values().sum::<u64>(),
                p.max_work_us,
                p.restarts
            );
        }
        for l in &self.latency {
            println!(
                "latency {}: p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; {:.3} % within {:.0} µs ({} samples)",
                l.hop,
                l.p50_us,
                l.p99_us,
                l.p999_us,
                l.max_us,
                l.within_budget_percent,
                l.budget_us,
                l.samples
            );
        }
        for f in &self.faults {
            println!(
                "fault: {} (pid {}) {} at {:.3} s; restarted: {}; recovered: {}",
                f.stage, f.pid, f.what, f.at_s, f.restarted, f.recovered
            );
        }
        for e in &self.safety_events {
            let (who, after) = if e.mode.starts_with("Drives") {
                ("drives", "command")
            } else {
                ("joint", "reference")
            };
            println!(
                "{who}: {} at {:.3} s, {:.1} ms after the last {after}",
                e.mode, e.at_s, e.after_last_reference_ms
            );
        }
        println!(
            "peak torque {:.1} N·m (limit {:.1}); re-enables sent: {}",
            self.peak_torque_nm, self.torque_limit_nm, self.reenables
        );
        print_score(&self.exercise, self.exercise_duration_s);
        println!(
            "shared memory: {} leftover files removed, {} left",
            self.shm_files_removed.len(),
            self.shm_files_left
        );
    }
}
