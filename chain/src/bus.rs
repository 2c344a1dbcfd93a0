//! The lock-step simulator's wiring: a mailbox per stage input of the profile's table
//! ([`exo_types::topology`]), each message a stage publishes copied into the mailbox of every
//! stage that reads its topic. A stage steps in the table's order, so what it reads in a tick
//! was published earlier in the same tick (or, for the drive side's command, in the tick
//! before). A topic's mirror (the joint states and commands again, for everyone but the 1 kHz
//! pair) gets the same message. Allocation-free after [`Bus::new`]; messages are not restamped
//! (the virtual clock is the stages' `now`).
//!
//! A take or a publish that the table does not list for the stepping stage is refused and
//! recorded ([`Bus::violations`]); so is a stage that never takes an input or never publishes
//! an output the table gives it ([`Bus::unused`]). The tests hold every profile to both.

use exo_types::topology::{ChainSpec, Io, Msg, Node, Topic};
use exo_types::{MonoTime, Stage};
use std::collections::VecDeque;

/// A wiring mismatch between a stage's code and the table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Violation {
    /// The stage took a topic it does not read.
    Take(Stage, Topic),
    /// The stage published a topic it does not publish.
    Publish(Stage, Topic),
    /// A message of another type than its topic's.
    Kind(Stage, Topic),
}

impl core::fmt::Display for Violation {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Violation::Take(s, t) => write!(
                f,
                "{} takes {:?} ({}), which the table does not list among its inputs",
                s.lower(),
                t,
                t.name()
            ),
            Violation::Publish(s, t) => write!(
                f,
                "{} publishes {:?} ({}), which the table does not list among its outputs",
                s.lower(),
                t,
                t.name()
            ),
            Violation::Kind(s, t) => write!(
                f,
                "{} publishes a message of another type on {:?} (a {})",
                s.lower(),
                t,
                t.kind().name()
            ),
        }
    }
}

struct Mailbox {
    stage: Stage,
    topic: Topic,
    depth: usize,
    queue: VecDeque<Msg>,
    taken: bool,
}

/// The mailboxes of one profile's chain.
pub struct Bus {
    spec: &'static ChainSpec,
    boxes: Vec<Mailbox>,
    /// The newest message published on each topic in the current tick.
    published: Vec<Option<Msg>>,
    /// Outputs published at least once, per stage index and output index.
    used_outputs: Vec<Vec<bool>>,
    violations: Vec<Violation>,
    violation_count: u64,
    overwritten: u64,
    current: usize,
}

const MAX_VIOLATIONS: usize = 16;

fn topic_index(t: Topic) -> usize {
    Topic::ALL.iter().position(|x| *x == t).unwrap_or(0)
}

impl Bus {
    /// Empty mailboxes for every input of `spec`'s stages.
    pub fn new(spec: &'static ChainSpec) -> Self {
        let boxes = spec
            .stages
            .iter()
            .flat_map(|s| {
                s.inputs.iter().map(move |i| Mailbox {
                    stage: s.stage,
                    topic: i.topic,
                    depth: i.delivery.depth(),
                    queue: VecDeque::with_capacity(i.delivery.depth()),
                    taken: false,
                })
            })
            .collect();
        Self {
            spec,
            boxes,
            published: vec![None; Topic::ALL.len()],
            used_outputs: spec
                .stages
                .iter()
                .map(|s| vec![false; s.outputs.len()])
                .collect(),
            violations: Vec::with_capacity(MAX_VIOLATIONS),
            violation_count: 0,
            overwritten: 0,
            current: 0,
        }
    }

    /// The table it routes by.
    pub fn spec(&self) -> &'static ChainSpec {
        self.spec
    }

    /// Starts a tick: forgets what the previous one published.
    pub fn begin_tick(&mut self) {
        for p in &mut self.published {
            *p = None;
        }
    }

    /// Steps the node of `stage` (its main phase, then its second phase if one is due).
    pub fn step(&mut self, stage: Stage, node: &mut dyn Node, now: MonoTime) {
        let Some(i) = self.spec.stages.iter().position(|s| s.stage == stage) else {
            return;
        };
        self.current = i;
        node.tick(self, now);
        if node.deferred_due() {
            node.tick_deferred(self, now);
        }
    }

    /// The newest message published on `topic` in this tick.
    pub fn published(&self, topic: Topic) -> Option<&Msg> {
        self.published
            .get(topic_index(topic))
            .and_then(Option::as_ref)
    }

    /// The mismatches seen (the first few) and how many in all.
    pub fn violations(&self) -> (&[Violation], u64) {
        (&self.violations, self.violation_count)
    }

    /// Messages a full mailbox dropped (the oldest, as a full queue does).
    pub fn overwritten(&self) -> u64 {
        self.overwritten
    }

    /// The table's inputs a stage never took and outputs it never published so far, as
    /// `(stage, topic, "input" | "output")`.
    pub fn unused(&self) -> Vec<(Stage, Topic, &'static str)> {
        let mut v: Vec<_> = self
            .boxes
            .iter()
            .filter(|b| !b.taken)
            .map(|b| (b.stage, b.topic, "input"))
            .collect();
        for (s, used) in self.spec.stages.iter().zip(&self.used_outputs) {
            for (t, u) in s.outputs.iter().zip(used) {
                if !u {
                    v.push((s.stage, *t, "output"));
                }
            }
        }
        v
    }

    fn violate(&mut self, v: Violation) {
        self.violation_count += 1;
        if self.violations.len() < MAX_VIOLATIONS && !self.violations.contains(&v) {
            self.violations.push(v);
        }
    }

    /// Delivers `msg` on `topic` to every reader's mailbox, as the stage at `from` would.
    fn deliver(&mut self, topic: Topic, msg: Msg) {
        for b in self.boxes.iter_mut().filter(|b| b.topic == topic) {
            if b.queue.len() >= b.depth {
                b.queue.pop_front();
                if b.depth > 1 {
                    self.overwritten += 1;
                }
            }
            b.queue.push_back(msg);
        }
        if let Some(p) = self.published.get_mut(topic_index(topic)) {
            *p = Some(msg);
        }
    }

    /// Puts `msg` on `topic` as a source outside the chain would (a therapist's setting, the
    /// supervisor's command), for tests.
    pub fn inject(&mut self, topic: Topic, msg: Msg) {
        self.deliver(topic, msg);
    }
}

impl Io for Bus {
    fn take(&mut self, topic: Topic) -> Option<Msg> {
        let stage = self.spec.stages.get(self.current).map(|s| s.stage)?;
        match self
            .boxes
            .iter_mut()
            .find(|b| b.stage == stage && b.topic == topic)
        {
            Some(b) => {
                b.taken = true;
                b.queue.pop_front()
            }
            None => {
                self.violate(Violation::Take(stage, topic));
                None
            }
        }
    }

    fn publish(&mut self, topic: Topic, msg: Msg) {
        let Some(spec) = self.spec.stages.get(self.current) else {
            return;
        };
        let stage = spec.stage;
        let Some(k) = spec
            .outputs
            .iter()
            .position(|t| *t == topic && t.mirror_of().is_none())
        else {
            self.violate(Violation::Publish(stage, topic));
            return;
        };
        if msg.kind() != topic.kind() {
            self.violate(Violation::Kind(stage, topic));
            return;
        }
        if let Some(u) = self
            .used_outputs
            .get_mut(self.current)
            .and_then(|u| u.get_mut(k))
        {
            *u = true;
        }
        self.deliver(topic, msg);
        // The topic's mirror, where the table gives the stage one: the same message.
        if let Some((m, j)) = topic
            .mirror()
            .and_then(|m| Some((m, spec.outputs.iter().position(|t| *t == m)?)))
        {
            if let Some(u) = self
                .used_outputs
                .get_mut(self.current)
                .and_then(|u| u.get_mut(j))
            {
                *u = true;
            }
            self.deliver(m, msg);
        }
    }
}
