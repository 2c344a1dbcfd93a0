//! Event loop subscriber: sleeps on a topic's event (a WaitSet), never polls, and reports a
//! missing input when nothing arrives for 100 ms.
//!
//! How to run: see `periodic_loop_publisher.rs` (start this one first). Stops on Ctrl-C.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use core::time::Duration;
use exo_runtime::domain::Domain;
use exo_runtime::event_loop::{self, Flow, Wake};
use exo_runtime::signals;
use exo_runtime::topic::{Qos, SubscriberPort};
use exo_types::JointState;
use exo_types::topology::Topic;

fn main() {
    let name = std::env::args().nth(1).unwrap_or_else(|| "example".into());
    signals::install();
    let domain = Domain::new(&name).expect("a valid domain name");
    let node = domain.node("example-subscriber").expect("an iceoryx2 node");
    let sub = SubscriberPort::<JointState>::new(&node, Topic::JointState.name(), Qos::Latest)
        .expect("a subscriber");
    let mut received = 0u64;
    event_loop::run(
        &[&sub],
        exo_runtime::bell::Party::Other,
        Duration::from_millis(100),
        Duration::from_millis(50),
        |now, wake| {
            match wake {
                Wake::Events(_) => {
                    if let Some(s) = sub.latest() {
                        received += 1;
                        if received.is_multiple_of(100) {
                            println!(
                                "{received} samples; ankle {:+.3} rad; age {:.0} µs",
                                s.angle_rad[0],
                                now.age_of_ns(s.header.publish_ns) * 1e6
                            );
                        }
                    }
                }
                Wake::Deadline => println!("no joint state for 100 ms"),
            }
            Flow::Continue
        },
    )
    .expect("the event loop");
    println!("received {received} samples");
}
