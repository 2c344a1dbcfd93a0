//! An SLCAN adapter's side of the conversation (devices.md §3), for the emulators: it answers
//! each host command as its personality does (a Lawicel CANUSB acknowledges every command, a
//! CANable's firmware answers nothing but its version) and says which frames go on the bus.
//! The protocol itself (lines, commands, replies) is `exo_devices::slcan`; the serving loop
//! over a pseudo-terminal is [`crate::slcan`].

use exo_devices::can::{CanId, Frame};
use exo_devices::slcan::{Command, LineError, Personality, Reply, bitrate_bps};

/// An adapter's side of the conversation, for an emulator: it answers each command as the
/// personality does and says which frames go on the bus.
#[derive(Clone, Debug, Default)]
pub struct Adapter {
    /// Its personality.
    pub personality: Personality,
    /// The bitrate code set (`Sn`), if any.
    pub bitrate: Option<u8>,
    /// Whether the channel is open (and listen-only).
    pub open: Option<bool>,
    /// Whether received frames carry a timestamp.
    pub timestamps: bool,
}

/// What an [`Adapter`] does with one command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Answer {
    /// The reply to send (none: the CANable acknowledges nothing).
    pub reply: Option<Reply>,
    /// A frame to put on the bus.
    pub transmit: Option<Frame>,
}

impl Adapter {
    /// An adapter of `personality`, closed, no bitrate set.
    pub fn new(personality: Personality) -> Self {
        Self {
            personality,
            ..Self::default()
        }
    }

    fn ack(&self, ok: bool) -> Option<Reply> {
        match self.personality {
            Personality::Canable => None,
            Personality::Lawicel => Some(if ok { Reply::Ok } else { Reply::Error }),
        }
    }

    /// Answers one line the host sent (a line that does not parse is refused with a BEL by
    /// Lawicel, ignored by the CANable).
    pub fn handle(&mut self, line: Result<Command, LineError>) -> Answer {
        let none = Answer {
            reply: None,
            transmit: None,
        };
        let reply = |r: Option<Reply>| Answer {
            reply: r,
            transmit: None,
        };
        let lawicel = self.personality == Personality::Lawicel;
        let Ok(cmd) = line else {
            return reply(self.ack(false));
        };
        match cmd {
            // A bare CR is python-can's empty FD-bitrate line: accepted.
            Command::Empty => reply(self.ack(true)),
            Command::Bitrate(c) => {
                let ok = self.open.is_none() && bitrate_bps(c, self.personality).is_some();
                if ok {
                    self.bitrate = Some(c);
                }
                reply(self.ack(ok))
            }
            Command::Btr(..) if !lawicel => none,
            Command::Btr(..) => reply(self.ack(self.open.is_none())),
            Command::Open | Command::ListenOnly => {
                let ok = self.open.is_none() && self.bitrate.is_some();
                if ok {
                    self.open = Some(cmd == Command::ListenOnly);
                }
                reply(self.ack(ok))
            }
            Command::Close => {
                let ok = self.open.is_some();
                self.open = None;
                reply(self.ack(ok))
            }
            Command::Transmit(f) => match self.open {
                Some(false) => Answer {
                    reply: lawicel.then_some(Reply::Transmitted {
                        extended: matches!(f.id, CanId::Extended(_)),
                    }),
                    transmit: Some(f),
                },
                _ => reply(self.ack(false)),
            },
            Command::Status if lawicel => reply(Some(Reply::Status(0))),
            Command::Version => {
                let v: &[u8] = if lawicel { b"1013" } else { b"exo-emulator" };
                reply(Some(Reply::version(v)))
            }
            Command::Serial if lawicel => reply(Some(Reply::serial(b"EXO1"))),
            Command::Timestamps(on) if lawicel => {
                let ok = self.open.is_none();
                if ok {
                    self.timestamps = on;
                }
                reply(self.ack(ok))
            }
            Command::AcceptanceCode(_) | Command::AcceptanceMask(_) if lawicel => {
                reply(self.ack(self.open.is_none()))
            }
            // What the CANable's firmware does not know: no answer.
            Command::Status
            | Command::Serial
            | Command::Timestamps(_)
            | Command::AcceptanceCode(_)
            | Command::AcceptanceMask(_) => none,
        }
    }

    /// The line a frame received from the bus is handed to the host as, at `now_ms` on the
    /// adapter's clock (only if the channel is open).
    pub fn received(&self, frame: &Frame, now_ms: u64) -> Option<Reply> {
        self.open.map(|_| Reply::Frame {
            frame: *frame,
            timestamp_ms: self.timestamps.then_some((now_ms % 60_000) as u16),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_devices::slcan::{Line, LineSplitter, MAX_LINE};

    fn std_frame(id: u16, data: &[u8]) -> Frame {
        Frame::data(CanId::standard(id).unwrap(), data).unwrap()
    }

    /// python-can's `slcanBus` opening with a bitrate (devices.md §3.2): `C`, `S6`, an empty
    /// line, `O`, then `O` again.
    const PYTHON_CAN_OPEN: &[u8] = b"C\rS6\r\rO\rO\r";

    fn converse(a: &mut Adapter, host: &[u8]) -> Vec<Answer> {
        let mut s = LineSplitter::default();
        let mut out = Vec::new();
        s.push(host, &mut |l| {
            if let Line::Text(t) = l {
                out.push(a.handle(Command::parse(t)));
            }
        });
        out
    }

    #[test]
    fn a_lawicel_adapter_acknowledges_python_cans_opening_and_refuses_the_repeated_open() {
        let mut a = Adapter::new(Personality::Lawicel);
        let r: Vec<_> = converse(&mut a, PYTHON_CAN_OPEN)
            .iter()
            .map(|x| x.reply)
            .collect();
        // Closing a closed channel is refused; the second O is refused (already open), and the
        // channel stays open: the sequence is tolerated.
        assert_eq!(
            r,
            [
                Some(Reply::Error),
                Some(Reply::Ok),
                Some(Reply::Ok),
                Some(Reply::Ok),
                Some(Reply::Error)
            ]
        );
        assert_eq!((a.open, a.bitrate), (Some(false), Some(6)));
        // Transmitting goes on the bus, acknowledged `z`/`Z`.
        let f = std_frame(0x601, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0]);
        let mut out = [0u8; MAX_LINE];
        let n = Command::Transmit(f).encode(&mut out);
        let ans = converse(&mut a, &out[..n]);
        assert_eq!(ans[0].transmit, Some(f));
        assert_eq!(ans[0].reply, Some(Reply::Transmitted { extended: false }));
        // A frame from the bus, with the adapter's clock when timestamps were on before opening.
        assert!(a.received(&f, 61_000).is_some_and(|r| r
            == Reply::Frame {
                frame: f,
                timestamp_ms: None
            }));
        converse(&mut a, b"C\rZ1\rO\r");
        assert_eq!(
            a.received(&f, 61_000),
            Some(Reply::Frame {
                frame: f,
                timestamp_ms: Some(1_000)
            })
        );
        // A bitrate change while open, and a malformed line, are refused.
        let r = converse(&mut a, b"S4\rt9\r");
        assert_eq!(r[0].reply, Some(Reply::Error));
        assert_eq!(r[1].reply, Some(Reply::Error));
    }

    #[test]
    fn a_canable_adapter_answers_nothing_but_its_version_and_still_opens() {
        let mut a = Adapter::new(Personality::Canable);
        let r = converse(&mut a, PYTHON_CAN_OPEN);
        assert!(r.iter().all(|x| x.reply.is_none()), "{r:?}");
        assert_eq!(a.open, Some(false));
        // Transmitting while listen-only is refused (silently here).
        converse(&mut a, b"C\rL\r");
        let f = std_frame(0x80, &[]);
        let mut out = [0u8; MAX_LINE];
        let n = Command::Transmit(f).encode(&mut out);
        let ans = converse(&mut a, &out[..n]);
        assert_eq!(ans[0].transmit, None);
        let v = converse(&mut a, b"V\rF\r");
        assert!(matches!(v[0].reply, Some(Reply::Version { .. })));
        assert_eq!(v[1].reply, None);
    }
}
