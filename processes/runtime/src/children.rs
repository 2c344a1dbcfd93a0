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
