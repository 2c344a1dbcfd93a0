use super::*;

/// A fresh domain's doorbells, removed when dropped.
struct Scratch(String);

impl Scratch {
    fn new(tag: &str) -> Self {
        let d = format!("bt{}{tag}", std::process::id());
        let _ = std::fs::remove_file(segment_path(&d));
        Self(d)
    }
    fn open(&self, mode: Option<WakeMode>) -> Result<Arc<Bells>, BellError> {
        Bells::open(&self.0, mode).map(Arc::new)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(segment_path(&self.0));
    }
}

#[test]
fn a_ring_wakes_the_party_registered_for_the_topic_and_only_it() {
    let s = Scratch::new("ring");
    let b = s.open(Some(WakeMode::Futex)).unwrap();
    let fusion = b.doorbell(Party::Stage(Stage::Fusion)).unwrap();
    let synergy = b.doorbell(Party::Stage(Stage::Synergy)).unwrap();
    fusion.listen(Topic::Imu.name());
    synergy.listen(Topic::Emg.name());
    let (f0, s0) = (fusion.seq(), synergy.seq());
    let ringer = b.ringer(Topic::Imu.name());
    let waiter = std::thread::spawn(move || {
        let r = fusion.wait_until(f0, clock::now().plus_secs(10.0));
        (r, fusion.rung_ns())
    });
    // Whether the ring comes before or after the waiter sleeps, it must not be lost.
    clock::sleep_until(clock::now().plus_secs(0.02));
    let before = clock::now().0;
    assert_eq!(ringer.ring(), 1, "one party listens to the IMU topic");
    let (r, rung) = waiter.join().unwrap();
    assert_eq!(r, Rung::Rung(f0.wrapping_add(1)));
    assert!(rung >= before, "the ring is stamped when it happens");
    assert_eq!(synergy.poll(s0), None, "the EMG party was not rung");
}

#[test]
fn a_ring_before_the_wait_is_not_lost_and_a_silent_bell_times_out_at_its_deadline() {
    let s = Scratch::new("lost");
    let b = s.open(Some(WakeMode::Futex)).unwrap();
    let d = b.doorbell(Party::Other).unwrap();
    d.listen("test/x");
    let seen = d.seq();
    b.ringer("test/x").ring();
    // The party drained before the ring and waits on the value it saw: no sleep.
    assert_eq!(
        d.wait_until(seen, clock::now().plus_secs(10.0)),
        Rung::Rung(seen.wrapping_add(1))
    );
    let deadline = clock::now().plus_secs(0.03);
    assert_eq!(d.wait_until(d.seq(), deadline), Rung::Timeout);
    assert!(clock::now() >= deadline, "a timeout is never early");
    // A deadline already past returns at once.
    assert_eq!(d.wait_until(d.seq(), MonoTime(1)), Rung::Timeout);
}

#[test]
fn a_domain_refuses_a_process_that_wakes_otherwise_and_a_tool_adopts_its_mode() {
    let s = Scratch::new("mode");
    let b = s.open(Some(WakeMode::Futex)).unwrap();
    let e = s.open(Some(WakeMode::Socket)).err().expect("a mismatch");
    let msg = e.to_string();
    assert!(
        msg.contains("Socket") && msg.contains("Futex") && msg.contains("[runtime] wake"),
        "{msg}"
    );
    // A process that states no mode (a tool) takes the domain's.
    assert_eq!(s.open(None).unwrap().mode(), WakeMode::Futex);
    drop(b);
    // A segment of another layout is refused too, not misread.
    let t = Scratch::new("layout");
    std::fs::write(
        segment_path(&t.0),
        vec![0xAB; core::mem::size_of::<Segment>()],
    )
    .unwrap();
    let msg = t.open(Some(WakeMode::Futex)).err().unwrap().to_string();
    assert!(msg.contains("another layout"), "{msg}");
}

#[test]
fn a_restarted_stage_starts_clean_and_a_dead_tools_doorbell_is_reclaimed() {
    let s = Scratch::new("dead");
    let b = s.open(Some(WakeMode::Futex)).unwrap();
    // A stage killed while asleep: its waiter count stays up, its registration stays.
    let first = b.doorbell(Party::Stage(Stage::Cartesian)).unwrap();
    first.listen(Topic::BodyState.name());
    let i = first.index();
    b.segment().slots[i].waiters.store(1, Ordering::SeqCst);
    core::mem::forget(first);
    // Its restart claims the same doorbell, clean, and is rung once it listens again.
    let again = b.doorbell(Party::Stage(Stage::Cartesian)).unwrap();
    assert_eq!(again.index(), i);
    assert_eq!(b.segment().slots[i].waiters.load(Ordering::SeqCst), 0);
    let ringer = b.ringer(Topic::BodyState.name());
    assert_eq!(
        ringer.ring(),
        0,
        "registrations of the dead process were cleared"
    );
    again.listen(Topic::BodyState.name());
    let seen = again.seq();
    assert_eq!(ringer.ring(), 1);
    assert!(again.poll(seen).is_some());
    // A tool's doorbell whose owner died is free again; a live owner's is not.
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let dead_pid = child.id();
    child.wait().unwrap();
    let tool = b.doorbell(Party::Other).unwrap();
    let t = tool.index();
    b.segment().slots[t]
        .owner_pid
        .store(dead_pid, Ordering::SeqCst);
    core::mem::forget(tool);
    let live = b.doorbell(Party::Other).unwrap();
    assert_eq!(
        live.index(),
        t,
        "the dead owner's doorbell is handed out again"
    );
    let other = b.doorbell(Party::Other).unwrap();
    assert_ne!(other.index(), t, "a live owner's doorbell is not");
    // Every party has its own doorbell: stages, relays and tools never share one.
    let relay = b.doorbell(Party::Relay(Stage::Joint)).unwrap();
    let joint = b.doorbell(Party::Stage(Stage::Joint)).unwrap();
    let all = [i, live.index(), other.index(), relay.index(), joint.index()];
    let mut sorted = all.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), all.len(), "{all:?}");
}

#[test]
fn chain_topics_have_their_own_entries_and_other_names_land_in_the_upper_half() {
    let mut seen = std::collections::BTreeSet::new();
    for t in Topic::ALL {
        assert!(seen.insert(topic_slot(t.name())), "{t:?}");
    }
    assert!(Topic::ALL.len() <= TOPIC_SLOTS / 2);
    for name in ["bench/ping", "test/a", "status/joint"] {
        let i = topic_slot(name);
        assert!((TOPIC_SLOTS / 2..TOPIC_SLOTS).contains(&i), "{name}: {i}");
    }
}
