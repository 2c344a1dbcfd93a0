//! The latency harness behind `exo bench`: every hop of the chain from the header stamps that
//! travel with the messages (one CLOCK_MONOTONIC for all processes), matched across topics.
//!
//! Hops of the sensor chain come from a joint reference's trace (plant → acquisition → fusion
//! → cartesian publish stamps, and the IMU sample instant as origin). The joint command names
//! the reference it tracked (`reference_seq`), so the first command that uses a reference
//! closes the "reference → joint" hop; the joint state names the newest command the drives took
//! and when (`command_seq`, `command_rx_ns`), which closes the "command → drives" hop and the
//! end-to-end latency from the sensor sample to the torque applied. The EMG chain comes from a
//! patient intent's trace and the task state's `intent_seq`.
//!
//! [`HopRecorder`] is pure bookkeeping (no clock, no IPC): the supervisor feeds it what it
//! drains, and tests feed it synthetic messages with known stamps.

use exo_supervisor::summary::{Latency, new_histogram};
use exo_types::{JointCommand, JointReference, JointState, PatientIntent, Stage, TaskState};
use hdrhistogram::Histogram;
use std::collections::VecDeque;

/// Sensor period budget, µs (120 Hz).
pub const SENSOR_BUDGET_US: f64 = 1e6 / 120.0;
/// Joint cycle budget, µs (1 kHz).
pub const JOINT_BUDGET_US: f64 = 1000.0;

/// The hops, in report order: (name, budget µs).
pub const HOPS: [(&str, f64); 13] = [
    ("IMU sample -> plant publish", SENSOR_BUDGET_US),
    ("plant -> acquisition (ImuSample)", SENSOR_BUDGET_US),
    ("acquisition -> fusion (BodyState)", SENSOR_BUDGET_US),
    ("fusion -> cartesian (JointReference)", SENSOR_BUDGET_US),
    ("IMU sample -> joint reference", SENSOR_BUDGET_US),
    (
        "joint reference -> first joint command using it",
        JOINT_BUDGET_US,
    ),
    ("joint state -> torque command", JOINT_BUDGET_US),
    (
        "torque command -> drive side takes it (next cycle)",
        JOINT_BUDGET_US,
    ),
    (
        "IMU sample -> torque applied (end to end)",
        SENSOR_BUDGET_US + JOINT_BUDGET_US,
    ),
    (
        "EMG batch publish -> acquisition (EmgFrame)",
        SENSOR_BUDGET_US,
    ),
    ("acquisition -> synergy (PatientIntent)", SENSOR_BUDGET_US),
    (
        "patient intent -> first cartesian cycle using it",
        SENSOR_BUDGET_US,
    ),
    ("joint loop period error |T - 1 ms|", JOINT_BUDGET_US),
];

/// Index of each hop in [`HOPS`].
pub mod hop {
    /// IMU sample instant → plant publish.
    pub const IMU_TO_PLANT: usize = 0;
    /// Plant → acquisition.
    pub const PLANT_TO_ACQ: usize = 1;
    /// Acquisition → fusion.
    pub const ACQ_TO_FUSION: usize = 2;
    /// Fusion → cartesian.
    pub const FUSION_TO_CART: usize = 3;
    /// IMU sample → joint reference (the 8.33 ms budget).
    pub const SENSOR_TO_REFERENCE: usize = 4;
    /// Reference → first command using it.
    pub const REFERENCE_TO_COMMAND: usize = 5;
    /// Joint state → command (the 1 ms budget).
    pub const STATE_TO_COMMAND: usize = 6;
    /// Command → drives.
    pub const COMMAND_TO_DRIVES: usize = 7;
    /// End to end.
    pub const END_TO_END: usize = 8;
    /// EMG: plant → acquisition.
    pub const EMG_TO_ACQ: usize = 9;
    /// EMG: acquisition → synergy.
    pub const ACQ_TO_SYNERGY: usize = 10;
    /// Intent → cartesian.
    pub const INTENT_TO_CART: usize = 11;
    /// Joint-loop period jitter.
    pub const JOINT_JITTER: usize = 12;
    /// The publish-to-publish hops between two processes (compared with the raw hop).
    pub const PROCESS_HOPS: [usize; 5] = [
        PLANT_TO_ACQ,
        ACQ_TO_FUSION,
        FUSION_TO_CART,
        EMG_TO_ACQ,
        ACQ_TO_SYNERGY,
    ];
}

/// The terms of a process-to-process hop X → Y, in report order: the hop is wake + drain +
/// step exactly (each from the stamps of the same message); "send" is part of "wake".
pub const PARTS: [&str; 4] = [
    "wake: X's publish stamp -> Y woken (X's send and notify, the kernel's wake-up, Y scheduled)",
    "  of which X's send + notify (X's previous message of the topic)",
    "drain: Y woken -> Y's last input taken",
    "step: Y's last input taken -> Y's publish stamp",
];

/// The hops [`HopRecorder::breakdown`] splits, with the stages at their ends and whether the
/// hop is in the reference's trace (else the intent's): the process hops, then the sample
/// instant to the plant's publish (`from` `None`: the sensors' hand-over to the plant's output
/// relay thread, "wake" being the sample instant to the relay thread woken).
pub const BROKEN_DOWN: [(usize, Option<Stage>, Stage, bool); 6] = [
    (
        hop::PLANT_TO_ACQ,
        Some(Stage::Plant),
        Stage::Acquisition,
        true,
    ),
    (
        hop::ACQ_TO_FUSION,
        Some(Stage::Acquisition),
        Stage::Fusion,
        true,
    ),
    (
        hop::FUSION_TO_CART,
        Some(Stage::Fusion),
        Stage::Cartesian,
        true,
    ),
    (
        hop::EMG_TO_ACQ,
        Some(Stage::Plant),
        Stage::Acquisition,
        false,
    ),
    (
        hop::ACQ_TO_SYNERGY,
        Some(Stage::Acquisition),
        Stage::Synergy,
        false,
    ),
    (hop::IMU_TO_PLANT, None, Stage::Plant, true),
];

/// The breakdown of hop `from` → `to` in a message's trace: (wake, send, drain, step) ns,
/// when `to`'s entry follows `from`'s and is stamped; `from` `None`: from the sample instant
/// (`origin_ns`) to the trace's first entry.
fn parts_of(h: &exo_types::Header, from: Option<Stage>, to: Stage) -> Option<[u64; 4]> {
    let i = h.trace().position(|(s, _)| s == to as u8)?;
    let (prev_ns, send) = match from {
        Some(from) => {
            let (prev_stage, prev_ns) = h.trace().nth(i.checked_sub(1)?)?;
            if prev_stage != from as u8 {
                return None;
            }
            (prev_ns, h.cycle_at(i - 1).map_or(0, |c| u64::from(c.3)))
        }
        None if i == 0 => (h.origin_ns, 0),
        None => return None,
    };
    let (publish, woken, drained, _) = h.cycle_at(i)?;
    let woken_at = publish.checked_sub(u64::from(woken))?;
    let drained_at = publish.checked_sub(u64::from(drained))?;
    if publish < prev_ns {
        return None;
    }
    // A stage already awake when the message came (woken by another input of the cycle):
    // no wake-up for this one, its drain counts from the publish.
    let awake_from = woken_at.max(prev_ns);
    Some([
        awake_from - prev_ns,
        send,
        drained_at.saturating_sub(awake_from),
        publish - drained_at.max(awake_from),
    ])
}

/// Matches messages across topics and records every hop, in ns.
pub struct HopRecorder {
    hist: Vec<Histogram<u64>>,
    /// Recent references: (seq, publish ns).
    references: VecDeque<(u64, u64)>,
    last_reference_used: u64,
    /// Recent commands: (seq, publish ns, reference origin ns if it was the reference's first
    /// use, else 0).
    commands: VecDeque<(u64, u64, u64)>,
    last_command_taken: u64,
    /// Recent intents: (seq, publish ns).
    intents: VecDeque<(u64, u64)>,
    last_intent_used: u64,
    last_command: Option<(u64, u64)>,
    /// Per hop of [`BROKEN_DOWN`], its terms (as [`PARTS`]), ns.
    parts: Vec<[Histogram<u64>; 4]>,
    /// Messages whose partner was not found (too old, or lost): counted, not silently dropped.
    pub unmatched: u64,
}

impl Default for HopRecorder {
    fn default() -> Self {
        Self::new()
    }
}

const KEEP: usize = 512;

fn push<T>(q: &mut VecDeque<T>, x: T) {
    if q.len() == KEEP {
        q.pop_front();
    }
    q.push_back(x);
}

impl HopRecorder {
    /// An empty recorder.
    pub fn new() -> Self {
        Self {
            hist: HOPS.iter().map(|_| new_histogram()).collect(),
            references: VecDeque::with_capacity(KEEP),
            last_reference_used: 0,
            commands: VecDeque::with_capacity(KEEP),
            last_command_taken: 0,
            intents: VecDeque::with_capacity(KEEP),
            last_intent_used: 0,
            last_command: None,
            parts: BROKEN_DOWN
                .iter()
                .map(|_| core::array::from_fn(|_| new_histogram()))
                .collect(),
            unmatched: 0,
        }
    }

    fn rec_parts(&mut self, h: &exo_types::Header, reference: bool) {
        for (k, &(_, from, to, in_reference)) in BROKEN_DOWN.iter().enumerate() {
            if in_reference != reference {
                continue;
            }
            if let Some(p) = parts_of(h, from, to) {
                for (i, (hist, v)) in self.parts[k].iter_mut().zip(p).enumerate() {
                    // A send not stamped (the first message, a relay) is 0: not a sample.
                    if i != 1 || v > 0 {
                        let _ = hist.record(v.max(1));
                    }
                }
            }
        }
    }

    /// The terms of hop `k` (index into [`BROKEN_DOWN`], terms as [`PARTS`]).
    pub fn parts(&self, k: usize) -> Option<&[Histogram<u64>; 4]> {
        self.parts.get(k)
    }

    /// Every hop of [`BROKEN_DOWN`] as its terms' percentiles: (hop name, one per [`PARTS`]).
    pub fn breakdown(&self) -> Vec<(&'static str, Vec<Latency>)> {
        BROKEN_DOWN
            .iter()
            .zip(&self.parts)
            .map(|(&(k, ..), parts)| {
                let (name, budget) = HOPS[k];
                (
                    name,
                    PARTS
                        .iter()
                        .zip(parts)
                        .map(|(p, h)| Latency::from_histogram(p, h, budget))
                        .collect(),
                )
            })
            .collect()
    }

    fn rec(&mut self, hop: usize, from_ns: u64, to_ns: u64) {
        if from_ns == 0 || to_ns < from_ns {
            self.unmatched += 1;
            return;
        }
        let _ = self.hist[hop].record((to_ns - from_ns).max(1));
    }

    /// A joint reference: the sensor chain's hops from its trace.
    pub fn on_reference(&mut self, r: &JointReference) {
        let h = &r.header;
        let (p, a, f, c) = (
            h.trace_at(Stage::Plant),
            h.trace_at(Stage::Acquisition),
            h.trace_at(Stage::Fusion),
            h.trace_at(Stage::Cartesian),
        );
        match (p, a, f, c) {
            // The IMU on a serial line (the chain on its devices): the trace starts at
            // acquisition, whose driver stamped the packet's arrival as the origin; the
            // plant's two hops do not exist.
            (p, Some(a), Some(f), Some(c)) => {
                if let Some(p) = p {
                    self.rec(hop::IMU_TO_PLANT, h.origin_ns, p);
                    self.rec(hop::PLANT_TO_ACQ, p, a);
                }
                self.rec(hop::ACQ_TO_FUSION, a, f);
                self.rec(hop::FUSION_TO_CART, f, c);
                self.rec(hop::SENSOR_TO_REFERENCE, h.origin_ns, c);
                self.rec_parts(h, true);
            }
            _ => self.unmatched += 1,
        }
        push(&mut self.references, (h.seq, h.publish_ns));
    }

    /// A torque command: its own hop, the reference it first uses, the loop period.
    pub fn on_command(&mut self, c: &JointCommand) {
        let h = &c.header;
        self.rec(hop::STATE_TO_COMMAND, h.origin_ns, h.publish_ns);
        if let Some((seq, t)) = self.last_command
            && h.seq == seq + 1
        {
            let period = h.publish_ns.abs_diff(t);
            let _ = self.hist[hop::JOINT_JITTER].record(period.abs_diff(1_000_000).max(1));
        }
        self.last_command = Some((h.seq, h.publish_ns));
        let first_use = c.reference_seq != 0 && c.reference_seq != self.last_reference_used;
        if first_use {
            self.last_reference_used = c.reference_seq;
            match self.references.iter().find(|(s, _)| *s == c.reference_seq) {
                Some(&(_, published)) => {
                    self.rec(hop::REFERENCE_TO_COMMAND, published, h.publish_ns)
                }
                None => self.unmatched += 1,
            }
        }
        // End to end counts the first command that acts on each sensor sample.
        let origin = if first_use { c.reference_origin_ns } else { 0 };
        push(&mut self.commands, (h.seq, h.publish_ns, origin));
    }

    /// A joint state: the drives took command `command_seq` at `command_rx_ns`.
    pub fn on_state(&mut self, s: &JointState) {
        if s.command_seq == 0 || s.command_seq == self.last_command_taken {
            return;
        }
        self.last_command_taken = s.command_seq;
        match self.commands.iter().find(|c| c.0 == s.command_seq) {
            Some(&(_, published, origin)) => {
                self.rec(hop::COMMAND_TO_DRIVES, published, s.command_rx_ns);
                if origin != 0 {
                    self.rec(hop::END_TO_END, origin, s.command_rx_ns);
                }
            }
            None => self.unmatched += 1,
        }
    }

    /// A patient intent: the EMG chain's hops from its trace.
    pub fn on_intent(&mut self, i: &PatientIntent) {
        let h = &i.header;
        match (
            h.trace_at(Stage::Plant),
            h.trace_at(Stage::Acquisition),
            h.trace_at(Stage::Synergy),
        ) {
            (Some(p), Some(a), Some(y)) => {
                self.rec(hop::EMG_TO_ACQ, p, a);
                self.rec(hop::ACQ_TO_SYNERGY, a, y);
                self.rec_parts(h, false);
            }
            _ => self.unmatched += 1,
        }
        push(&mut self.intents, (h.seq, h.publish_ns));
    }

    /// A task state: the first cycle that used an intent.
    pub fn on_task(&mut self, t: &TaskState) {
        if t.intent_seq == 0 || t.intent_seq == self.last_intent_used {
            return;
        }
        self.last_intent_used = t.intent_seq;
        match self.intents.iter().find(|(s, _)| *s == t.intent_seq) {
            Some(&(_, published)) => self.rec(hop::INTENT_TO_CART, published, t.header.publish_ns),
            None => self.unmatched += 1,
        }
    }

    /// The histogram of one hop, ns.
    pub fn histogram(&self, hop: usize) -> &Histogram<u64> {
        &self.hist[hop]
    }

    /// Every hop's percentiles against its budget.
    pub fn latencies(&self) -> Vec<Latency> {
        HOPS.iter()
            .zip(&self.hist)
            .map(|((name, budget), h)| Latency::from_histogram(name, h, *budget))
            .collect()
    }
}

/// CPU time (user + system) a process has used so far, s (from `/proc/PID/stat`).
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    exo_runtime::children::cpu_seconds(pid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_types::Header;

    /// Equal within hdrhistogram's three significant digits.
    fn assert_near(got: u64, want: u64) {
        let tol = (want / 1000).max(1) * 2;
        assert!(got.abs_diff(want) <= tol, "{got} vs {want}");
    }

    fn stamped(h: &mut Header, stage: Stage, t: u64) {
        h.source = stage as u16;
        h.stamp_publish(t);
    }

    #[test]
    fn hops_are_matched_across_topics_with_the_right_differences() {
        let mut r = HopRecorder::new();
        // A reference from an IMU sample at 1000 ns: plant 1100, acq 1300, fusion 1600, cart 2000.
        let mut reference = JointReference::zeroed();
        reference.header = Header::new(Stage::Plant, 1, 1000);
        stamped(&mut reference.header, Stage::Plant, 1100);
        stamped(&mut reference.header, Stage::Acquisition, 1300);
        stamped(&mut reference.header, Stage::Fusion, 1600);
        stamped(&mut reference.header, Stage::Cartesian, 2000);
        reference.header.seq = 7;
        r.on_reference(&reference);
        let p50 = |r: &HopRecorder, k: usize| r.histogram(k).value_at_quantile(0.5);
        assert_near(p50(&r, hop::IMU_TO_PLANT), 100);
        assert_near(p50(&r, hop::PLANT_TO_ACQ), 200);
        assert_near(p50(&r, hop::ACQ_TO_FUSION), 300);
        assert_near(p50(&r, hop::FUSION_TO_CART), 400);
        assert_near(p50(&r, hop::SENSOR_TO_REFERENCE), 1000);
        // Two commands track reference 7: only the first closes the hop.
        for (seq, t) in [(1u64, 1_002_500u64), (2, 2_002_700)] {
            let mut c = JointCommand::zeroed();
            c.header = Header::new(Stage::Plant, seq, t - 500);
            c.header.source = Stage::Joint as u16;
            c.header.seq = seq;
            c.header.publish_ns = t;
            c.reference_seq = 7;
            c.reference_origin_ns = 1000;
            r.on_command(&c);
        }
        assert_eq!(r.histogram(hop::REFERENCE_TO_COMMAND).len(), 1);
        assert_near(p50(&r, hop::REFERENCE_TO_COMMAND), 1_002_500 - 2000);
        assert_near(p50(&r, hop::STATE_TO_COMMAND), 500);
        // The period error of the second command: |1.0002 ms − 1 ms| = 200 ns.
        assert_near(p50(&r, hop::JOINT_JITTER), 200);
        // The drives take command 1 at 1.9 ms, twice reported: one hop, one end to end; then
        // command 2, which re-used the reference: a hop, but no second end to end.
        for (seq, rx) in [(1, 1_900_000), (1, 1_900_000), (2, 2_900_000)] {
            let mut s = JointState::zeroed();
            s.command_seq = seq;
            s.command_rx_ns = rx;
            r.on_state(&s);
        }
        assert_eq!(r.histogram(hop::COMMAND_TO_DRIVES).len(), 2);
        assert_near(
            r.histogram(hop::COMMAND_TO_DRIVES).max(),
            2_900_000 - 2_002_700,
        );
        assert_eq!(r.histogram(hop::END_TO_END).len(), 1);
        // End to end within hdrhistogram's 3 significant digits.
        let e2e = p50(&r, hop::END_TO_END) as f64;
        assert!((e2e - (1_900_000.0 - 1000.0)).abs() < 2e-3 * e2e);
        // A command naming a reference never seen is counted, not recorded.
        let mut c = JointCommand::zeroed();
        c.header.seq = 3;
        c.header.publish_ns = 3_000_000;
        c.header.origin_ns = 2_999_000;
        c.reference_seq = 99;
        r.on_command(&c);
        assert_eq!(r.unmatched, 1);
        let l = r.latencies();
        assert_eq!(l.len(), HOPS.len());
        assert_eq!(l[hop::SENSOR_TO_REFERENCE].misses, 0);
    }

    #[test]
    fn a_hop_splits_into_wake_drain_and_step_that_add_up_to_it() {
        let mut r = HopRecorder::new();
        let mut reference = JointReference::zeroed();
        reference.header = Header::new(Stage::Plant, 1, 1000);
        // Plant publishes at 10 000 after a 700 ns send of its previous message; acquisition
        // wakes at 10 050 + 30, takes its last input at 10 400 and publishes at 11 000.
        stamped(&mut reference.header, Stage::Plant, 10_000);
        reference.header.stamp_cycle(9_000, 9_500, 700);
        stamped(&mut reference.header, Stage::Acquisition, 11_000);
        reference.header.stamp_cycle(10_080, 10_400, 900);
        stamped(&mut reference.header, Stage::Fusion, 12_000);
        // Fusion's entry unstamped (a relay's publish): no breakdown for that hop.
        stamped(&mut reference.header, Stage::Cartesian, 13_000);
        reference.header.stamp_cycle(12_100, 12_100, 0);
        r.on_reference(&reference);
        let p50 = |k: usize, part: usize| r.parts(k).unwrap()[part].value_at_quantile(0.5);
        // plant -> acquisition: wake 80, send 700, drain 320, step 600 (sum 1000 = the hop).
        assert_near(p50(0, 0), 80);
        assert_near(p50(0, 1), 700);
        assert_near(p50(0, 2), 320);
        assert_near(p50(0, 3), 600);
        assert_near(
            r.histogram(hop::PLANT_TO_ACQ).value_at_quantile(0.5),
            80 + 320 + 600,
        );
        assert_eq!(r.parts(1).unwrap()[0].len(), 0, "fusion not stamped");
        // fusion -> cartesian: wake 100, no drain, step 900; fusion's send unknown.
        assert_near(p50(2, 0), 100);
        assert!(p50(2, 2) <= 1);
        assert_eq!(r.parts(2).unwrap()[1].len(), 0);
        assert_near(p50(2, 3), 900);
        assert_eq!(r.breakdown().len(), BROKEN_DOWN.len());
        // The sample instant (1000) to the plant's publish (10 000), its relay woken at 9000.
        assert_near(p50(5, 0), 8000);
        assert_near(p50(5, 2), 500);
        assert_near(p50(5, 3), 500);
        // Acquisition already awake (woken by another input at 19 990) when the plant's
        // message was published at 20 000: no wake-up, its drain counts from the publish.
        let mut early = JointReference::zeroed();
        early.header = Header::new(Stage::Plant, 2, 19_000);
        stamped(&mut early.header, Stage::Plant, 20_000);
        stamped(&mut early.header, Stage::Acquisition, 20_500);
        early.header.stamp_cycle(19_990, 20_200, 0);
        let parts = parts_of(&early.header, Some(Stage::Plant), Stage::Acquisition).unwrap();
        assert_eq!(parts, [0, 0, 200, 300]);
        assert_eq!(parts[0] + parts[2] + parts[3], 500, "the hop, whole");
    }

    #[test]
    fn the_emg_chain_and_the_intent_use_are_matched() {
        let mut r = HopRecorder::new();
        let mut i = PatientIntent::zeroed();
        i.header = Header::new(Stage::Plant, 1, 500);
        stamped(&mut i.header, Stage::Plant, 1000);
        stamped(&mut i.header, Stage::Acquisition, 1500);
        stamped(&mut i.header, Stage::Synergy, 4000);
        i.header.seq = 3;
        r.on_intent(&i);
        let mut t = TaskState::zeroed();
        t.intent_seq = 3;
        t.header.publish_ns = 10_000;
        r.on_task(&t);
        r.on_task(&t);
        let p50 = |k: usize| r.histogram(k).value_at_quantile(0.5);
        assert_near(p50(hop::EMG_TO_ACQ), 500);
        assert_near(p50(hop::ACQ_TO_SYNERGY), 2500);
        assert_near(p50(hop::INTENT_TO_CART), 6000);
        assert_eq!(r.histogram(hop::INTENT_TO_CART).len(), 1);
    }

    #[test]
    fn cpu_time_of_this_process_is_read() {
        let t = cpu_seconds(std::process::id()).unwrap();
        assert!((0.0..1e6).contains(&t));
        assert_eq!(cpu_seconds(u32::MAX), None);
    }
}
