//! The chain's stage loops written once over a message transport, for `exo bench`'s comparison
//! of transports with the same stage code: crossbeam channels between threads of one process
//! ([`ChannelPort`], `--transport threads`) and Unix-domain datagram sockets between processes
//! ([`UdsPort`], `--transport uds`). The production chain (iceoryx2, one process per stage) is
//! `exo run`; these loops do what its stage processes do, without their supervision
//! (heartbeats, restarts, settings), which the comparison does not measure.
//!
//! Each stage has two mailboxes, as its iceoryx2 process has a listener for its trigger and
//! latest-value subscribers for the rest: a *trigger* box it blocks on (acquisition: every raw
//! sample; fusion: the IMU sample; synergy: the EMG frame; cartesian: the body state; joint: the
//! joint state) and a *side* box it drains without waiting when woken (fusion: joint states and
//! loads; cartesian: intents; joint: references; the plant, which runs on absolute 1 kHz
//! deadlines: commands). [`wakes`] says which box a message goes to. Every message is stamped as a publisher would, and
//! copies of what [`crate::bench::HopRecorder`] needs go to the monitor.

use exo_chain::config::ExoConfig;
use exo_runtime::clock;
use exo_types::{
    BodyState, EmgFrame, FootLoad, ImuSample, JointCommand, JointReference, JointState, Message,
    MonoTime, PatientIntent, RawEmg, RawFootLoad, RawImu, TaskState,
};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// How long a stage waits for a message before it checks whether to stop.
pub const POLL: Duration = Duration::from_millis(50);

/// Where a message goes: a stage's mailbox, or the bench's monitor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dest {
    /// The simulated exoskeleton and patient.
    Plant = 0,
    /// Acquisition.
    Acquisition = 1,
    /// Fusion.
    Fusion = 2,
    /// Synergy.
    Synergy = 3,
    /// The outer loop.
    Cartesian = 4,
    /// The inner loop.
    Joint = 5,
    /// The measuring process (copies only).
    Monitor = 6,
}

/// Number of [`Dest`] values.
pub const DESTS: usize = 7;

impl Dest {
    /// Every destination, in code order.
    pub const ALL: [Dest; DESTS] = [
        Dest::Plant,
        Dest::Acquisition,
        Dest::Fusion,
        Dest::Synergy,
        Dest::Cartesian,
        Dest::Joint,
        Dest::Monitor,
    ];

    /// Lower-case name (socket file names).
    pub fn name(self) -> &'static str {
        match self {
            Dest::Plant => "plant",
            Dest::Acquisition => "acquisition",
            Dest::Fusion => "fusion",
            Dest::Synergy => "synergy",
            Dest::Cartesian => "cartesian",
            Dest::Joint => "joint",
            Dest::Monitor => "monitor",
        }
    }
}

/// One message of the chain, tagged with its type.
#[derive(Clone, Copy, Debug)]
#[allow(clippy::large_enum_variant)] // copied by value on purpose: no allocation per message
pub enum Envelope {
    /// Plant → acquisition.
    RawImu(RawImu),
    /// Plant → acquisition.
    RawFoot(RawFootLoad),
    /// Plant → acquisition.
    RawEmg(RawEmg),
    /// Acquisition → fusion.
    Imu(ImuSample),
    /// Acquisition → fusion.
    Foot(FootLoad),
    /// Acquisition → synergy.
    Emg(EmgFrame),
    /// Fusion → cartesian.
    Body(BodyState),
    /// Synergy → cartesian.
    Intent(PatientIntent),
    /// Cartesian → joint.
    Reference(JointReference),
    /// Cartesian → monitor.
    Task(TaskState),
    /// Joint → plant.
    Command(JointCommand),
    /// Plant → joint, fusion.
    State(JointState),
}

/// Bytes before the payload in an encoded envelope: the tag, then zeros (keeps the payload
/// 8-byte aligned in the sender's buffer; the decoder does not rely on it).
const TAG_BYTES: usize = 8;
/// Largest encoded envelope, bytes.
pub const MAX_ENCODED: usize = TAG_BYTES + core::mem::size_of::<EmgFrame>();

/// Why received bytes are not an envelope.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// Shorter than the tag.
    Short,
    /// An unknown type tag.
    Tag(u8),
    /// The payload length does not match the tag's type.
    Length {
        /// The tag.
        tag: u8,
        /// Payload bytes received.
        got: usize,
    },
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DecodeError::Short => write!(f, "datagram shorter than its {TAG_BYTES}-byte tag"),
            DecodeError::Tag(t) => write!(f, "unknown message tag {t}"),
            DecodeError::Length { tag, got } => {
                write!(f, "message tag {tag} with a {got}-byte payload")
            }
        }
    }
}

impl Envelope {
    fn tag_and_bytes(&self) -> (u8, &[u8]) {
        match self {
            Envelope::RawImu(m) => (1, m.as_bytes()),
            Envelope::RawFoot(m) => (2, m.as_bytes()),
            Envelope::RawEmg(m) => (3, m.as_bytes()),
            Envelope::Imu(m) => (4, m.as_bytes()),
            Envelope::Foot(m) => (5, m.as_bytes()),
            Envelope::Emg(m) => (6, m.as_bytes()),
            Envelope::Body(m) => (7, m.as_bytes()),
            Envelope::Intent(m) => (8, m.as_bytes()),
            Envelope::Reference(m) => (9, m.as_bytes()),
            Envelope::Task(m) => (10, m.as_bytes()),
            Envelope::Command(m) => (11, m.as_bytes()),
            Envelope::State(m) => (12, m.as_bytes()),
        }
    }

    /// Writes the envelope into `buf` and returns the bytes to send.
    pub fn encode<'a>(&self, buf: &'a mut [u8; MAX_ENCODED]) -> &'a [u8] {
        let (tag, payload) = self.tag_and_bytes();
        buf[..TAG_BYTES].fill(0);
        buf[0] = tag;
        let n = TAG_BYTES + payload.len();
        buf[TAG_BYTES..n].copy_from_slice(payload);
        &buf[..n]
    }

    /// The envelope in `bytes`, or why not.
    pub fn decode(bytes: &[u8]) -> Result<Envelope, DecodeError> {
        if bytes.len() < TAG_BYTES {
            return Err(DecodeError::Short);
        }
        let (tag, p) = (bytes[0], &bytes[TAG_BYTES..]);
        let len = DecodeError::Length { tag, got: p.len() };
        let e = match tag {
            1 => RawImu::from_bytes(p).map(Envelope::RawImu),
            2 => RawFootLoad::from_bytes(p).map(Envelope::RawFoot),
            3 => RawEmg::from_bytes(p).map(Envelope::RawEmg),
            4 => ImuSample::from_bytes(p).map(Envelope::Imu),
            5 => FootLoad::from_bytes(p).map(Envelope::Foot),
            6 => EmgFrame::from_bytes(p).map(Envelope::Emg),
            7 => BodyState::from_bytes(p).map(Envelope::Body),
            8 => PatientIntent::from_bytes(p).map(Envelope::Intent),
            9 => JointReference::from_bytes(p).map(Envelope::Reference),
            10 => TaskState::from_bytes(p).map(Envelope::Task),
            11 => JointCommand::from_bytes(p).map(Envelope::Command),
            12 => JointState::from_bytes(p).map(Envelope::State),
            t => return Err(DecodeError::Tag(t)),
        };
        e.ok_or(len)
    }
}

/// Whether `e` sent to `to` wakes it (its trigger box) or waits in its side box.
pub fn wakes(to: Dest, e: &Envelope) -> bool {
    matches!(
        (to, e),
        (Dest::Acquisition, _)
            | (Dest::Monitor, _)
            | (Dest::Fusion, Envelope::Imu(_))
            | (Dest::Synergy, Envelope::Emg(_))
            | (Dest::Cartesian, Envelope::Body(_))
            | (Dest::Joint, Envelope::State(_))
    )
}

/// A stage's end of a transport: its own two mailboxes and a way to reach every other's.
pub trait Port {
    /// The next message in this stage's trigger box, waiting up to [`POLL`].
    fn recv(&mut self) -> Option<Envelope>;
    /// The next message in this stage's side box, if one is waiting (never waits).
    fn try_side(&mut self) -> Option<Envelope>;
    /// Sends without blocking to the box [`wakes`] picks.
    fn send(&mut self, to: Dest, e: &Envelope) -> Sent;
}

/// What became of a message sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sent {
    /// In the receiver's mailbox.
    Delivered,
    /// The receiver's mailbox is full (it does not keep up): the message is lost.
    Full,
    /// Nobody receives at that mailbox (not started yet, or gone: a dead stage, or the chain
    /// shutting down).
    NoReceiver,
}

/// What a stage loop counts.
#[derive(Debug, Default)]
pub struct Counts {
    /// Messages lost to a full mailbox: a receiver that does not keep up.
    pub dropped: AtomicU64,
    /// Messages to a mailbox nobody receives at (a stage not started or gone).
    pub no_receiver: AtomicU64,
    /// Messages a stage received that it does not consume (a wrong destination).
    pub unexpected: AtomicU64,
    /// Plant cycles that woke more than half a period after their deadline.
    pub late: AtomicU64,
}

/// Stamps `m` as a publisher would.
fn stamp<T: Message>(mut m: T) -> T {
    m.header_mut().stamp_publish(clock::now().0);
    m
}

/// Sends `e` to every stage in `to`, counting what was not delivered, and a copy to the
/// monitor when `monitor` (a full monitor only thins the measurement, it is not a drop).
fn fan_out<P: Port>(port: &mut P, counts: &Counts, to: &[Dest], e: Envelope, monitor: bool) {
    for &d in to {
        match port.send(d, &e) {
            Sent::Delivered => {}
            Sent::Full => {
                counts.dropped.fetch_add(1, Ordering::Relaxed);
            }
            Sent::NoReceiver => {
                counts.no_receiver.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
    if monitor {
        let _ = port.send(Dest::Monitor, &e);
    }
}

/// Runs stage `which` of the chain on `port` until `running()` turns false.
pub fn run_stage<P: Port>(
    which: Dest,
    cfg: &ExoConfig,
    port: &mut P,
    counts: &Counts,
    running: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    match which {
        Dest::Plant => plant(cfg, port, counts, running),
        Dest::Acquisition => acquisition(cfg, port, counts, running),
        Dest::Fusion => fusion(cfg, port, counts, running),
        Dest::Synergy => synergy(cfg, port, counts, running),
        Dest::Cartesian => cartesian(cfg, port, counts, running),
        Dest::Joint => joint(cfg, port, counts, running),
        Dest::Monitor => anyhow::bail!("the monitor is not a stage"),
    }
}

/// Builds stage `which` from `cfg` and drops it: a bad configuration is an error before any
/// loop starts.
pub fn check(which: Dest, cfg: &ExoConfig) -> anyhow::Result<()> {
    match which {
        Dest::Plant => {
            let _ = exo_plant::Plant::new(&cfg.plant)?;
        }
        Dest::Acquisition => {
            let _ = exo_acquisition::Acquisition::new(&cfg.acquisition)?;
        }
        Dest::Fusion => {
            let _ = exo_fusion::Fusion::new(&cfg.fusion)?;
        }
        Dest::Synergy => {
            let _ = exo_synergy::Synergy::new(&cfg.synergy)?;
        }
        Dest::Cartesian => {
            let _ = exo_cartesian::Cartesian::new(&cfg.cartesian)?;
        }
        Dest::Joint => {
            let _ = exo_joint::JointStage::new(&cfg.joint)?;
        }
        Dest::Monitor => anyhow::bail!("the monitor is not a stage"),
    }
    Ok(())
}

fn unexpected(counts: &Counts) {
    counts.unexpected.fetch_add(1, Ordering::Relaxed);
}

/// The next message in the trigger box if `pick` takes it; anything else is counted.
fn trigger<P: Port, T>(
    port: &mut P,
    counts: &Counts,
    pick: impl Fn(Envelope) -> Option<T>,
) -> Option<T> {
    let t = pick(port.recv()?);
    if t.is_none() {
        unexpected(counts);
    }
    t
}

/// Empties the side box into `keep`, which says whether it took each message (the rest are
/// counted).
fn drain_side<P: Port>(port: &mut P, counts: &Counts, mut keep: impl FnMut(Envelope) -> bool) {
    while let Some(e) = port.try_side() {
        if !keep(e) {
            unexpected(counts);
        }
    }
}

fn plant<P: Port>(
    cfg: &ExoConfig,
    port: &mut P,
    counts: &Counts,
    running: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    let mut plant = exo_plant::Plant::new(&cfg.plant)?;
    let period_ns = (1e9 / cfg.plant.rate_hz).round() as u64;
    let offset_ns = (cfg.plant.sensor_offset_ms * 1e6).round() as u64;
    let mut next = MonoTime(clock::now().0 + period_ns);
    let mut cmd: Option<JointCommand> = None;
    while running() {
        clock::sleep_until(next);
        if clock::now().0 > next.0 + period_ns / 2 {
            counts.late.fetch_add(1, Ordering::Relaxed);
        }
        let deadline = next;
        next = MonoTime(next.0 + period_ns);
        drain_side(port, counts, |e| match e {
            Envelope::Command(c) => {
                cmd = Some(c);
                true
            }
            _ => false,
        });
        let out = plant.step_deferred(
            &exo_plant::Inputs {
                command: cmd.as_ref(),
            },
            clock::now(),
        );
        if let Some(s) = out.joint_state {
            fan_out(
                port,
                counts,
                &[Dest::Joint, Dest::Fusion],
                Envelope::State(stamp(s)),
                true,
            );
        }
        // The sensors at their phase of the period in the process's order: IMU, EMG, loads.
        if !plant.sensors_due() {
            continue;
        }
        if offset_ns > 0 {
            clock::sleep_until(MonoTime(deadline.0 + offset_ns));
        }
        let out = plant.sensors(clock::now());
        if let Some(m) = out.imu {
            fan_out(
                port,
                counts,
                &[Dest::Acquisition],
                Envelope::RawImu(stamp(m)),
                false,
            );
        }
        if let Some(m) = out.emg {
            fan_out(
                port,
                counts,
                &[Dest::Acquisition],
                Envelope::RawEmg(stamp(m)),
                false,
            );
        }
        if let Some(m) = out.foot {
            fan_out(
                port,
                counts,
                &[Dest::Acquisition],
                Envelope::RawFoot(stamp(m)),
                false,
            );
        }
    }
    Ok(())
}

fn acquisition<P: Port>(
    cfg: &ExoConfig,
    port: &mut P,
    counts: &Counts,
    running: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    let mut acq = exo_acquisition::Acquisition::new(&cfg.acquisition)?;
    while running() {
        let Some(e) = port.recv() else { continue };
        let (imu, foot, emg) = match &e {
            Envelope::RawImu(m) => (Some(m), None, None),
            Envelope::RawFoot(m) => (None, Some(m), None),
            Envelope::RawEmg(m) => (None, None, Some(m)),
            _ => {
                unexpected(counts);
                continue;
            }
        };
        let out = acq.step(&exo_acquisition::Inputs { imu, foot, emg }, clock::now());
        if let Some(m) = out.imu {
            fan_out(
                port,
                counts,
                &[Dest::Fusion],
                Envelope::Imu(stamp(m)),
                false,
            );
        }
        if let Some(m) = out.foot {
            fan_out(
                port,
                counts,
                &[Dest::Fusion],
                Envelope::Foot(stamp(m)),
                false,
            );
        }
        if let Some(m) = out.emg {
            fan_out(
                port,
                counts,
                &[Dest::Synergy],
                Envelope::Emg(stamp(m)),
                false,
            );
        }
    }
    Ok(())
}

fn fusion<P: Port>(
    cfg: &ExoConfig,
    port: &mut P,
    counts: &Counts,
    running: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    let mut fusion = exo_fusion::Fusion::new(&cfg.fusion)?;
    while running() {
        let Some(imu) = trigger(port, counts, |e| match e {
            Envelope::Imu(m) => Some(m),
            _ => None,
        }) else {
            continue;
        };
        // Only what arrived since the last step, as the process's latest-value subscribers.
        let (mut js, mut foot) = (None, None);
        drain_side(port, counts, |e| match e {
            Envelope::State(s) => {
                js = Some(s);
                true
            }
            Envelope::Foot(f) => {
                foot = Some(f);
                true
            }
            _ => false,
        });
        let out = fusion.step(
            &exo_fusion::Inputs {
                imu: Some(&imu),
                joint_state: js.as_ref(),
                foot: foot.as_ref(),
            },
            clock::now(),
        );
        if let Some(b) = out.body {
            fan_out(
                port,
                counts,
                &[Dest::Cartesian],
                Envelope::Body(stamp(b)),
                false,
            );
        }
    }
    Ok(())
}

fn synergy<P: Port>(
    cfg: &ExoConfig,
    port: &mut P,
    counts: &Counts,
    running: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    let mut synergy = exo_synergy::Synergy::new(&cfg.synergy)?;
    while running() {
        let Some(e) = trigger(port, counts, |e| match e {
            Envelope::Emg(e) => Some(e),
            _ => None,
        }) else {
            continue;
        };
        let out = synergy.step(&exo_synergy::Inputs { emg: Some(&e) }, clock::now());
        if let Some(i) = out.intent {
            fan_out(
                port,
                counts,
                &[Dest::Cartesian],
                Envelope::Intent(stamp(i)),
                true,
            );
        }
    }
    Ok(())
}

fn cartesian<P: Port>(
    cfg: &ExoConfig,
    port: &mut P,
    counts: &Counts,
    running: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    let mut cart = exo_cartesian::Cartesian::new(&cfg.cartesian)?;
    let mut intent = None;
    while running() {
        let Some(b) = trigger(port, counts, |e| match e {
            Envelope::Body(b) => Some(b),
            _ => None,
        }) else {
            continue;
        };
        drain_side(port, counts, |e| match e {
            Envelope::Intent(i) => {
                intent = Some(i);
                true
            }
            _ => false,
        });
        let out = cart.step(
            &exo_cartesian::Inputs {
                body: Some(&b),
                intent: intent.as_ref(),
            },
            clock::now(),
        );
        if let Some(r) = out.reference {
            fan_out(
                port,
                counts,
                &[Dest::Joint],
                Envelope::Reference(stamp(r)),
                true,
            );
        }
        if let Some(t) = out.task {
            fan_out(port, counts, &[], Envelope::Task(stamp(t)), true);
        }
    }
    Ok(())
}

fn joint<P: Port>(
    cfg: &ExoConfig,
    port: &mut P,
    counts: &Counts,
    running: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    let mut joint = exo_joint::JointStage::new(&cfg.joint)?;
    let mut reference = None;
    while running() {
        let Some(s) = trigger(port, counts, |e| match e {
            Envelope::State(s) => Some(s),
            _ => None,
        }) else {
            continue;
        };
        drain_side(port, counts, |e| match e {
            Envelope::Reference(r) => {
                reference = Some(r);
                true
            }
            _ => false,
        });
        let out = joint.step(
            &exo_joint::Inputs {
                state: Some(&s),
                reference: reference.as_ref(),
                control: None,
            },
            clock::now(),
        );
        if let Some(c) = out.command {
            fan_out(
                port,
                counts,
                &[Dest::Plant],
                Envelope::Command(stamp(c)),
                true,
            );
        }
    }
    Ok(())
}

/// Mailboxes as bounded crossbeam channels: the stages as threads of one process.
pub struct ChannelPort {
    trigger: crossbeam::channel::Receiver<Envelope>,
    side: crossbeam::channel::Receiver<Envelope>,
    to_trigger: [crossbeam::channel::Sender<Envelope>; DESTS],
    to_side: [crossbeam::channel::Sender<Envelope>; DESTS],
}

impl ChannelPort {
    /// One port per destination (index = [`Dest`] code), each able to reach every mailbox;
    /// the monitor's is the last. `depth` messages per mailbox.
    pub fn mesh(depth: usize) -> Vec<ChannelPort> {
        let boxes = || -> (Vec<_>, Vec<_>) {
            (0..DESTS)
                .map(|_| crossbeam::channel::bounded::<Envelope>(depth))
                .unzip()
        };
        let (ttx, trx) = boxes();
        let (stx, srx) = boxes();
        trx.into_iter()
            .zip(srx)
            .map(|(trigger, side)| ChannelPort {
                trigger,
                side,
                to_trigger: core::array::from_fn(|i| ttx[i].clone()),
                to_side: core::array::from_fn(|i| stx[i].clone()),
            })
            .collect()
    }
}

impl Port for ChannelPort {
    fn recv(&mut self) -> Option<Envelope> {
        self.trigger.recv_timeout(POLL).ok()
    }
    fn try_side(&mut self) -> Option<Envelope> {
        self.side.try_recv().ok()
    }
    fn send(&mut self, to: Dest, e: &Envelope) -> Sent {
        let boxes = if wakes(to, e) {
            &self.to_trigger
        } else {
            &self.to_side
        };
        match boxes[to as usize].try_send(*e) {
            Ok(()) => Sent::Delivered,
            Err(crossbeam::channel::TrySendError::Full(_)) => Sent::Full,
            Err(crossbeam::channel::TrySendError::Disconnected(_)) => Sent::NoReceiver,
        }
    }
}

/// Mailboxes as Unix-domain datagram sockets, two files per destination in a directory
/// (`NAME.sock`, `NAME.side.sock`): the stages as processes. The trigger box blocks in the
/// kernel (a read timeout of [`POLL`]); the side box is read without waiting; sends never
/// block (a full receive queue is a drop).
pub struct UdsPort {
    trigger: std::os::unix::net::UnixDatagram,
    side: std::os::unix::net::UnixDatagram,
    tx: std::os::unix::net::UnixDatagram,
    paths: [std::path::PathBuf; DESTS],
    side_paths: [std::path::PathBuf; DESTS],
    buf: Box<[u8; MAX_ENCODED]>,
    out: Box<[u8; MAX_ENCODED]>,
    /// Datagrams that were not envelopes (counted, dropped).
    pub rejected: u64,
    /// The last decoding error.
    pub last_error: Option<DecodeError>,
}

impl UdsPort {
    /// The trigger socket's path of `d` in `dir` (its existence means `d` listens).
    pub fn path(dir: &std::path::Path, d: Dest) -> std::path::PathBuf {
        dir.join(format!("{}.sock", d.name()))
    }

    fn side_path(dir: &std::path::Path, d: Dest) -> std::path::PathBuf {
        dir.join(format!("{}.side.sock", d.name()))
    }

    /// Binds `me`'s mailboxes in `dir` (replacing stale socket files), the trigger last.
    pub fn bind(dir: &std::path::Path, me: Dest) -> std::io::Result<UdsPort> {
        let bind = |p: std::path::PathBuf| {
            let _ = std::fs::remove_file(&p);
            std::os::unix::net::UnixDatagram::bind(&p)
        };
        let side = bind(Self::side_path(dir, me))?;
        side.set_nonblocking(true)?;
        let trigger = bind(Self::path(dir, me))?;
        trigger.set_read_timeout(Some(POLL))?;
        let tx = std::os::unix::net::UnixDatagram::unbound()?;
        tx.set_nonblocking(true)?;
        Ok(UdsPort {
            trigger,
            side,
            tx,
            paths: core::array::from_fn(|i| Self::path(dir, Dest::ALL[i])),
            side_paths: core::array::from_fn(|i| Self::side_path(dir, Dest::ALL[i])),
            buf: Box::new([0; MAX_ENCODED]),
            out: Box::new([0; MAX_ENCODED]),
            rejected: 0,
            last_error: None,
        })
    }

    /// Removes `me`'s socket files from `dir`.
    pub fn unlink(dir: &std::path::Path, me: Dest) {
        let _ = std::fs::remove_file(Self::path(dir, me));
        let _ = std::fs::remove_file(Self::side_path(dir, me));
    }

    fn take(&mut self, n: std::io::Result<usize>) -> Option<Envelope> {
        let n = n.ok()?;
        match Envelope::decode(&self.buf[..n]) {
            Ok(e) => Some(e),
            Err(err) => {
                self.rejected += 1;
                self.last_error = Some(err);
                None
            }
        }
    }
}

impl Port for UdsPort {
    fn recv(&mut self) -> Option<Envelope> {
        let n = self.trigger.recv(&mut self.buf[..]);
        self.take(n)
    }
    fn try_side(&mut self) -> Option<Envelope> {
        // A rejected datagram must not end the drain early: try the next one.
        loop {
            let n = self.side.recv(&mut self.buf[..]);
            if n.is_err() {
                return None;
            }
            if let Some(e) = self.take(n) {
                return Some(e);
            }
        }
    }
    fn send(&mut self, to: Dest, e: &Envelope) -> Sent {
        let path = if wakes(to, e) {
            &self.paths[to as usize]
        } else {
            &self.side_paths[to as usize]
        };
        let bytes = e.encode(&mut self.out);
        match self.tx.send_to(bytes, path) {
            Ok(_) => Sent::Delivered,
            // No socket file, or one nobody has bound.
            Err(err)
                if matches!(
                    err.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                Sent::NoReceiver
            }
            // EAGAIN (the receive queue is full), or anything else the kernel refuses.
            Err(_) => Sent::Full,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_types::{Header, Stage};

    fn reference(seq: u64) -> JointReference {
        let mut r = JointReference::zeroed();
        r.header = Header::new(Stage::Cartesian, seq, 1000 + seq);
        r.velocity_radps[1] = -0.5;
        r
    }

    #[test]
    fn every_envelope_survives_encoding_and_bad_bytes_are_named() {
        let all = [
            Envelope::RawImu(RawImu::zeroed()),
            Envelope::RawFoot(RawFootLoad::zeroed()),
            Envelope::RawEmg(RawEmg::zeroed()),
            Envelope::Imu(ImuSample::zeroed()),
            Envelope::Foot(FootLoad::zeroed()),
            Envelope::Emg(EmgFrame::zeroed()),
            Envelope::Body(BodyState::zeroed()),
            Envelope::Intent(PatientIntent::zeroed()),
            Envelope::Reference(reference(3)),
            Envelope::Task(TaskState::zeroed()),
            Envelope::Command(JointCommand::zeroed()),
            Envelope::State(JointState::zeroed()),
        ];
        let mut buf = [0u8; MAX_ENCODED];
        let mut tags = std::collections::BTreeSet::new();
        for e in all {
            let bytes = e.encode(&mut buf).to_vec();
            assert!(tags.insert(bytes[0]), "tag {} used twice", bytes[0]);
            let back = Envelope::decode(&bytes).unwrap();
            assert_eq!(back.tag_and_bytes(), e.tag_and_bytes());
            // One byte short is a length error naming the tag.
            assert_eq!(
                Envelope::decode(&bytes[..bytes.len() - 1]).unwrap_err(),
                DecodeError::Length {
                    tag: bytes[0],
                    got: bytes.len() - 1 - TAG_BYTES
                }
            );
        }
        assert_eq!(
            Envelope::decode(&[9, 0, 0]).unwrap_err(),
            DecodeError::Short
        );
        let mut bad = Envelope::Reference(reference(1)).encode(&mut buf).to_vec();
        bad[0] = 200;
        assert_eq!(Envelope::decode(&bad).unwrap_err(), DecodeError::Tag(200));
        assert!(DecodeError::Tag(200).to_string().contains("200"));
    }

    #[test]
    fn random_bytes_never_panic_the_decoder() {
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut decoded = 0;
        for _ in 0..20_000 {
            let n = (next() % (MAX_ENCODED as u64 + 16)) as usize;
            let mut b: Vec<u8> = (0..n).map(|_| next() as u8).collect();
            if next() % 2 == 0 && n > 0 {
                b[0] = (next() % 14) as u8;
            }
            if Envelope::decode(&b).is_ok() {
                decoded += 1;
            }
        }
        // Only exact lengths decode; random lengths almost never hit one.
        assert!(decoded < 100, "{decoded}");
    }

    #[test]
    fn unix_socket_ports_deliver_in_order_and_count_garbage() {
        let dir = std::env::temp_dir().join(format!("exo-uds-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut joint = UdsPort::bind(&dir, Dest::Joint).unwrap();
        let mut cart = UdsPort::bind(&dir, Dest::Cartesian).unwrap();
        assert!(joint.try_side().is_none());
        // References wait in the joint stage's side box, in order; a joint state wakes it.
        for s in 1..=5 {
            assert_eq!(
                cart.send(Dest::Joint, &Envelope::Reference(reference(s))),
                Sent::Delivered
            );
        }
        let mut state = JointState::zeroed();
        state.header.seq = 42;
        assert_eq!(
            cart.send(Dest::Joint, &Envelope::State(state)),
            Sent::Delivered
        );
        assert!(matches!(joint.recv(), Some(Envelope::State(s)) if s.header.seq == 42));
        for s in 1..=5 {
            match joint.try_side() {
                Some(Envelope::Reference(r)) => assert_eq!(r.header.seq, s),
                other => panic!("{other:?}"),
            }
        }
        assert!(joint.try_side().is_none());
        // Garbage from anyone is counted, not delivered.
        let raw = std::os::unix::net::UnixDatagram::unbound().unwrap();
        raw.send_to(&[1, 2, 3], UdsPort::path(&dir, Dest::Joint))
            .unwrap();
        assert!(joint.recv().is_none());
        assert_eq!(joint.rejected, 1);
        assert_eq!(joint.last_error, Some(DecodeError::Short));
        // Nobody bound at the plant's path: no receiver (not a loss to a full mailbox).
        assert_eq!(
            cart.send(Dest::Plant, &Envelope::Command(JointCommand::zeroed())),
            Sent::NoReceiver
        );
        // A full receive queue is a loss: fill the joint's side box without reading it.
        let mut sent = 0;
        while cart.send(Dest::Joint, &Envelope::Reference(reference(7))) == Sent::Delivered {
            sent += 1;
            assert!(sent < 100_000, "the queue never filled");
        }
        assert_eq!(
            cart.send(Dest::Joint, &Envelope::Reference(reference(8))),
            Sent::Full
        );
        // A mailbox whose owner has gone (its socket file removed) has no receiver.
        drop(joint);
        UdsPort::unlink(&dir, Dest::Joint);
        assert_eq!(
            cart.send(Dest::Joint, &Envelope::Reference(reference(9))),
            Sent::NoReceiver
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn channel_ports_reach_every_mailbox() {
        let mut ports = ChannelPort::mesh(4);
        let (left, right) = ports.split_at_mut(Dest::Joint as usize);
        let cart = &mut left[Dest::Cartesian as usize];
        let joint = &mut right[0];
        assert_eq!(
            cart.send(Dest::Joint, &Envelope::Reference(reference(9))),
            Sent::Delivered
        );
        assert!(matches!(joint.try_side(), Some(Envelope::Reference(r)) if r.header.seq == 9));
        for s in 0..4 {
            assert_eq!(
                cart.send(Dest::Joint, &Envelope::Reference(reference(s))),
                Sent::Delivered
            );
        }
        // A full mailbox refuses: the loops count it as a drop.
        assert_eq!(
            cart.send(Dest::Joint, &Envelope::Reference(reference(5))),
            Sent::Full
        );
    }
}
