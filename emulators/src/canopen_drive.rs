//! One CiA 402 drive as the plant emulates it on a CAN bus (devices.md §1–2): its NMT state,
//! the object dictionary entries a drives process configures and reads (over expedited SDO),
//! the CiA 402 state machine the controlword drives, and its process data (RPDO1 in, TPDO1
//! and TPDO2 out on each SYNC, with their mappings). The joint's physics stays the plant's: it
//! reads [`EmulatedDrive::torque_nm`] and writes the measured joint with
//! [`EmulatedDrive::set_measured`]. What a drive does on its own clock (its heartbeat, the
//! RPDO deadline of 0x1400:5 that faults it when the master falls silent, the EMCY of a fault)
//! happens in [`EmulatedDrive::poll`], with the time given. Pure: frames in, frames out, no
//! clock, no I/O.

use exo_devices::can::{CanId, Frame};
use exo_devices::canopen::{
    Address, Cob, Mode, Nmt, NmtState, NodeId, SdoRequest, SdoResponse, State402, abort, classify,
    drive_transition, heartbeat, parse_mapping_entry, rpdo_id, tpdo_id,
};

/// Whether an entry is read-only or read-write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Access {
    Ro,
    Rw,
}

/// The object dictionary entries the emulated drive has: address, size in bytes, access.
const ENTRIES: &[(u16, u8, u8, Access)] = &[
    (0x1000, 0, 4, Access::Ro), // device type: 402
    (0x1001, 0, 1, Access::Ro), // error register
    (0x1017, 0, 2, Access::Rw), // producer heartbeat time, ms
    (0x1400, 1, 4, Access::Rw), // RPDO1 COB-ID
    (0x1400, 2, 1, Access::Rw), // RPDO1 transmission type
    (0x1400, 5, 2, Access::Rw), // RPDO1 event timer, ms: its reception deadline (0: none)
    (0x1600, 0, 1, Access::Rw), // RPDO1 mapping count
    (0x1600, 1, 4, Access::Rw),
    (0x1600, 2, 4, Access::Rw),
    (0x1600, 3, 4, Access::Rw),
    (0x1600, 4, 4, Access::Rw),
    (0x1800, 1, 4, Access::Rw), // TPDO1 COB-ID
    (0x1800, 2, 1, Access::Rw), // TPDO1 transmission type
    (0x1A00, 0, 1, Access::Rw), // TPDO1 mapping count
    (0x1A00, 1, 4, Access::Rw),
    (0x1A00, 2, 4, Access::Rw),
    (0x1A00, 3, 4, Access::Rw),
    (0x1A00, 4, 4, Access::Rw),
    (0x1801, 1, 4, Access::Rw), // TPDO2 COB-ID
    (0x1801, 2, 1, Access::Rw), // TPDO2 transmission type
    (0x1A01, 0, 1, Access::Rw), // TPDO2 mapping count
    (0x1A01, 1, 4, Access::Rw),
    (0x1A01, 2, 4, Access::Rw),
    (0x1A01, 3, 4, Access::Rw),
    (0x1A01, 4, 4, Access::Rw),
    (0x603F, 0, 2, Access::Ro), // error code
    (0x6040, 0, 2, Access::Rw), // controlword
    (0x6041, 0, 2, Access::Ro), // statusword
    (0x6060, 0, 1, Access::Rw), // modes of operation
    (0x6061, 0, 1, Access::Ro), // modes of operation display
    (0x6064, 0, 4, Access::Ro), // position actual value, increments
    (0x606C, 0, 4, Access::Ro), // velocity actual value, increments/s
    (0x6071, 0, 2, Access::Rw), // target torque, per mille of 0x6076
    (0x6072, 0, 2, Access::Rw), // max torque, per mille of 0x6076
    (0x6076, 0, 4, Access::Rw), // motor rated torque, mN·m
    (0x6077, 0, 2, Access::Ro), // torque actual value, per mille of 0x6076
];

/// A PDO's settings (COB-ID with its valid bit, transmission type, mapping).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Pdo {
    cob_id: u32,
    transmission: u8,
    count: u8,
    map: [u32; 4],
}

/// The entry at `at`: its size in bytes and its access.
fn entry(at: Address) -> Option<(u8, Access)> {
    ENTRIES
        .iter()
        .find(|(i, s, _, _)| *i == at.index && *s == at.sub)
        .map(|e| (e.2, e.3))
}

impl Pdo {
    /// Valid on `cob_id`, every SYNC, nothing mapped.
    fn new(cob_id: CanId) -> Self {
        Self {
            cob_id: cob_id.raw(),
            transmission: 1,
            count: 0,
            map: [0; 4],
        }
    }

    fn valid(&self) -> bool {
        self.cob_id & 0x8000_0000 == 0
    }
}

/// An emulated CiA 402 drive.
#[derive(Clone, Debug)]
pub struct EmulatedDrive {
    node: NodeId,
    nmt: NmtState,
    state: State402,
    controlword: u16,
    mode: i8,
    heartbeat_ms: u16,
    rated_torque_mnm: u32,
    max_torque_permille: u16,
    target_torque_permille: i16,
    position_inc: i32,
    velocity_incps: i32,
    error_code: u16,
    rpdo: Pdo,
    /// RPDO1's reception deadline, ms (0x1400:5; 0: none).
    rpdo_deadline_ms: u16,
    /// When RPDO1 last arrived (or operation was enabled), ns of the caller's clock.
    rpdo_seen_ns: Option<u64>,
    tpdo: [Pdo; 2],
    /// When the last heartbeat went out, ns.
    heartbeat_sent_ns: Option<u64>,
    /// An EMCY waiting for [`EmulatedDrive::poll`].
    emcy: Option<Frame>,
    /// Set by [`EmulatedDrive::silence`]: the drive answers nothing (power lost, unplugged).
    silent: bool,
}

impl EmulatedDrive {
    /// A drive at `node`, just booted: pre-operational, switch on disabled, no mode, RPDO1
    /// and TPDO1 valid on their default COB-IDs with an empty mapping.
    pub fn new(node: NodeId) -> Self {
        Self {
            node,
            nmt: NmtState::PreOperational,
            state: State402::SwitchOnDisabled,
            controlword: 0,
            mode: 0,
            heartbeat_ms: 0,
            rated_torque_mnm: 1_000,
            max_torque_permille: 1_000,
            target_torque_permille: 0,
            position_inc: 0,
            velocity_incps: 0,
            error_code: 0,
            rpdo: Pdo::new(rpdo_id(1, node)),
            rpdo_deadline_ms: 0,
            rpdo_seen_ns: None,
            tpdo: [Pdo::new(tpdo_id(1, node)), Pdo::new(tpdo_id(2, node))],
            heartbeat_sent_ns: None,
            emcy: None,
            silent: false,
        }
    }

    /// Its node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// The drive falls silent (power lost, its cable pulled): it sends and answers nothing
    /// from now on, and applies no torque.
    pub fn silence(&mut self) {
        self.silent = true;
        self.state = State402::NotReadyToSwitchOn;
    }

    /// What the drive does on its own clock at `now_ns`: a fault on a missed RPDO deadline
    /// while operation is enabled (EMCY 0x8250), the queued EMCY, and its heartbeat when due
    /// (every 0x1017 ms; none at 0).
    pub fn poll(&mut self, now_ns: u64, out: &mut dyn FnMut(Frame)) {
        if self.silent {
            return;
        }
        if self.state == State402::OperationEnabled
            && self.rpdo_deadline_ms > 0
            && let Some(seen) = self.rpdo_seen_ns
            && now_ns.saturating_sub(seen) > u64::from(self.rpdo_deadline_ms) * 1_000_000
        {
            self.fault(exo_devices::canopen::emcy_code::RPDO_TIMEOUT);
        }
        if let Some(f) = self.emcy.take() {
            out(f);
        }
        if self.heartbeat_ms > 0
            && self.heartbeat_sent_ns.is_none_or(|t| {
                now_ns.saturating_sub(t) >= u64::from(self.heartbeat_ms) * 1_000_000
            })
        {
            self.heartbeat_sent_ns = Some(now_ns);
            out(self.heartbeat());
        }
    }

    /// Its boot-up message (a heartbeat with state 0).
    pub fn boot_up(&self) -> Frame {
        heartbeat(self.node, NmtState::BootUp)
    }

    /// Its heartbeat now.
    pub fn heartbeat(&self) -> Frame {
        heartbeat(self.node, self.nmt)
    }

    /// Its NMT state.
    pub fn nmt(&self) -> NmtState {
        self.nmt
    }

    /// Its CiA 402 state.
    pub fn state(&self) -> State402 {
        self.state
    }

    /// The torque it applies, N·m: the target torque in cyclic synchronous torque mode with
    /// operation enabled, limited by its max torque; zero otherwise.
    pub fn torque_nm(&self) -> f64 {
        if self.silent
            || self.state != State402::OperationEnabled
            || self.mode != Mode::CyclicTorque.value()
        {
            return 0.0;
        }
        let limit = i32::from(self.max_torque_permille.min(i16::MAX as u16));
        let t = i32::from(self.target_torque_permille).clamp(-limit, limit);
        f64::from(t) * 1e-3 * f64::from(self.rated_torque_mnm) * 1e-3
    }

    /// The joint as measured: encoder increments and increments per second.
    pub fn set_measured(&mut self, position_inc: i32, velocity_incps: i32) {
        self.position_inc = position_inc;
        self.velocity_incps = velocity_incps;
    }

    /// A fault (a trip, a lost heartbeat): the drive stops applying torque and reports
    /// `code` (as in 0x603F and an EMCY) until a fault reset.
    pub fn fault(&mut self, code: u16) {
        if self.state == State402::Fault {
            return;
        }
        self.state = State402::Fault;
        self.error_code = code;
        self.emcy = Some(
            exo_devices::canopen::Emcy {
                code,
                register: 0x01,
                vendor: [0; 5],
            }
            .frame(self.node),
        );
    }

    /// An EMCY with `code` and the communication-error bit, the state unchanged (a bus-off
    /// the drive recovered from).
    pub fn report(&mut self, code: u16) {
        if self.silent {
            return;
        }
        self.emcy = Some(
            exo_devices::canopen::Emcy {
                code,
                register: 0x11,
                vendor: [0; 5],
            }
            .frame(self.node),
        );
    }

    fn torque_actual_permille(&self) -> i16 {
        if self.rated_torque_mnm == 0 {
            return 0;
        }
        (self.torque_nm() * 1e6 / f64::from(self.rated_torque_mnm)).round() as i16
    }

    fn read(&self, at: Address) -> Option<u32> {
        let pdo_entry = |p: &Pdo, sub: u8| match sub {
            0 => Some(u32::from(p.count)),
            s @ 1..=4 => Some(p.map[usize::from(s - 1)]),
            _ => None,
        };
        Some(match (at.index, at.sub) {
            (0x1000, 0) => 0x0002_0192, // CiA 402, servo drive
            (0x1001, 0) => u32::from(self.state == State402::Fault),
            (0x1017, 0) => u32::from(self.heartbeat_ms),
            (0x1400, 1) => self.rpdo.cob_id,
            (0x1400, 2) => u32::from(self.rpdo.transmission),
            (0x1400, 5) => u32::from(self.rpdo_deadline_ms),
            (0x1600, s) => pdo_entry(&self.rpdo, s)?,
            (0x1800, 1) => self.tpdo[0].cob_id,
            (0x1800, 2) => u32::from(self.tpdo[0].transmission),
            (0x1A00, s) => pdo_entry(&self.tpdo[0], s)?,
            (0x1801, 1) => self.tpdo[1].cob_id,
            (0x1801, 2) => u32::from(self.tpdo[1].transmission),
            (0x1A01, s) => pdo_entry(&self.tpdo[1], s)?,
            (0x603F, 0) => u32::from(self.error_code),
            (0x6040, 0) => u32::from(self.controlword),
            (0x6041, 0) => u32::from(self.state.statusword() | exo_devices::canopen::sw::REMOTE),
            (0x6060, 0) | (0x6061, 0) => u32::from(self.mode as u8),
            (0x6064, 0) => self.position_inc as u32,
            (0x606C, 0) => self.velocity_incps as u32,
            (0x6071, 0) => u32::from(self.target_torque_permille as u16),
            (0x6072, 0) => u32::from(self.max_torque_permille),
            (0x6076, 0) => self.rated_torque_mnm,
            (0x6077, 0) => u32::from(self.torque_actual_permille() as u16),
            _ => return None,
        })
    }

    /// Writes an entry whose size and access were checked; the abort code if the drive's
    /// state refuses it.
    fn write(&mut self, at: Address, v: u32) -> Result<(), u32> {
        let mapping = |p: &mut Pdo, sub: u8, v: u32| -> Result<(), u32> {
            if p.valid() {
                return Err(abort::DEVICE_STATE); // mapping changes only while the PDO is off
            }
            match sub {
                0 if v <= 4 => {
                    let bits: u32 = p.map[..v as usize].iter().map(|e| e & 0xFF).sum();
                    if bits > 64 {
                        return Err(abort::PDO_LENGTH);
                    }
                    p.count = v as u8;
                }
                0 => return Err(abort::PDO_LENGTH),
                s => p.map[usize::from(s - 1)] = v,
            }
            Ok(())
        };
        match (at.index, at.sub) {
            (0x1017, 0) => self.heartbeat_ms = v as u16,
            (0x1400, 1) => self.rpdo.cob_id = v,
            (0x1400, 2) => self.rpdo.transmission = v as u8,
            (0x1400, 5) => self.rpdo_deadline_ms = v as u16,
            (0x1600, s) => mapping(&mut self.rpdo, s, v)?,
            (0x1800, 1) => self.tpdo[0].cob_id = v,
            (0x1800, 2) => self.tpdo[0].transmission = v as u8,
            (0x1A00, s) => mapping(&mut self.tpdo[0], s, v)?,
            (0x1801, 1) => self.tpdo[1].cob_id = v,
            (0x1801, 2) => self.tpdo[1].transmission = v as u8,
            (0x1A01, s) => mapping(&mut self.tpdo[1], s, v)?,
            (0x6040, 0) => self.controlword_in(v as u16),
            (0x6060, 0) => {
                let m = v as u8 as i8;
                if Mode::from_value(m).is_none() {
                    return Err(abort::RANGE);
                }
                if self.state == State402::OperationEnabled {
                    return Err(abort::DEVICE_STATE);
                }
                self.mode = m;
            }
            (0x6071, 0) => self.target_torque_permille = v as u16 as i16,
            (0x6072, 0) => self.max_torque_permille = v as u16,
            (0x6076, 0) => self.rated_torque_mnm = v,
            _ => return Err(abort::READ_ONLY),
        }
        Ok(())
    }

    fn controlword_in(&mut self, word: u16) {
        let before = self.state;
        self.state = drive_transition(self.state, word, self.controlword);
        if before != State402::OperationEnabled && self.state == State402::OperationEnabled {
            self.rpdo_seen_ns = None; // the deadline starts with the next RPDO
        }
        if before == State402::Fault && self.state != State402::Fault {
            self.error_code = 0;
        }
        self.controlword = word;
    }

    fn sdo(&mut self, req: SdoRequest) -> Option<SdoResponse> {
        let missing = |at: Address| {
            if ENTRIES.iter().any(|(i, _, _, _)| *i == at.index) {
                abort::NO_SUBINDEX
            } else {
                abort::NO_OBJECT
            }
        };
        Some(match req {
            SdoRequest::Abort { .. } => return None,
            SdoRequest::Upload { at } => match (entry(at), self.read(at)) {
                (Some((size, _)), Some(v)) => SdoResponse::Uploaded {
                    at,
                    data: v.to_le_bytes(),
                    len: size,
                },
                _ => SdoResponse::Abort {
                    at,
                    code: missing(at),
                },
            },
            SdoRequest::Download { at, data, len } => {
                let code = match entry(at) {
                    None => Some(missing(at)),
                    Some((_, Access::Ro)) => Some(abort::READ_ONLY),
                    Some((size, _)) if len != 0 && len != size => Some(abort::LENGTH),
                    Some((size, _)) => {
                        let mut b = [0u8; 4];
                        b[..usize::from(size)].copy_from_slice(&data[..usize::from(size)]);
                        self.write(at, u32::from_le_bytes(b)).err()
                    }
                };
                match code {
                    None => SdoResponse::Downloaded { at },
                    Some(code) => SdoResponse::Abort { at, code },
                }
            }
        })
    }

    /// A TPDO's frame: the mapped entries, little-endian, in order.
    fn tpdo_frame(&self, pdo: &Pdo) -> Option<Frame> {
        let mut bytes = [0u8; 8];
        let mut at = 0;
        for e in &pdo.map[..usize::from(pdo.count.min(4))] {
            let (a, bits) = parse_mapping_entry(*e);
            let n = usize::from(bits / 8);
            let v = self.read(a)?.to_le_bytes();
            bytes.get_mut(at..at + n)?.copy_from_slice(v.get(..n)?);
            at += n;
        }
        Frame::data(CanId::Standard((pdo.cob_id & 0x7FF) as u16), &bytes[..at])
    }

    /// Takes RPDO1's frame into the mapped entries (a frame shorter than the mapping is a PDO
    /// length error: ignored).
    fn rpdo_in(&mut self, f: &Frame) {
        let mut at = 0;
        let data = f.bytes();
        for i in 0..usize::from(self.rpdo.count.min(4)) {
            let (a, bits) = parse_mapping_entry(self.rpdo.map[i]);
            let n = usize::from(bits / 8);
            let Some(chunk) = data.get(at..at + n) else {
                return;
            };
            // Only a writable entry mapped with its own size takes the bytes.
            if entry(a) == Some((n as u8, Access::Rw)) {
                let mut b = [0u8; 4];
                b[..n].copy_from_slice(chunk);
                let _ = self.write(a, u32::from_le_bytes(b));
            }
            at += n;
        }
    }

    /// Handles one frame from the bus at `now_ns`; `out` gets what the drive sends in answer.
    pub fn handle(&mut self, f: &Frame, now_ns: u64, out: &mut dyn FnMut(Frame)) {
        if self.silent {
            return;
        }
        match classify(f.id) {
            Cob::Nmt => {
                if let Ok((cmd, to)) = Nmt::parse(f)
                    && Nmt::addresses(to, self.node)
                {
                    self.nmt = NmtState::after(cmd);
                    if self.nmt == NmtState::BootUp {
                        *self = EmulatedDrive::new(self.node);
                        out(self.boot_up());
                    }
                }
            }
            Cob::SdoRequest(n) if n == self.node => {
                if self.nmt == NmtState::Stopped {
                    return;
                }
                if let Ok((_, req)) = SdoRequest::parse(f)
                    && let Some(resp) = self.sdo(req)
                {
                    out(resp.frame(self.node));
                }
            }
            Cob::Sync if self.nmt == NmtState::Operational => {
                for p in &self.tpdo {
                    if p.valid()
                        && p.count > 0
                        && let Some(t) = self.tpdo_frame(p)
                    {
                        out(t);
                    }
                }
            }
            _ if self.nmt == NmtState::Operational
                && self.rpdo.valid()
                && f.id.raw() == self.rpdo.cob_id & 0x7FF =>
            {
                self.rpdo_seen_ns = Some(now_ns);
                self.rpdo_in(f);
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_devices::canopen::{cw, mapping_entry, sync};

    fn node() -> NodeId {
        NodeId::new(2).unwrap()
    }

    /// Sends `req` and returns the drive's answer.
    fn ask(d: &mut EmulatedDrive, req: SdoRequest) -> SdoResponse {
        let mut got = Vec::new();
        d.handle(&req.frame(node()), 0, &mut |f| got.push(f));
        assert_eq!(got.len(), 1, "{req:?}");
        SdoResponse::parse(&got[0]).unwrap().1
    }

    fn write(d: &mut EmulatedDrive, index: u16, sub: u8, v: &[u8]) -> SdoResponse {
        ask(d, SdoRequest::download(index, sub, v).unwrap())
    }

    fn read(d: &mut EmulatedDrive, index: u16, sub: u8) -> SdoResponse {
        ask(
            d,
            SdoRequest::Upload {
                at: Address { index, sub },
            },
        )
    }

    fn at(index: u16, sub: u8) -> Address {
        Address { index, sub }
    }

    #[test]
    fn sdo_reads_writes_and_refusals_carry_the_profiles_abort_codes() {
        let mut d = EmulatedDrive::new(node());
        assert_eq!(
            write(&mut d, 0x6060, 0, &[10]),
            SdoResponse::Downloaded { at: at(0x6060, 0) }
        );
        assert_eq!(
            read(&mut d, 0x6061, 0),
            SdoResponse::Uploaded {
                at: at(0x6061, 0),
                data: [10, 0, 0, 0],
                len: 1
            }
        );
        let refused = |r: SdoResponse| match r {
            SdoResponse::Abort { code, .. } => code,
            other => panic!("{other:?}"),
        };
        assert_eq!(refused(read(&mut d, 0x2000, 0)), abort::NO_OBJECT);
        assert_eq!(refused(read(&mut d, 0x6040, 7)), abort::NO_SUBINDEX);
        assert_eq!(refused(write(&mut d, 0x6041, 0, &[0, 0])), abort::READ_ONLY);
        assert_eq!(
            refused(write(&mut d, 0x6040, 0, &[6, 0, 0, 0])),
            abort::LENGTH
        );
        assert_eq!(refused(write(&mut d, 0x6060, 0, &[2])), abort::RANGE);
        // A PDO's mapping changes only while it is off.
        assert_eq!(refused(write(&mut d, 0x1A00, 0, &[0])), abort::DEVICE_STATE);
    }

    #[test]
    fn controlwords_walk_the_drive_to_operation_enabled_and_torque_follows_the_mode() {
        let mut d = EmulatedDrive::new(node());
        write(&mut d, 0x6076, 0, &20_000u32.to_le_bytes()); // 20 N·m rated
        write(&mut d, 0x6071, 0, &(-250i16).to_le_bytes()); // −25 %
        for w in [cw::SHUTDOWN, cw::SWITCH_ON, cw::ENABLE_OPERATION] {
            write(&mut d, 0x6040, 0, &w.to_le_bytes());
        }
        assert_eq!(d.state(), State402::OperationEnabled);
        // No mode yet: no torque. Changing mode while enabled is refused.
        assert_eq!(d.torque_nm(), 0.0);
        assert!(matches!(
            write(&mut d, 0x6060, 0, &[10]),
            SdoResponse::Abort {
                code: abort::DEVICE_STATE,
                ..
            }
        ));
        write(&mut d, 0x6040, 0, &cw::SWITCH_ON.to_le_bytes());
        write(&mut d, 0x6060, 0, &[10]);
        write(&mut d, 0x6040, 0, &cw::ENABLE_OPERATION.to_le_bytes());
        assert!((d.torque_nm() + 5.0).abs() < 1e-12, "{}", d.torque_nm());
        // Max torque limits it; a fault drops it until a fault reset.
        write(&mut d, 0x6072, 0, &100u16.to_le_bytes());
        assert!((d.torque_nm() + 2.0).abs() < 1e-12);
        d.fault(0x8130);
        assert_eq!(d.torque_nm(), 0.0);
        let SdoResponse::Uploaded { data, .. } = read(&mut d, 0x6041, 0) else {
            panic!()
        };
        assert_eq!(
            State402::from_statusword(u16::from_le_bytes([data[0], data[1]])),
            Some(State402::Fault)
        );
        write(&mut d, 0x6040, 0, &0u16.to_le_bytes());
        write(&mut d, 0x6040, 0, &cw::FAULT_RESET.to_le_bytes());
        assert_eq!(d.state(), State402::SwitchOnDisabled);
    }

    #[test]
    fn configured_pdos_carry_the_mapped_objects_on_sync_and_from_the_master() {
        let mut d = EmulatedDrive::new(node());
        // devices.md §1.4's sequence: disable, map, count, enable; then NMT start.
        let tpdo = 0x182u32;
        write(&mut d, 0x1800, 1, &(tpdo | 0x8000_0000).to_le_bytes());
        write(
            &mut d,
            0x1A00,
            1,
            &mapping_entry(0x6041, 0, 16).to_le_bytes(),
        );
        write(
            &mut d,
            0x1A00,
            2,
            &mapping_entry(0x6064, 0, 32).to_le_bytes(),
        );
        write(
            &mut d,
            0x1A00,
            3,
            &mapping_entry(0x6077, 0, 16).to_le_bytes(),
        );
        // Four entries would be 96 bits: more than a frame holds.
        write(
            &mut d,
            0x1A00,
            4,
            &mapping_entry(0x606C, 0, 32).to_le_bytes(),
        );
        assert!(matches!(
            write(&mut d, 0x1A00, 0, &[4]),
            SdoResponse::Abort {
                code: abort::PDO_LENGTH,
                ..
            }
        ));
        write(&mut d, 0x1A00, 0, &[3]);
        write(&mut d, 0x1800, 1, &tpdo.to_le_bytes());
        let rpdo = 0x202u32;
        write(&mut d, 0x1400, 1, &(rpdo | 0x8000_0000).to_le_bytes());
        write(
            &mut d,
            0x1600,
            1,
            &mapping_entry(0x6040, 0, 16).to_le_bytes(),
        );
        write(
            &mut d,
            0x1600,
            2,
            &mapping_entry(0x6071, 0, 16).to_le_bytes(),
        );
        write(&mut d, 0x1600, 0, &[2]);
        write(&mut d, 0x1400, 1, &rpdo.to_le_bytes());
        write(&mut d, 0x6060, 0, &[10]);
        write(&mut d, 0x6076, 0, &10_000u32.to_le_bytes());
        let mut out = Vec::new();
        d.handle(&sync(None), 0, &mut |f| out.push(f));
        assert!(out.is_empty(), "no PDOs before NMT start");
        d.handle(&Nmt::Start.frame(None), 0, &mut |f| out.push(f));
        assert_eq!(d.nmt(), NmtState::Operational);
        d.set_measured(123_456, -7);
        // RPDO: controlword steps and a 50 % target torque.
        for w in [cw::SHUTDOWN, cw::SWITCH_ON, cw::ENABLE_OPERATION] {
            let mut b = w.to_le_bytes().to_vec();
            b.extend_from_slice(&500i16.to_le_bytes());
            let f = Frame::data(CanId::Standard(0x202), &b).unwrap();
            d.handle(&f, 0, &mut |f| out.push(f));
        }
        assert_eq!(d.state(), State402::OperationEnabled);
        assert!((d.torque_nm() - 5.0).abs() < 1e-12);
        d.handle(&sync(None), 0, &mut |f| out.push(f));
        assert_eq!(out.len(), 1);
        let t = out[0];
        assert_eq!(t.id, CanId::Standard(0x182));
        let b = t.bytes();
        assert_eq!(b.len(), 8);
        assert_eq!(
            State402::from_statusword(u16::from_le_bytes([b[0], b[1]])),
            Some(State402::OperationEnabled)
        );
        assert_eq!(i32::from_le_bytes([b[2], b[3], b[4], b[5]]), 123_456);
        assert_eq!(i16::from_le_bytes([b[6], b[7]]), 500);
        // An NMT reset reboots it: boot-up message, defaults back.
        out.clear();
        d.handle(&Nmt::ResetNode.frame(Some(node())), 0, &mut |f| out.push(f));
        assert_eq!(out, [heartbeat(node(), NmtState::BootUp)]);
        assert_eq!(d.state(), State402::SwitchOnDisabled);
    }
}
