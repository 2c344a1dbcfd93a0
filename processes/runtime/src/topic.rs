//! Typed topics: a publish-subscribe service paired with a wake-up, so subscribers sleep
//! until data arrives: an event service (`<topic>/event`) that the publisher notifies
//! (`[runtime] wake = "socket"`), or the doorbells of the parties registered for the topic
//! (`wake = "futex"`, [`crate::bell`]). The domain's mode is its processes' (see
//! [`crate::bell::for_domain`]).
//!
//! Every topic is created with the same service settings (so any process may create or open
//! it): safe overflow, no history, at most [`MAX_BUFFER`] samples buffered per subscriber.
//! A subscriber chooses its own buffer: 1 for latest-value topics (a new sample replaces the
//! old), more for streams that must not lose a sample.

use crate::bell::{self, Ringer};
use exo_types::runtime::WakeMode;
use exo_types::{Message, MonoTime};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ServiceName, ipc};

/// Largest subscriber buffer any topic allows (the recorder's).
pub const MAX_BUFFER: usize = 128;
const MAX_SUBSCRIBERS: usize = 6;
const MAX_PUBLISHERS: usize = 2;
const MAX_NODES: usize = 12;

/// Opening a topic or one of its ports failed.
#[derive(Debug, thiserror::Error)]
#[error("topic {topic}: {what}: {detail}")]
pub struct TopicError {
    /// The topic.
    pub topic: String,
    /// What failed.
    pub what: &'static str,
    /// iceoryx2's error.
    pub detail: String,
}

fn err(topic: &str, what: &'static str, e: impl core::fmt::Debug) -> TopicError {
    TopicError {
        topic: topic.to_string(),
        what,
        detail: format!("{e:?}"),
    }
}

fn service_names(topic: &str) -> Result<(ServiceName, ServiceName), TopicError> {
    let data = ServiceName::new(topic).map_err(|e| err(topic, "bad service name", e))?;
    let event = ServiceName::new(&format!("{topic}/event"))
        .map_err(|e| err(topic, "bad service name", e))?;
    Ok((data, event))
}

type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type Event = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Opens (or creates) a topic's data and event services, with the settings every opener
/// shares (a mismatch would make `open_or_create` fail in the later process).
fn open_services<T: Message>(
    node: &Node<ipc::Service>,
    topic: &str,
) -> Result<(PubSub<T>, Event), TopicError> {
    let (data, event) = service_names(topic)?;
    let service = node
        .service_builder(&data)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(MAX_BUFFER)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_publishers(MAX_PUBLISHERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(topic, "open or create the service", e))?;
    let ev = node
        .service_builder(&event)
        .event()
        .max_notifiers(MAX_PUBLISHERS * 4)
        .max_listeners(MAX_SUBSCRIBERS * 2)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(topic, "open or create the event service", e))?;
    Ok((service, ev))
}

/// How a subscriber buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Qos {
    /// Buffer 1 with safe overflow: the newest sample replaces the old.
    Latest,
    /// Buffer `n` (≤ [`MAX_BUFFER`]): every sample is kept until read, unless more than `n`
    /// arrive between reads (then the oldest are overwritten; [`SubscriberPort::drain`] counts
    /// the loss through sequence numbers).
    Queue(usize),
}

/// The domain's doorbells for a node's process (the node's service prefix names its domain).
pub(crate) fn bells_of(
    node: &Node<ipc::Service>,
    topic: &str,
) -> Result<std::sync::Arc<bell::Bells>, TopicError> {
    let domain = crate::domain::name_of(node)
        .ok_or_else(|| err(topic, "find the node's domain", "not an exo-pipeline node"))?;
    bell::for_domain(&domain, None).map_err(|e| TopicError {
        topic: topic.to_string(),
        what: "open the domain's doorbells",
        detail: e.to_string(),
    })
}

/// How a publisher wakes its topic's subscribers.
enum Wake {
    /// iceoryx2's event: a notification to every listener.
    Socket(Box<Notifier<ipc::Service>>),
    /// The doorbells registered for the topic.
    Futex(Ringer),
}

/// A publisher and its wake-up; stamps the header's publish time and trace on every send.
pub struct PublisherPort<T: Message> {
    topic: String,
    publisher: Publisher<ipc::Service, T, ()>,
    wake: Wake,
    sent: u64,
    failed: u64,
    last_send_ns: u32,
}

impl<T: Message> PublisherPort<T> {
    /// Opens (or creates) `topic` and its wake-up (the domain's mode), and a publisher.
    pub fn new(node: &Node<ipc::Service>, topic: &str) -> Result<Self, TopicError> {
        let (service, ev) = open_services::<T>(node, topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| err(topic, "create the publisher", e))?;
        let bells = bells_of(node, topic)?;
        let wake = match bells.mode() {
            WakeMode::Socket => Wake::Socket(Box::new(
                ev.notifier_builder()
                    .create()
                    .map_err(|e| err(topic, "create the notifier", e))?,
            )),
            WakeMode::Futex => Wake::Futex(bells.ringer(topic)),
        };
        Ok(Self {
            topic: topic.to_string(),
            publisher,
            wake,
            sent: 0,
            failed: 0,
            last_send_ns: 0,
        })
    }

    /// How long the latest send and wake-up took (from the copy into shared memory to the
    /// last subscriber notified or rung), ns, saturated at `u32::MAX`.
    pub fn last_send_ns(&self) -> u32 {
        self.last_send_ns
    }

    /// Stamps `msg`'s publish time (and appends it to the trace), sends it and wakes the
    /// subscribers. A failed send is counted, never fatal.
    pub fn publish(&mut self, mut msg: T, now: MonoTime) -> bool {
        msg.header_mut().stamp_publish(now.0);
        self.publish_as_is(msg)
    }

    /// Sends `msg` as it is (its header already stamped: a mirror of another topic's message)
    /// and wakes the subscribers. A failed send is counted, never fatal.
    pub fn publish_as_is(&mut self, msg: T) -> bool {
        let t0 = crate::clock::now().0;
        match self.publisher.send_copy(msg) {
            Ok(_) => {
                self.sent += 1;
                match &self.wake {
                    Wake::Socket(n) => {
                        let _ = n.notify();
                    }
                    Wake::Futex(r) => {
                        r.ring();
                    }
                }
                let dt = crate::clock::now().0.saturating_sub(t0);
                self.last_send_ns = u32::try_from(dt).unwrap_or(u32::MAX);
                true
            }
            Err(e) => {
                self.failed += 1;
                if self.failed.is_power_of_two() {
                    tracing::warn!(topic = %self.topic, failures = self.failed, "send failed: {e:?}");
                }
                false
            }
        }
    }

    /// Messages sent.
    pub fn sent(&self) -> u64 {
        self.sent
    }
}

/// A subscriber, and the listener of its topic's event once something waits on it.
pub struct SubscriberPort<T: Message> {
    topic: String,
    subscriber: Subscriber<ipc::Service, T, ()>,
    event: Event,
    bells: std::sync::Arc<bell::Bells>,
    /// Created by the first [`SubscriberPort::listener`] call: a subscriber nobody waits on
    /// (a latest value read when woken by another input) costs its publisher no notification.
    listener: std::cell::OnceCell<Listener<ipc::Service>>,
    errors: core::cell::Cell<u64>,
}

impl<T: Message> SubscriberPort<T> {
    /// Opens (or creates) `topic` and its event, and a subscriber with the given buffering.
    pub fn new(node: &Node<ipc::Service>, topic: &str, qos: Qos) -> Result<Self, TopicError> {
        let (service, ev) = open_services::<T>(node, topic)?;
        let buffer = match qos {
            Qos::Latest => 1,
            Qos::Queue(n) => n.clamp(1, MAX_BUFFER),
        };
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| err(topic, "create the subscriber", e))?;
        Ok(Self {
            topic: topic.to_string(),
            subscriber,
            event: ev,
            bells: bells_of(node, topic)?,
            listener: std::cell::OnceCell::new(),
            errors: core::cell::Cell::new(0),
        })
    }

    /// The topic's name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The doorbells of the subscriber's domain (what a loop waits on with `wake = "futex"`).
    pub fn bells(&self) -> &std::sync::Arc<bell::Bells> {
        &self.bells
    }

    /// The listener to wait on with `wake = "socket"` (created on the first call; notified
    /// from then on).
    pub fn listener(&self) -> Result<&Listener<ipc::Service>, TopicError> {
        if let Some(l) = self.listener.get() {
            return Ok(l);
        }
        let l = self
            .event
            .listener_builder()
            .create()
            .map_err(|e| err(&self.topic, "create the listener", e))?;
        Ok(self.listener.get_or_init(|| l))
    }

    /// Clears pending wake-ups of this topic's event (if it has a listener).
    pub fn clear_events(&self) {
        if let Some(l) = self.listener.get() {
            let _ = l.try_wait(|_| {});
        }
    }

    /// The newest sample, if any arrived since the last call (older ones are dropped).
    pub fn latest(&self) -> Option<T> {
        let mut last = None;
        self.drain(|m| last = Some(*m));
        last
    }

    /// The oldest buffered sample, if any.
    pub fn next(&self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Some(*sample.payload()),
            Ok(None) => None,
            Err(e) => {
                let errors = self.errors.get() + 1;
                self.errors.set(errors);
                if errors.is_power_of_two() {
                    tracing::warn!(topic = %self.topic, errors, "receive failed: {e:?}");
                }
                None
            }
        }
    }

    /// Calls `f` for every buffered sample, oldest first; returns how many.
    pub fn drain(&self, mut f: impl FnMut(&T)) -> usize {
        let mut n = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    f(sample.payload());
                    n += 1;
                }
                Ok(None) => return n,
                Err(e) => {
                    let errors = self.errors.get() + 1;
                    self.errors.set(errors);
                    if errors.is_power_of_two() {
                        tracing::warn!(topic = %self.topic, errors, "receive failed: {e:?}");
                    }
                    return n;
                }
            }
        }
    }
}
