//! Periodic loop publisher: a 100 Hz loop on absolute deadlines publishing a `JointState`.
//!
//! How to run (two terminals, same domain):
//!
//! ```text
//! cargo run -p exo-runtime --example event_loop_subscriber -- example
//! cargo run -p exo-runtime --example periodic_loop_publisher -- example
//! ```
//!
//! Stops after 5 s or on Ctrl-C.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use exo_runtime::clock::{self, Periodic};
use exo_runtime::domain::Domain;
use exo_runtime::signals;
use exo_runtime::topic::PublisherPort;
use exo_types::topology::Topic;
use exo_types::{Header, JointState, MonoTime, Stage};

fn main() {
    let name = std::env::args().nth(1).unwrap_or_else(|| "example".into());
    signals::install();
    let domain = Domain::new(&name).expect("a valid domain name");
    let node = domain.node("example-publisher").expect("an iceoryx2 node");
    let mut port =
        PublisherPort::<JointState>::new(&node, Topic::JointState.name()).expect("a publisher");
    let period_ns = 10_000_000;
    let start = clock::now();
    let mut loop_ = Periodic::new(MonoTime(start.0 + period_ns), period_ns, period_ns / 4);
    let mut seq = 0;
    while !signals::requested() && clock::now().secs_since(start) < 5.0 {
        clock::sleep_until(loop_.next_deadline());
        let now = clock::now();
        loop_.woke(now);
        seq += 1;
        let mut s = JointState::zeroed();
        s.header = Header::new(Stage::Plant, seq, now.0);
        s.count = 3;
        s.angle_rad[0] = (now.secs_since(start) * 2.0).sin() * 0.1;
        port.publish(s, now);
        loop_.done(clock::now(), 10);
    }
    println!(
        "published {} samples; late wake-ups {}, overruns {}",
        port.sent(),
        loop_.late_wakeups,
        loop_.overruns
    );
}
