//! Child processes and signals: what the supervisor and the benchmark need of the operating
//! system to start, stop and watch processes. The `unsafe` system calls live here, so no other
//! crate of the project needs any.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};

/// A child that could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot start {exe} {args}: {source}")]
pub struct ProcessError {
    /// The executable.
    pub exe: String,
    /// Its arguments.
    pub args: String,
    /// The operating system's error.
    pub source: std::io::Error,
}

/// Starts `exe args…` in a process group of its own (a Ctrl-C on the terminal reaches only
/// the caller, which then stops its children in order), standard input closed, with an extra
/// environment variable if given.
pub fn spawn_in_own_group(
    exe: &Path,
    args: &[String],
    env: Option<(&str, &str)>,
) -> Result<Child, ProcessError> {
    spawn_with(exe, args, env, Stdio::inherit())
}

/// [`spawn_in_own_group`] with standard output captured (the child reports on it).
pub fn spawn_piped(exe: &Path, args: &[String]) -> Result<Child, ProcessError> {
    spawn_with(exe, args, None, Stdio::piped())
}

/// [`spawn_in_own_group`] with standard output discarded.
pub fn spawn_quiet(exe: &Path, args: &[String]) -> Result<Child, ProcessError> {
    spawn_with(exe, args, None, Stdio::null())
}

fn spawn_with(
    exe: &Path,
    args: &[String],
    env: Option<(&str, &str)>,
    stdout: Stdio,
) -> Result<Child, ProcessError> {
    let mut cmd = Command::new(exe);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(stdout)
        .process_group(0);
    if let Some((k, v)) = env {
        cmd.env(k, v);
    }
    cmd.spawn().map_err(|source| ProcessError {
        exe: exe.display().to_string(),
        args: args.join(" "),
        source,
    })
}

/// Sends `sig` to `pid` (a stale pid only yields ESRCH, ignored).
pub fn signal(pid: u32, sig: i32) {
    let Ok(pid) = i32::try_from(pid) else {
        return;
    };
    // SAFETY: plain syscall with integer arguments; no memory is shared.
    unsafe {
        libc::kill(pid, sig);
    }
}

/// Whether process `pid` exists (signal 0: nothing is sent; a process of another user counts).
pub fn is_alive(pid: u32) -> bool {
    let Ok(pid) = i32::try_from(pid) else {
        return false;
    };
    // SAFETY: plain syscall with integer arguments; signal 0 only checks that it exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Asks the kernel to send this process SIGTERM when its parent dies (a child of the
/// benchmark must not outlive it).
pub fn die_with_parent() {
    // SAFETY: plain prctl with integer arguments.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
}

/// How a child ended, in words: `exited with status N`, `killed by signal N`.
pub fn describe_exit(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "ended".to_string(),
    }
}

/// CPU time (user + system) a process has used so far, s (from `/proc/PID/stat`); `None`
/// when the process is gone or the file unreadable.
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name is in parentheses and may contain spaces: split after the last ')'.
    let rest = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After ')': state is field 3 of the full line, so utime (14) and stime (15) are at 11, 12.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let tck = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (tck > 0).then(|| (utime + stime) / tck as f64)
}

/// The process name a stage process gives itself (`/proc/PID/comm`, what `top` and `ps -o comm`
/// show): `exo-` and the stage (at most 15 bytes, the kernel's limit).
pub fn stage_process_name(stage: exo_types::Stage) -> String {
    let mut n = format!("exo-{}", stage.lower());
    n.truncate(15);
    n
}

/// Names the calling process (its main thread) `name` (at most 15 bytes are kept).
pub fn set_process_name(name: &str) -> bool {
    let mut buf = [0u8; 16];
    let n = name.len().min(15);
    buf[..n].copy_from_slice(&name.as_bytes()[..n]);
    // SAFETY: PR_SET_NAME reads a NUL-terminated string of at most 16 bytes from a valid buffer.
    unsafe { libc::prctl(libc::PR_SET_NAME, buf.as_ptr() as libc::c_ulong, 0, 0, 0) == 0 }
}

/// The pid of `parent`'s child process running `stage`, found from `/proc/PID/stat` alone (the
/// name and the parent pid). Reading another process's `/proc/PID/cmdline`, `environ` or
/// `maps` takes that process's memory-map lock; a reader preempted while holding it stalls
/// every page fault and mapping of a real-time stage behind it, so the bench and the tests
/// never read those of a running chain.
pub fn stage_child(parent: u32, stage: exo_types::Stage) -> Option<u32> {
    let want = stage_process_name(stage);
    std::fs::read_dir("/proc")
        .ok()?
        .filter_map(|e| e.ok())
        .find_map(|e| {
            let pid: u32 = e.file_name().to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            let (name, ppid) = parse_stat(&stat)?;
            (ppid == parent && name == want).then_some(pid)
        })
}

/// The name and the parent pid from a `/proc/PID/stat` line (`pid (name) state ppid …`; the
/// name may hold spaces and parentheses, so it ends at the last `)`).
fn parse_stat(stat: &str) -> Option<(&str, u32)> {
    let open = stat.find('(')?;
    let close = stat.rfind(')')?;
    let name = stat.get(open + 1..close)?;
    let mut rest = stat.get(close + 1..)?.split_ascii_whitespace();
    let _state = rest.next()?;
    Some((name, rest.next()?.parse().ok()?))
}

#[cfg(test)]
#[allow(clippy::disallowed_methods)] // the test waits for its child with a plain sleep
mod tests {
    use super::*;

    #[test]
    fn stat_lines_give_the_name_and_the_parent_even_with_odd_names() {
        assert_eq!(
            parse_stat("4242 (exo-joint) S 4200 4200 1 0 -1"),
            Some(("exo-joint", 4200))
        );
        assert_eq!(parse_stat("7 (a) b (c) R 1 7 7 0"), Some(("a) b (c", 1)));
        assert_eq!(parse_stat("garbage"), None);
        assert_eq!(parse_stat("1 (x) S notanumber"), None);
    }

    #[test]
    fn names_fit_the_kernels_limit() {
        for s in [
            exo_types::Stage::Acquisition,
            exo_types::Stage::Joint,
            exo_types::Stage::Cartesian,
        ] {
            let n = stage_process_name(s);
            assert!(n.len() <= 15 && n.starts_with("exo-"), "{n}");
        }
        assert_eq!(
            stage_process_name(exo_types::Stage::Acquisition),
            "exo-acquisition"
        );
    }

    #[test]
    fn a_stage_child_is_found_by_name_and_parent_and_no_other() {
        // A child whose name is a stage's: `sleep` copied as `exo-joint` (a process's name is
        // its executable's file name until it sets one).
        let dir = std::env::temp_dir().join(format!("exo-children-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let exe = dir.join("exo-joint");
        std::fs::copy("/bin/sleep", &exe).unwrap();
        let mut child = Command::new(&exe).arg("5").spawn().unwrap();
        let me = std::process::id();
        let mut found = None;
        for _ in 0..200 {
            found = stage_child(me, exo_types::Stage::Joint);
            if found.is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(found, Some(child.id()));
        assert_eq!(stage_child(me, exo_types::Stage::Plant), None);
        assert_eq!(stage_child(me + 1, exo_types::Stage::Joint), None);
        let _ = child.kill();
        let _ = child.wait();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
