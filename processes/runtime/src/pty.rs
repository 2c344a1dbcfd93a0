//! Pseudo-terminals: the simulated plant writes its emulated serial devices (the FASTRAK) to the
//! master side, and the driver opens the slave side exactly as it would open `/dev/ttyUSB0`.

use std::ffi::CStr;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The master side of a pseudo-terminal, non-blocking, in raw mode.
#[derive(Debug)]
pub struct PtyMaster {
    fd: OwnedFd,
    slave: PathBuf,
    /// Held open so the master never reads EIO while no driver has the slave open; raw mode is
    /// set through it.
    _slave_fd: OwnedFd,
}

fn cvt(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(r)
    }
}

/// A read(2)/write(2) result on the non-blocking master: bytes moved, 0 for "would block".
fn nonblocking(r: isize) -> io::Result<usize> {
    if r >= 0 {
        return Ok(r as usize);
    }
    let e = io::Error::last_os_error();
    if e.kind() == io::ErrorKind::WouldBlock {
        Ok(0)
    } else {
        Err(e)
    }
}

impl PtyMaster {
    /// Opens a new pseudo-terminal pair; the slave is put in raw mode (no echo, no line
    /// discipline), as a serial device is.
    pub fn open() -> io::Result<Self> {
        // SAFETY: plain POSIX calls on a descriptor this function owns; ptsname_r writes at
        // most `buf.len()` bytes.
        unsafe {
            let m = cvt(libc::posix_openpt(
                libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
            ))?;
            let fd = OwnedFd::from_raw_fd(m);
            cvt(libc::grantpt(m))?;
            cvt(libc::unlockpt(m))?;
            let mut buf = [0 as libc::c_char; 128];
            let r = libc::ptsname_r(m, buf.as_mut_ptr(), buf.len());
            if r != 0 {
                return Err(io::Error::from_raw_os_error(r));
            }
            let slave = PathBuf::from(CStr::from_ptr(buf.as_ptr()).to_string_lossy().into_owned());
            let cpath = std::ffi::CString::new(slave.as_os_str().as_encoded_bytes())
                .map_err(|_| io::Error::other("slave path"))?;
            let s = cvt(libc::open(
                cpath.as_ptr(),
                libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
            ))?;
            let slave_fd = OwnedFd::from_raw_fd(s);
            let mut t: libc::termios = std::mem::zeroed();
            cvt(libc::tcgetattr(s, &mut t))?;
            libc::cfmakeraw(&mut t);
            cvt(libc::tcsetattr(s, libc::TCSANOW, &t))?;
            let fl = cvt(libc::fcntl(m, libc::F_GETFL))?;
            cvt(libc::fcntl(m, libc::F_SETFL, fl | libc::O_NONBLOCK))?;
            Ok(Self {
                fd,
                slave,
                _slave_fd: slave_fd,
            })
        }
    }

    /// The slave device's path (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave
    }

    /// Points `link` at the slave (replacing an older link atomically).
    pub fn link(&self, link: &Path) -> io::Result<()> {
        if let Some(dir) = link.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = link.with_extension("new");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&self.slave, &tmp)?;
        std::fs::rename(&tmp, link)
    }

    /// Writes what the line takes now; returns the bytes written (0 when the buffer is full).
    pub fn write(&self, bytes: &[u8]) -> io::Result<usize> {
        // SAFETY: writes from a valid slice to a descriptor this struct owns.
        nonblocking(unsafe { libc::write(self.fd.as_raw_fd(), bytes.as_ptr().cast(), bytes.len()) })
    }

    /// Reads what the host sent, waiting at most `timeout` (poll(2), no spinning).
    pub fn read(&self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let mut p = libc::pollfd {
            fd: self.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = timeout.as_millis().min(i32::MAX as u128) as libc::c_int;
        // SAFETY: one valid pollfd.
        let n = unsafe { libc::poll(&mut p, 1, ms) };
        if n <= 0 {
            return Ok(0);
        }
        // SAFETY: reads into a valid buffer from a descriptor this struct owns.
        nonblocking(unsafe { libc::read(self.fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) })
    }

    /// The raw descriptor (for a WaitSet or poll).
    pub fn raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    #[test]
    fn bytes_cross_the_pair_both_ways_unchanged() {
        let m = PtyMaster::open().unwrap();
        let mut s = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(m.slave_path())
            .unwrap();
        // Raw mode: CR, LF and control bytes pass untouched, nothing is echoed.
        let data: Vec<u8> = (0u8..=255).collect();
        let mut off = 0;
        while off < data.len() {
            off += m.write(&data[off..]).unwrap();
        }
        let mut got = vec![0u8; 256];
        s.read_exact(&mut got).unwrap();
        assert_eq!(got, data);
        s.write_all(b"c\rO1,2,11,1\r").unwrap();
        let mut buf = [0u8; 64];
        let n = m.read(&mut buf, Duration::from_millis(500)).unwrap();
        assert_eq!(&buf[..n], b"c\rO1,2,11,1\r");
        assert_eq!(m.read(&mut buf, Duration::from_millis(10)).unwrap(), 0);
        let dir = std::env::temp_dir().join(format!("exo-pty-{}", std::process::id()));
        let link = dir.join("fastrak");
        m.link(&link).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), m.slave_path());
        m.link(&link).unwrap();
        let _ = std::fs::remove_dir_all(dir);
    }
}
