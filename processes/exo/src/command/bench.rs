//! `exo bench`: the multi-process chain for a given time, every hop measured
//! ([`crate::bench::HopRecorder`]), the raw iceoryx2 hop between two processes in the same run
//! (a pinger thread here, `exo bench-peer` waiting on a WaitSet like the stages), optional CPU
//! hogs on every core, CPU per process; a table, `bench.json`, `hops.png` and `cycle.png`.

use crate::bench::{HopRecorder, SENSOR_BUDGET_US, cpu_seconds, hop, new_histogram};
use crate::cli::{BenchArgs, Cli, Format, RunArgs};
use crate::command::run::{RunObserver, run_observed};
use crate::plot::{Figure, PALETTE, Panel, Series};
use crate::summary::Latency;
use anyhow::Context;
use exo_runtime::clock;
use exo_runtime::domain::Domain;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::process::exit;
use exo_runtime::topic::{PublisherPort, Qos, SubscriberPort};
use exo_types::{Header, JointReference, MonoTime, Stage};
use std::io::Read;
use std::process::{Child, ExitCode, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The raw hop's topic.
pub const PING_TOPIC: &str = "bench/ping";
/// Discarded at the start of the measurement (start-up transients), s.
const WARM_UP_S: f64 = 1.0;

struct Observer {
    exe: std::path::PathBuf,
    domain: String,
    raw_hz: f64,
    load: bool,
    hops: HopRecorder,
    warm_until_ns: u64,
    cpu_start: Vec<(Stage, u32, f64)>,
    cpu: Vec<(String, f64)>,
    wall_start: MonoTime,
    peer: Option<Child>,
    hogs: Vec<Child>,
    ping_stop: Arc<AtomicBool>,
    ping: Option<std::thread::JoinHandle<u64>>,
    raw: Option<Latency>,
    pings_sent: u64,
    error: Option<String>,
}

impl Observer {
    fn fresh(&self, publish_ns: u64) -> bool {
        self.warm_until_ns != 0 && publish_ns >= self.warm_until_ns
    }

    fn kill_helpers(&mut self) {
        for h in &mut self.hogs {
            let _ = h.kill();
            let _ = h.wait();
        }
        self.hogs.clear();
    }
}

impl Drop for Observer {
    fn drop(&mut self) {
        self.kill_helpers();
        self.ping_stop.store(true, Ordering::Relaxed);
        if let Some(mut p) = self.peer.take() {
            let _ = p.kill();
            let _ = p.wait();
        }
    }
}

fn pinger(domain: String, hz: f64, stop: Arc<AtomicBool>) -> u64 {
    let Ok(d) = Domain::new(&domain) else {
        return 0;
    };
    let Ok(node) = d.node("exo-bench-ping") else {
        return 0;
    };
    let Ok(mut publisher) = PublisherPort::<JointReference>::new(&node, PING_TOPIC) else {
        return 0;
    };
    // Let the peer subscribe first.
    let period = (1e9 / hz) as u64;
    let mut next = clock::now().plus_secs(0.3);
    let mut seq = 0;
    while !stop.load(Ordering::Relaxed) {
        clock::sleep_until(next);
        next = MonoTime(next.0 + period);
        seq += 1;
        let mut m = JointReference::zeroed();
        let now = clock::now();
        m.header = Header::new(Stage::Supervisor, seq, now.0);
        publisher.publish(m, now);
    }
    seq
}

impl RunObserver for Observer {
    fn reference(&mut self, r: &JointReference) {
        if self.fresh(r.header.origin_ns) {
            self.hops.on_reference(r);
        }
    }
    fn command(&mut self, c: &exo_types::JointCommand) {
        if self.fresh(c.header.publish_ns) {
            self.hops.on_command(c);
        }
    }
    fn state(&mut self, s: &exo_types::JointState) {
        if self.fresh(s.header.publish_ns) {
            self.hops.on_state(s);
        }
    }
    fn intent(&mut self, i: &exo_types::PatientIntent) {
        if self.fresh(i.header.publish_ns) {
            self.hops.on_intent(i);
        }
    }
    fn task(&mut self, t: &exo_types::TaskState) {
        if self.fresh(t.header.publish_ns) {
            self.hops.on_task(t);
        }
    }
    fn chain_up(&mut self, pids: &[(Stage, u32)]) {
        let now = clock::now();
        self.warm_until_ns = now.plus_secs(WARM_UP_S).0;
        let spawn = |args: &[&str], out: Stdio| {
            std::process::Command::new(&self.exe)
                .args(args)
                .stdin(Stdio::null())
                .stdout(out)
                .process_group(0)
                .spawn()
        };
        use std::os::unix::process::CommandExt;
        match spawn(&["--domain", &self.domain, "bench-peer"], Stdio::piped()) {
            Ok(c) => self.peer = Some(c),
            Err(e) => self.error = Some(format!("cannot start the raw-hop peer: {e}")),
        }
        let (domain, hz, stop) = (self.domain.clone(), self.raw_hz, self.ping_stop.clone());
        self.ping = Some(std::thread::spawn(move || pinger(domain, hz, stop)));
        if self.load {
            let n = std::thread::available_parallelism().map_or(2, |n| n.get());
            for _ in 0..n {
                match spawn(&["bench-hog"], Stdio::null()) {
                    Ok(c) => self.hogs.push(c),
                    Err(e) => self.error = Some(format!("cannot start a CPU hog: {e}")),
                }
            }
        }
        // CPU from the end of the warm-up would be exact; from here it includes 1 s of it.
        self.wall_start = now;
        self.cpu_start = pids
            .iter()
            .filter_map(|&(s, p)| cpu_seconds(p).map(|c| (s, p, c)))
            .collect();
    }
    fn stopping(&mut self, _pids: &[(Stage, u32)]) {
        let wall = clock::now().secs_since(self.wall_start);
        self.cpu = self
            .cpu_start
            .iter()
            .filter_map(|&(s, p, c0)| {
                cpu_seconds(p).map(|c1| (s.lower().to_string(), (c1 - c0) / wall * 100.0))
            })
            .collect();
        self.kill_helpers();
        self.ping_stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.ping.take() {
            self.pings_sent = h.join().unwrap_or(0);
        }
        if let Some(mut p) = self.peer.take() {
            // SAFETY: plain syscall on our own child.
            unsafe {
                libc::kill(p.id() as i32, libc::SIGTERM);
            }
            let mut out = String::new();
            if let Some(mut so) = p.stdout.take() {
                let _ = so.read_to_string(&mut out);
            }
            let _ = p.wait();
            match serde_json::from_str::<Latency>(out.trim()) {
                Ok(l) => self.raw = Some(l),
                Err(e) => {
                    self.error = Some(format!("the raw-hop peer reported nothing usable: {e}"))
                }
            }
        }
    }
}

/// `exo bench-peer`: the receiving end of the raw hop. Waits on the ping topic's event like a
/// stage, records `now − publish_ns` per message, and prints the histogram's summary (JSON) on
/// standard output when stopped.
pub fn peer(cli: &Cli) -> ExitCode {
    exo_runtime::signals::install();
    let run = || -> anyhow::Result<Latency> {
        // The same wait mode as the stages (`[runtime] wait`).
        let rt = exo_runtime::load_runtime(cli.config.as_deref())?;
        event_loop::set_mode(rt.wait);
        let domain = Domain::new(cli.domain.as_deref().unwrap_or("default"))?;
        let node = domain.node("exo-bench-peer")?;
        let sub = SubscriberPort::<JointReference>::new(&node, PING_TOPIC, Qos::Queue(64))?;
        let mut h = new_histogram();
        event_loop::run(
            &[sub.listener()],
            core::time::Duration::from_secs(1),
            core::time::Duration::from_millis(50),
            |_, _| {
                sub.drain(|m| {
                    let now = clock::now().0;
                    let _ = h.record(now.saturating_sub(m.header.publish_ns).max(1));
                });
                Flow::Continue
            },
        )?;
        Ok(Latency::from_histogram(
            "raw iceoryx2 hop (publish -> wake -> receive, the stages' wait mode)",
            &h,
            1000.0,
        ))
    };
    match run() {
        Ok(l) => {
            println!("{}", serde_json::to_string(&l).unwrap_or_default());
            ExitCode::from(exit::OK)
        }
        Err(e) => {
            eprintln!("error: bench-peer: {e:#}");
            ExitCode::from(exit::IPC)
        }
    }
}

/// `exo bench-hog`: spins until killed (the `--load` of `exo bench`).
pub fn hog() -> ExitCode {
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    loop {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        std::hint::black_box(x);
    }
}

fn machine() -> serde_json::Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    serde_json::json!({
        "cpus": std::thread::available_parallelism().map_or(0, |n| n.get()),
        "model": model,
        "kernel": kernel.trim(),
    })
}

/// Runs the subcommand.
pub fn execute(cli: &Cli, args: &BenchArgs) -> ExitCode {
    match bench(cli, args) {
        Ok(c) => ExitCode::from(c),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::IPC)
        }
    }
}

fn bench(cli: &Cli, args: &BenchArgs) -> anyhow::Result<u8> {
    if !(args.seconds.is_finite() && args.seconds > WARM_UP_S + 1.0) {
        eprintln!(
            "error: --seconds {} (must be more than {} s)",
            args.seconds,
            WARM_UP_S + 1.0
        );
        return Ok(exit::CONFIG);
    }
    if !(args.raw_hz.is_finite() && (1.0..=5000.0).contains(&args.raw_hz)) {
        eprintln!("error: --raw-hz {} (1 to 5000)", args.raw_hz);
        return Ok(exit::CONFIG);
    }
    if args.transport == crate::cli::Transport::Threads {
        return bench_threads(cli, args);
    }
    let domain = cli
        .domain
        .clone()
        .unwrap_or_else(|| format!("bench{}", std::process::id()));
    let run_cli = Cli {
        domain: Some(domain.clone()),
        config: cli.config.clone(),
        verbose: cli.verbose,
        command: crate::cli::Command::Bench(args.clone()),
    };
    let run_args = RunArgs {
        scenario: args.scenario.clone(),
        duration: Some(args.seconds + WARM_UP_S),
        report: None,
        model: None,
        format: Format::Table,
        profile: crate::cli::RunProfile::LowerLimb,
        calibration: None,
    };
    let mut obs = Observer {
        exe: std::env::current_exe().context("cannot locate the exo executable")?,
        domain: domain.clone(),
        raw_hz: args.raw_hz,
        load: args.load,
        hops: HopRecorder::new(),
        warm_until_ns: 0,
        cpu_start: Vec::new(),
        cpu: Vec::new(),
        wall_start: clock::now(),
        peer: None,
        hogs: Vec::new(),
        ping_stop: Arc::new(AtomicBool::new(false)),
        ping: None,
        raw: None,
        pings_sent: 0,
        error: None,
    };
    eprintln!(
        "exo bench: {} s{} (after {WARM_UP_S} s of warm-up), raw hop at {} Hz",
        args.seconds,
        if args.load {
            " under load (a CPU hog per core)"
        } else {
            ""
        },
        args.raw_hz
    );
    let (code, summary) = run_observed(&run_cli, &run_args, &mut obs)?;
    let Some(summary) = summary else {
        return Ok(code);
    };
    if let Some(e) = &obs.error {
        eprintln!("exo bench: {e}");
    }
    let plant_overruns = summary
        .processes
        .iter()
        .find(|p| p.stage == "plant")
        .map_or(0, |p| p.deadline_misses);
    let r = Run {
        transport: "iceoryx2",
        raw: obs.raw.clone(),
        pings: obs.pings_sent,
        cpu: std::mem::take(&mut obs.cpu),
        plant_overruns,
        processes: serde_json::to_value(&summary.processes)?,
        faults: serde_json::to_value(&summary.faults)?,
        dropped: 0,
    };
    report(cli, args, code, &obs.hops, &r)
}

/// `exo bench --transport threads`: the chain as threads ([`crate::threads`]), the raw hop
/// between two threads over a crossbeam channel in the same run.
fn bench_threads(cli: &Cli, args: &BenchArgs) -> anyhow::Result<u8> {
    let cfg = match &args.scenario {
        Some(name) => crate::scenario::load(name),
        None => crate::config::ExoConfig::load(cli.config.as_deref()),
    };
    let cfg = match cfg {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e:#}");
            return Ok(exit::CONFIG);
        }
    };
    exo_runtime::signals::install();
    eprintln!(
        "exo bench: threads over crossbeam, {} s (after {WARM_UP_S} s of warm-up){}",
        args.seconds,
        if args.load { " under load" } else { "" }
    );
    let mut hogs = Vec::new();
    if args.load {
        let exe = std::env::current_exe().context("cannot locate the exo executable")?;
        for _ in 0..std::thread::available_parallelism().map_or(2, |n| n.get()) {
            hogs.push(std::process::Command::new(&exe).arg("bench-hog").spawn()?);
        }
    }
    let total = WARM_UP_S + args.seconds;
    let raw_hz = args.raw_hz;
    let raw = std::thread::spawn(move || crate::threads::raw_hop(raw_hz, total));
    let (chain, monitor) = crate::threads::start(&cfg)?;
    let start = clock::now();
    let warm = start.plus_secs(WARM_UP_S).0;
    let cpu0 = cpu_seconds(std::process::id()).unwrap_or(0.0);
    let mut rec = HopRecorder::new();
    let until = start.plus_secs(total);
    while clock::now() < until && !exo_runtime::signals::requested() {
        let Ok(seen) = monitor.recv_timeout(core::time::Duration::from_millis(50)) else {
            continue;
        };
        use crate::threads::Seen;
        match seen {
            Seen::Reference(r) if r.header.origin_ns >= warm => rec.on_reference(&r),
            Seen::Command(c) if c.header.publish_ns >= warm => rec.on_command(&c),
            Seen::State(s) if s.header.publish_ns >= warm => rec.on_state(&s),
            Seen::Intent(i) if i.header.publish_ns >= warm => rec.on_intent(&i),
            Seen::Task(t) if t.header.publish_ns >= warm => rec.on_task(&t),
            _ => {}
        }
    }
    let wall = clock::now().secs_since(start);
    let cpu = cpu_seconds(std::process::id()).map_or(0.0, |c| (c - cpu0) / wall * 100.0);
    let dropped = chain.dropped.load(std::sync::atomic::Ordering::Relaxed);
    drop(chain);
    for mut h in hogs {
        let _ = h.kill();
        let _ = h.wait();
    }
    let raw_h = raw.join().unwrap_or_else(|_| new_histogram());
    let r = Run {
        transport: "threads",
        pings: raw_h.len(),
        raw: Some(Latency::from_histogram(
            "raw crossbeam hop (send -> parked receiver wakes)",
            &raw_h,
            1000.0,
        )),
        cpu: vec![("exo (all six stages)".to_string(), cpu)],
        plant_overruns: 0,
        processes: serde_json::Value::Null,
        faults: serde_json::Value::Null,
        dropped,
    };
    report(cli, args, exit::OK, &rec, &r)
}

/// What one measured run gives besides its hops.
struct Run {
    transport: &'static str,
    raw: Option<Latency>,
    pings: u64,
    cpu: Vec<(String, f64)>,
    plant_overruns: u64,
    processes: serde_json::Value,
    faults: serde_json::Value,
    dropped: u64,
}

/// The table, bench.json and the histograms.
fn report(cli: &Cli, args: &BenchArgs, code: u8, rec: &HopRecorder, r: &Run) -> anyhow::Result<u8> {
    let raw = r.raw.clone();
    let hops = rec.latencies();
    let overhead: Vec<serde_json::Value> = hop::PROCESS_HOPS
        .iter()
        .map(|&k| {
            let l = &hops[k];
            let ratio = |a: f64, b: Option<f64>| b.filter(|b| *b > 0.0).map(|b| a / b);
            serde_json::json!({
                "hop": l.hop,
                "p50_ratio": ratio(l.p50_us, raw.as_ref().map(|r| r.p50_us)),
                "p99_ratio": ratio(l.p99_us, raw.as_ref().map(|r| r.p99_us)),
            })
        })
        .collect();
    // The joint stage is woken by each joint state, so its own deadline is the 1 ms from the
    // state to its command; the plant's periodic loop counts its own overruns.
    let state_to_command = &hops[hop::STATE_TO_COMMAND];
    let joint_cycles = state_to_command.samples;
    let joint_misses = state_to_command.misses;
    let json = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "machine": machine(),
        "seconds": args.seconds,
        "warm_up_s": WARM_UP_S,
        "load": args.load,
        "wait": crate::config::ExoConfig::load(cli.config.as_deref())
            .map(|c| format!("{:?}", c.runtime.wait).to_lowercase())
            .unwrap_or_default(),
        "exit_code": code,
        "hops": hops,
        "transport": r.transport,
        "raw_hop": raw,
        "raw_pings_sent": r.pings,
        "overhead_vs_raw": overhead,
        "joint": {
            "cycles": joint_cycles,
            "deadline_misses": joint_misses,
            "plant_overruns": r.plant_overruns,
            "deadline_miss_percent": if joint_cycles > 0 { joint_misses as f64 / joint_cycles as f64 * 100.0 } else { 0.0 },
            "period_error": hops[hop::JOINT_JITTER],
        },
        "cpu_percent": r.cpu.iter().map(|(s, c)| serde_json::json!({"stage": s, "cpu_percent": c})).collect::<Vec<_>>(),
        "unmatched_messages": rec.unmatched,
        "processes": r.processes,
        "faults": r.faults,
        "dropped_messages": r.dropped,
    });
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    std::fs::write(
        args.out.join("bench.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    // Two figures, each on its own latency axis: the sub-millisecond process hops, and the
    // hops that wait for the 1 kHz cycle.
    write_histograms(
        &args.out.join("hops.png"),
        rec,
        &[
            hop::PLANT_TO_ACQ,
            hop::ACQ_TO_FUSION,
            hop::FUSION_TO_CART,
            hop::SENSOR_TO_REFERENCE,
            hop::STATE_TO_COMMAND,
        ],
    )?;
    write_histograms(
        &args.out.join("cycle.png"),
        rec,
        &[
            hop::REFERENCE_TO_COMMAND,
            hop::COMMAND_TO_DRIVES,
            hop::END_TO_END,
        ],
    )?;
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&json)?),
        Format::Table => {
            println!(
                "{:<50} {:>7} {:>8} {:>8} {:>8} {:>9} {:>10} {:>9} {:>9} {:>7}",
                "hop (µs)",
                "samples",
                "p50",
                "p90",
                "p99",
                "p99.9",
                "p99.99",
                "max",
                "budget",
                "inside"
            );
            for l in hops.iter().chain(raw.iter()) {
                println!(
                    "{:<50} {:>7} {:>8.1} {:>8.1} {:>8.1} {:>9.1} {:>10.1} {:>9.1} {:>9.0} {:>6.2}%",
                    l.hop,
                    l.samples,
                    l.p50_us,
                    l.p90_us,
                    l.p99_us,
                    l.p999_us,
                    l.p9999_us,
                    l.max_us,
                    l.budget_us,
                    l.within_budget_percent
                );
            }
            for o in &overhead {
                println!(
                    "overhead {}: p50 {:.2}×, p99 {:.2}× the raw hop",
                    o["hop"].as_str().unwrap_or(""),
                    o["p50_ratio"].as_f64().unwrap_or(f64::NAN),
                    o["p99_ratio"].as_f64().unwrap_or(f64::NAN)
                );
            }
            println!(
                "joint loop: {joint_cycles} cycles, {joint_misses} over the 1 ms budget ({:.3} %), plant overruns {}; CPU: {}",
                if joint_cycles > 0 {
                    joint_misses as f64 / joint_cycles as f64 * 100.0
                } else {
                    0.0
                },
                r.plant_overruns,
                r.cpu
                    .iter()
                    .map(|(s, c)| format!("{s} {c:.1} %"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            let s2r = &hops[hop::SENSOR_TO_REFERENCE];
            println!(
                "sensor -> reference against the {:.2} ms budget: {:.3} % inside, p99 {:.0} µs, p99.9 {:.0} µs",
                SENSOR_BUDGET_US / 1e3,
                s2r.within_budget_percent,
                s2r.p99_us,
                s2r.p999_us
            );
            println!(
                "wrote {}/{{bench.json, hops.png, cycle.png}}",
                args.out.display()
            );
        }
    }
    Ok(code)
}

fn write_histograms(
    path: &std::path::Path,
    hops: &HopRecorder,
    shown: &[usize],
) -> anyhow::Result<()> {
    let panels = shown
        .iter()
        .map(|&k| {
            let h = hops.histogram(k);
            // Linear bins up to the 99.9th percentile (×1.2), 60 of them; the tail is in the table.
            let top = (h.value_at_quantile(0.999) as f64 * 1.2).max(2.0);
            let bins = 60usize;
            let w = top / bins as f64;
            let mut pts = Vec::with_capacity(2 * bins);
            for b in 0..bins {
                let lo = (b as f64 * w) as u64;
                let hi = (((b + 1) as f64) * w) as u64;
                let n = if hi > lo {
                    h.count_between(lo, hi - 1)
                } else {
                    0
                };
                let share = if h.is_empty() {
                    0.0
                } else {
                    n as f64 / h.len() as f64 * 100.0
                };
                pts.push((lo as f64 / 1e3, share));
                pts.push((hi as f64 / 1e3, share));
            }
            Panel {
                title: format!(
                    "{} [% OF SAMPLES]",
                    crate::bench::HOPS[k].0.to_uppercase().replace("->", "TO")
                ),
                series: vec![Series {
                    label: format!("{} SAMPLES", h.len()),
                    points: pts,
                    color: PALETTE[k % PALETTE.len()],
                    dashed: false,
                }],
                guides: vec![],
            }
        })
        .collect();
    let fig = Figure {
        panels,
        x_label: "LATENCY [US]".into(),
    };
    fig.save(path)?;
    Ok(())
}
