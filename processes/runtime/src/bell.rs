//! Doorbells: the futex wake-up (`[runtime] wake = "futex"`).
//!
//! One shared-memory segment per domain (`/dev/shm/exo-bells_<domain>`, 5 KiB) holds a
//! doorbell per waiting party (a stage's loop, a 1 kHz stage's input relay, a tool) and, per
//! topic, the set of parties its messages wake. A doorbell is a 32-bit counter that a
//! publisher increments after sending, then `FUTEX_WAKE`s if the party is asleep on it; the
//! party sleeps in `FUTEX_WAIT_BITSET` with an absolute CLOCK_MONOTONIC deadline, so the
//! stage's input deadline and shutdown poll are kernel timeouts, not polling. A party waits on
//! one word whatever the number of its inputs: one system call to sleep, one to be woken,
//! where iceoryx2's default event costs a Unix datagram per listener and an epoll WaitSet.
//!
//! Why not iceoryx2's own `SemaphoreShmCountingBitSet` event (iceoryx2-cal 0.10): its timed
//! wait on a monotonic clock is an adaptive spin/yield/sleep poll of `try_wait`, not a kernel
//! timeout (issue 20 measured its p99 at 2.96 ms), and only its untimed wait sleeps in the
//! kernel, so a stage's deadline would need a second thread to ring it; a futex word gives
//! both in one call and relies on nothing inside iceoryx2.
//!
//! What survives a crash: nothing here is a lock. A party killed while asleep leaves its
//! `waiters` count above zero, which only makes publishers issue a `FUTEX_WAKE` nobody needs
//! until the party's restart resets it; a killed publisher leaves a counter that was or was
//! not incremented, both valid. A restarted party re-registers (idempotent) and starts from the
//! counter's current value, so it never waits for a ring that already happened.
//!
//! Every process of a domain must wake the same way: the segment records the mode of its
//! creator, and [`Bells::open`] refuses another one by name (a mix would leave a stage asleep
//! until its deadline on every message).

use crate::clock;
use exo_types::runtime::WakeMode;
use exo_types::{MonoTime, Stage, topology::Topic};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Number of doorbells in a domain (bit i of a topic's mask rings doorbell i).
pub const PARTIES: usize = 64;
/// Number of topic entries: the chain's topics by their index in [`Topic::ALL`], other names
/// (tests, the bench's ping) hashed into the upper half.
pub const TOPIC_SLOTS: usize = 128;
/// First doorbell handed out to tools and test parties ([`Party::Other`]).
const FIRST_OTHER: usize = 16;
const MAGIC: u32 = 0xB311_0000;
const LAYOUT_VERSION: u32 = 1;

/// Who waits on a doorbell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Party {
    /// A stage's loop (one per stage and domain: the doorbell of its stage code).
    Stage(Stage),
    /// The input relay thread of a 1 kHz stage (woken by the inputs kept off its loop).
    Relay(Stage),
    /// Anyone else (a tool, the bench's raw-hop peer, a test): a free doorbell is claimed.
    Other,
}

/// A doorbell could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BellError {
    /// The segment could not be created, sized or mapped.
    #[error("doorbells {path}: {what}: {source}")]
    Io {
        /// The segment's file.
        path: String,
        /// What failed.
        what: &'static str,
        /// The system's error.
        source: std::io::Error,
    },
    /// The domain's processes were started with different `[runtime] wake` settings.
    #[error(
        "domain {domain}: this process wakes by {ours:?} but the domain's processes by {theirs}: \
         every process of a domain must use the same [runtime] wake (start them from one configuration)"
    )]
    ModeMismatch {
        /// The domain.
        domain: String,
        /// This process's mode.
        ours: WakeMode,
        /// The mode recorded in the segment.
        theirs: String,
    },
    /// Every doorbell of the domain is claimed by a live process.
    #[error("domain {0}: all {PARTIES} doorbells are in use by live processes")]
    Full(String),
}

/// One doorbell: a futex word and what a ring stamps (one cache line).
#[repr(C, align(64))]
struct Slot {
    /// Incremented by every ring; the futex word.
    seq: AtomicU32,
    /// Threads asleep (or about to sleep) on `seq`.
    waiters: AtomicU32,
    /// Process that claimed it (0: free).
    owner_pid: AtomicU32,
    _reserved: u32,
    /// CLOCK_MONOTONIC time of the latest ring, ns (after the message was sent).
    rung_ns: AtomicU64,
    _pad: [u64; 5],
}

/// The segment's layout (shared by every process of the domain; zero-filled when created).
#[repr(C)]
struct Segment {
    /// `MAGIC | LAYOUT_VERSION << 8 | mode`, written once by the first opener.
    magic: AtomicU32,
    _reserved: [u32; 15],
    /// Per topic entry, the doorbells its messages ring.
    masks: [AtomicU64; TOPIC_SLOTS],
    slots: [Slot; PARTIES],
}

const _: () = assert!(core::mem::size_of::<Segment>() == 64 + 8 * TOPIC_SLOTS + 64 * PARTIES);

fn mode_code(m: WakeMode) -> u32 {
    match m {
        WakeMode::Socket => 1,
        WakeMode::Futex => 2,
    }
}

fn mode_of(code: u32) -> Option<WakeMode> {
    [WakeMode::Socket, WakeMode::Futex]
        .into_iter()
        .find(|m| mode_code(*m) == code)
}

/// The entry of a topic name in the masks.
pub fn topic_slot(topic: &str) -> usize {
    if let Some(i) = Topic::ALL.iter().position(|t| t.name() == topic) {
        return i;
    }
    // FNV-1a; a collision between two non-chain topics only costs a spurious wake-up.
    let mut h: u32 = 0x811c_9dc5;
    for b in topic.bytes() {
        h = (h ^ u32::from(b)).wrapping_mul(0x0100_0193);
    }
    TOPIC_SLOTS / 2 + (h as usize) % (TOPIC_SLOTS / 2)
}

/// A domain's doorbells, mapped into this process.
pub struct Bells {
    seg: core::ptr::NonNull<Segment>,
    domain: String,
    mode: WakeMode,
}

// SAFETY: the segment is only accessed through atomics; the mapping lives as long as `Bells`.
unsafe impl Send for Bells {}
// SAFETY: as above.
unsafe impl Sync for Bells {}

/// The segment's file for `domain`.
pub fn segment_path(domain: &str) -> PathBuf {
    PathBuf::from(format!("/dev/shm/exo-bells_{domain}"))
}

impl Bells {
    /// Opens (or creates) the doorbells of `domain`; with `mode`, refuses a domain whose
    /// processes wake otherwise; without, adopts the domain's mode (socket if it is new).
    pub fn open(domain: &str, mode: Option<WakeMode>) -> Result<Self, BellError> {
        let path = segment_path(domain);
        let io = |what, source| BellError::Io {
            path: path.display().to_string(),
            what,
            source,
        };
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| io("cannot open or create", e))?;
        let size = core::mem::size_of::<Segment>();
        let len = file.metadata().map_err(|e| io("cannot stat", e))?.len();
        if len < size as u64 {
            // Zero-fills: every counter starts at 0 and the magic word unset.
            file.set_len(size as u64)
                .map_err(|e| io("cannot size", e))?;
        }
        use std::os::fd::AsRawFd;
        // SAFETY: a shared read-write mapping of a file at least `size` bytes long; the
        // pointer is checked against MAP_FAILED and unmapped in `Drop`.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                size,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io("cannot map", std::io::Error::last_os_error()));
        }
        let seg = core::ptr::NonNull::new(p.cast::<Segment>())
            .ok_or_else(|| io("cannot map", std::io::Error::other("null mapping")))?;
        let mut bells = Self {
            seg,
            domain: domain.to_string(),
            mode: mode.unwrap_or_default(),
        };
        let want = MAGIC | LAYOUT_VERSION << 8 | mode_code(bells.mode);
        let magic = &bells.segment().magic;
        if let Err(found) = magic.compare_exchange(0, want, Ordering::SeqCst, Ordering::SeqCst) {
            let theirs = (found & 0xFFFF_FF00 == want & 0xFFFF_FF00)
                .then(|| mode_of(found & 0xFF))
                .flatten();
            match theirs {
                Some(m) if m == bells.mode => {}
                // A process that states no mode (a tool) takes the domain's.
                Some(m) if mode.is_none() => bells.mode = m,
                _ => {
                    return Err(BellError::ModeMismatch {
                        domain: domain.to_string(),
                        ours: bells.mode,
                        theirs: theirs.map_or_else(
                            || format!("a segment of another layout (magic {found:#x})"),
                            |m| format!("{m:?}"),
                        ),
                    });
                }
            }
        }
        Ok(bells)
    }

    fn segment(&self) -> &Segment {
        // SAFETY: mapped for our lifetime, and only read and written through atomics.
        unsafe { self.seg.as_ref() }
    }

    /// How the domain's processes wake.
    pub fn mode(&self) -> WakeMode {
        self.mode
    }

    /// Claims the doorbell of `party`: a stage's or relay's own one, or a free one (a slot
    /// whose owner died is free). Its registrations from an earlier owner are cleared.
    pub fn doorbell(self: &Arc<Self>, party: Party) -> Result<Doorbell, BellError> {
        let pid = std::process::id();
        let s = self.segment();
        let index = match party {
            Party::Stage(st) => usize::from(st as u8) % (FIRST_OTHER / 2),
            Party::Relay(st) => FIRST_OTHER / 2 + usize::from(st as u8) % (FIRST_OTHER / 2),
            Party::Other => (FIRST_OTHER..PARTIES)
                .find(|&i| {
                    let owner = s.slots[i].owner_pid.load(Ordering::SeqCst);
                    (owner == 0 || !crate::children::is_alive(owner))
                        && s.slots[i]
                            .owner_pid
                            .compare_exchange(owner, pid, Ordering::SeqCst, Ordering::SeqCst)
                            .is_ok()
                })
                .ok_or_else(|| BellError::Full(self.domain.clone()))?,
        };
        let slot = &s.slots[index];
        slot.owner_pid.store(pid, Ordering::SeqCst);
        // The earlier owner is gone (one process per stage): nobody sleeps here now.
        slot.waiters.store(0, Ordering::SeqCst);
        self.unregister(index);
        Ok(Doorbell {
            bells: Arc::clone(self),
            index,
        })
    }

    /// Doorbell `index` rung by no topic any more.
    fn unregister(&self, index: usize) {
        let bit = 1u64 << index;
        for m in &self.segment().masks {
            m.fetch_and(!bit, Ordering::SeqCst);
        }
    }

    /// A ringer for `topic`: what its publishers call after each send.
    pub fn ringer(self: &Arc<Self>, topic: &str) -> Ringer {
        Ringer {
            bells: Arc::clone(self),
            topic: topic_slot(topic),
        }
    }
}

impl Drop for Bells {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `open`, of this size; nothing refers to it any more
        // (doorbells and ringers hold an `Arc`).
        unsafe {
            libc::munmap(self.seg.as_ptr().cast(), core::mem::size_of::<Segment>());
        }
    }
}

/// Rings the doorbells a topic's messages wake.
#[derive(Clone)]
pub struct Ringer {
    bells: Arc<Bells>,
    topic: usize,
}

impl Ringer {
    /// Rings every party registered for the topic (call after the message is sent); returns
    /// how many were rung. A party that is not asleep costs no system call.
    pub fn ring(&self) -> u32 {
        let s = self.bells.segment();
        let mut mask = s.masks[self.topic].load(Ordering::SeqCst);
        if mask == 0 {
            return 0;
        }
        let mut n = 0;
        let now = clock::now().0;
        while mask != 0 {
            let i = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            let slot = &s.slots[i];
            slot.rung_ns.store(now, Ordering::Relaxed);
            slot.seq.fetch_add(1, Ordering::SeqCst);
            // Paired with the waiter's increment of `waiters` before it reads `seq`: either it
            // sees the new count and does not sleep, or we see it and wake it.
            if slot.waiters.load(Ordering::SeqCst) > 0 {
                futex_wake(&slot.seq);
            }
            n += 1;
        }
        n
    }
}

/// A party's doorbell: register the topics that wake it, then wait.
pub struct Doorbell {
    bells: Arc<Bells>,
    index: usize,
}

/// Why [`Doorbell::wait_until`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rung {
    /// The counter moved past the value waited on (to this value).
    Rung(u32),
    /// The deadline passed first.
    Timeout,
}

impl Doorbell {
    fn slot(&self) -> &Slot {
        &self.bells.segment().slots[self.index]
    }

    /// Its index in the domain (bit of the topic masks).
    pub fn index(&self) -> usize {
        self.index
    }

    /// Messages on `topic` ring this doorbell from now on.
    pub fn listen(&self, topic: &str) {
        self.bells.segment().masks[topic_slot(topic)].fetch_or(1 << self.index, Ordering::SeqCst);
    }

    /// The counter now: wait on this value to sleep until the next ring.
    pub fn seq(&self) -> u32 {
        self.slot().seq.load(Ordering::SeqCst)
    }

    /// When the latest ring happened (CLOCK_MONOTONIC ns; 0 before the first).
    pub fn rung_ns(&self) -> u64 {
        self.slot().rung_ns.load(Ordering::Relaxed)
    }

    /// Sleeps until the counter differs from `seen` or `deadline` passes (absolute, on the
    /// monotonic clock); a signal ends the wait early and reports [`Rung::Timeout`] if the
    /// counter did not move, so the caller's loop checks its stop flag.
    pub fn wait_until(&self, seen: u32, deadline: MonoTime) -> Rung {
        let slot = self.slot();
        slot.waiters.fetch_add(1, Ordering::SeqCst);
        let mut now = slot.seq.load(Ordering::SeqCst);
        if now == seen {
            futex_wait_until(&slot.seq, seen, deadline);
            now = slot.seq.load(Ordering::SeqCst);
        }
        slot.waiters.fetch_sub(1, Ordering::SeqCst);
        if now == seen {
            Rung::Timeout
        } else {
            Rung::Rung(now)
        }
    }

    /// Whether the counter differs from `seen` (the polling wait: no system call).
    pub fn poll(&self, seen: u32) -> Option<u32> {
        let now = self.slot().seq.load(Ordering::Acquire);
        (now != seen).then_some(now)
    }
}

impl Drop for Doorbell {
    fn drop(&mut self) {
        self.bells.unregister(self.index);
        let _ = self.slot().owner_pid.compare_exchange(
            std::process::id(),
            0,
            Ordering::SeqCst,
            Ordering::SeqCst,
        );
    }
}

fn futex_wake(word: &AtomicU32) {
    // SAFETY: FUTEX_WAKE on a valid, aligned u32 in a shared mapping (not FUTEX_PRIVATE:
    // other processes wait on it); no other memory is touched.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            i32::MAX,
            core::ptr::null::<libc::timespec>(),
        );
    }
}

fn futex_wait_until(word: &AtomicU32, seen: u32, deadline: MonoTime) {
    let ts = libc::timespec {
        tv_sec: (deadline.0 / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline.0 % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: FUTEX_WAIT_BITSET with an absolute CLOCK_MONOTONIC timeout (no
    // FUTEX_CLOCK_REALTIME) on a valid, aligned u32 in a shared mapping; it returns at once
    // if the word no longer holds `seen` (EAGAIN), on a wake, a signal (EINTR) or the timeout.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT_BITSET,
            seen,
            &ts as *const libc::timespec,
            core::ptr::null::<u32>(),
            libc::FUTEX_BITSET_MATCH_ANY,
        );
    }
}

/// The doorbells of the domains this process has opened (one mapping per domain).
static OPEN: Mutex<Vec<(String, Arc<Bells>)>> = Mutex::new(Vec::new());

/// The doorbells of `domain` for this process: opened once, with `mode` checked against the
/// domain's (see [`Bells::open`]); later calls return the same mapping, and a call with a
/// mode other than the one this process opened it with is refused.
pub fn for_domain(domain: &str, mode: Option<WakeMode>) -> Result<Arc<Bells>, BellError> {
    let mut open = OPEN.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((_, b)) = open.iter().find(|(d, _)| d == domain) {
        if let Some(m) = mode.filter(|m| *m != b.mode) {
            return Err(BellError::ModeMismatch {
                domain: domain.to_string(),
                ours: m,
                theirs: format!("{:?}", b.mode),
            });
        }
        return Ok(Arc::clone(b));
    }
    let b = Arc::new(Bells::open(domain, mode)?);
    open.push((domain.to_string(), Arc::clone(&b)));
    Ok(b)
}

/// Forgets this process's mapping of `domain` (after its segment was removed), so a later
/// run in a domain of the same name opens a fresh one.
pub fn forget(domain: &str) {
    let mut open = OPEN.lock().unwrap_or_else(|p| p.into_inner());
    open.retain(|(d, _)| d != domain);
}

#[cfg(test)]
mod tests;
