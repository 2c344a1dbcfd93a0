//! `exo inject`: fault injection into a running pipeline, for the fault tests and for
//! demonstrations. A second publisher on a stage's output topic (every topic admits two)
//! re-publishes each real message it sees, corrupted; or a subscriber that never reads (a slow
//! consumer). The consumers must count and reject what is bad, and the chain stay safe.

use exo_runtime::clock;
use exo_runtime::domain::Domain;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::{PublisherPort, Qos, SubscriberPort};
use exo_types::topology::Topic;
use exo_types::{BodyState, JointReference, JointState, Message};

/// Which topic `exo inject` corrupts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum InjectTopic {
    /// The outer loop's joint references (the joint stage consumes them).
    Reference,
    /// Fusion's body states (the cartesian stage consumes them).
    Body,
}

/// What `exo inject` does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum InjectFault {
    /// A NaN in a used field.
    Nan,
    /// An implausible value in a used field.
    OutOfRange,
    /// The same message again (a repeated sequence number).
    Duplicate,
    /// The sequence number three back (out of order).
    Backwards,
    /// The sequence number five ahead (messages missing in between).
    Gap,
    /// Subscribe to the joint and body states and never read.
    SlowConsumer,
}

/// Why an injection could not run.
#[derive(Debug, thiserror::Error)]
pub enum InjectError {
    /// The domain could not be set up.
    #[error(transparent)]
    Domain(#[from] exo_runtime::domain::DomainError),
    /// A topic could not be opened.
    #[error(transparent)]
    Topic(#[from] exo_runtime::topic::TopicError),
    /// The wait failed.
    #[error(transparent)]
    Loop(#[from] exo_runtime::event_loop::LoopError),
}

/// Injects `fault` on `topic` of the chain in `domain` for `seconds`; returns how many
/// messages it sent (or, for a slow consumer, 0).
pub fn inject(
    domain: &str,
    topic: InjectTopic,
    fault: InjectFault,
    seconds: f64,
) -> Result<u64, InjectError> {
    let domain = Domain::new(domain)?;
    match (fault, topic) {
        (InjectFault::SlowConsumer, _) => slow_consumer(&domain, seconds),
        (f, InjectTopic::Reference) => {
            republish::<JointReference>(&domain, Topic::JointReference, f, seconds)
        }
        (f, InjectTopic::Body) => republish::<BodyState>(&domain, Topic::BodyState, f, seconds),
    }
}

/// What a corruption does to one message; `None`: leave the message as it is.
pub trait Corrupt: Message {
    /// Writes a NaN into a field the consumer uses.
    fn nan(&mut self);
    /// Writes an implausible value into a field the consumer uses.
    fn out_of_range(&mut self);
}

impl Corrupt for JointReference {
    fn nan(&mut self) {
        self.velocity_radps[0] = f64::NAN;
    }
    fn out_of_range(&mut self) {
        self.velocity_radps[0] = 100.0;
    }
}

impl Corrupt for BodyState {
    fn nan(&mut self) {
        self.cog_m[2] = f64::NAN;
    }
    fn out_of_range(&mut self) {
        self.cog_m[2] = 10.0;
    }
}

/// Applies `fault` to a copy of `m`.
pub fn corrupted<T: Corrupt>(m: &T, fault: InjectFault) -> T {
    let mut c = *m;
    // A bad value takes the next sequence number, as a faulty publisher's would: the
    // consumer's sequence check passes and its value check must catch it.
    match fault {
        InjectFault::Nan => {
            c.nan();
            c.header_mut().seq += 1;
        }
        InjectFault::OutOfRange => {
            c.out_of_range();
            c.header_mut().seq += 1;
        }
        InjectFault::Duplicate => {}
        InjectFault::Backwards => {
            let h = c.header_mut();
            h.seq = h.seq.saturating_sub(3);
        }
        InjectFault::Gap => c.header_mut().seq += 5,
        InjectFault::SlowConsumer => {}
    }
    c
}

fn republish<T: Corrupt>(
    domain: &Domain,
    topic: Topic,
    fault: InjectFault,
    seconds: f64,
) -> Result<u64, InjectError> {
    let node = domain.node("exo-inject")?;
    let sub = SubscriberPort::<T>::new(&node, topic.name(), Qos::Queue(16))?;
    let mut publisher = PublisherPort::<T>::new(&node, topic.name())?;
    let until = clock::now().plus_secs(seconds);
    let mut sent: std::collections::VecDeque<u64> = std::collections::VecDeque::with_capacity(16);
    let mut n = 0u64;
    event_loop::run(
        &[&sub],
        exo_runtime::bell::Party::Other,
        core::time::Duration::from_millis(100),
        core::time::Duration::from_millis(50),
        |now, _| {
            let mut batch: Vec<T> = Vec::new();
            sub.drain(|m| {
                // Our own copies come back to us too: skip them by their publish stamp.
                if !sent.contains(&m.header().publish_ns) {
                    batch.push(corrupted(m, fault));
                }
            });
            for m in batch {
                let t = clock::now();
                publisher.publish(m, t);
                if sent.len() == 16 {
                    sent.pop_front();
                }
                sent.push_back(t.0);
                n += 1;
            }
            if now >= until {
                Flow::Stop
            } else {
                Flow::Continue
            }
        },
    )?;
    Ok(n)
}

fn slow_consumer(domain: &Domain, seconds: f64) -> Result<u64, InjectError> {
    let node = domain.node("exo-inject-slow")?;
    // Subscribed with a queue it never reads: the publisher must not block or slow down.
    let _s =
        SubscriberPort::<JointState>::new(&node, Topic::JointStateCopy.name(), Qos::Queue(64))?;
    let _b = SubscriberPort::<BodyState>::new(&node, Topic::BodyState.name(), Qos::Queue(64))?;
    let until = clock::now().plus_secs(seconds);
    while clock::now() < until && !exo_runtime::signals::requested() {
        clock::sleep_until(clock::now().plus_secs(0.05));
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_types::{Header, Stage};

    #[test]
    fn each_fault_corrupts_what_the_consumer_checks() {
        let mut r = JointReference::zeroed();
        r.header = Header::new(Stage::Cartesian, 10, 5);
        assert!(corrupted(&r, InjectFault::Nan).velocity_radps[0].is_nan());
        assert_eq!(corrupted(&r, InjectFault::Nan).header.seq, 11);
        assert_eq!(
            corrupted(&r, InjectFault::OutOfRange).velocity_radps[0],
            100.0
        );
        assert_eq!(corrupted(&r, InjectFault::Duplicate), r);
        assert_eq!(corrupted(&r, InjectFault::Backwards).header.seq, 7);
        assert_eq!(corrupted(&r, InjectFault::Gap).header.seq, 15);
        let b = BodyState::zeroed();
        assert!(corrupted(&b, InjectFault::Nan).cog_m[2].is_nan());
        assert_eq!(corrupted(&b, InjectFault::OutOfRange).cog_m[2], 10.0);
    }
}
