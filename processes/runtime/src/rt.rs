//! Real-time settings: SCHED_FIFO, mlockall and CPU affinity, applied when permitted and
//! reported when not. None is ever required to run.

use crate::config::RealTime;
use exo_types::rt;

/// What [`apply`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RtReport {
    /// Bits of [`exo_types::rt`] that were applied.
    pub applied: u16,
    /// One line per setting that was asked for but refused.
    pub refused: Vec<String>,
}

/// Applies the settings configured for `stage`.
pub fn apply(cfg: &RealTime, stage: &str) -> RtReport {
    let mut rep = RtReport::default();
    if cfg.mlockall {
        // SAFETY: plain syscall with constant flags.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            rep.applied |= rt::MLOCKALL;
        } else {
            rep.refused
                .push(format!("mlockall: {}", std::io::Error::last_os_error()));
        }
    }
    if let Some(cpus) = cfg.cpus.get(stage) {
        // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET writes inside it for cpu < 1024.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            for &c in cpus.iter().filter(|c| **c < 1024) {
                libc::CPU_SET(c, &mut set);
            }
            libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc == 0 {
            rep.applied |= rt::AFFINITY;
        } else {
            rep.refused.push(format!(
                "affinity {cpus:?}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    if let Some(&prio) = cfg.fifo_priority.get(stage) {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: valid param pointer for the calling process.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            rep.applied |= rt::SCHED_FIFO;
        } else {
            rep.refused.push(format!(
                "SCHED_FIFO {prio}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    rep
}

/// Sets the calling helper thread's scheduling (threads inherit their creator's policy): SCHED_FIFO
/// at `priority`, or the ordinary scheduler for `None`. A helper of a real-time process must
/// run below its loop, so it never preempts it. Returns whether the setting was applied.
pub fn helper_thread(priority: Option<i32>) -> bool {
    let (policy, prio) = match priority {
        Some(p) => (libc::SCHED_FIFO, p),
        None => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: plain syscall on the calling thread (tid 0) with a valid param pointer.
    unsafe { libc::sched_setscheduler(0, policy, &param) == 0 }
}
