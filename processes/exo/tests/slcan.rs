//! The SLCAN codec and the emulated adapter against python-can's `slcan` interface (an
//! independent host implementation) through a real pseudo-terminal: python-can opens the line
//! as it opens a CANable, sends standard, extended, remote and empty frames, and reads back the
//! frames the emulated bus answers with. `.ci/run` installs python-can and pyserial and sets
//! `EXO_REQUIRE_ORACLES=1`; elsewhere the test is skipped with a line saying what to install.
#![allow(clippy::disallowed_methods)] // the test paces itself with the OS clock

#[path = "../../../tests/common/mod.rs"]
mod common;
use common::python_oracle;

use exo_devices::slcan::{CanId, Frame, Personality};
use exo_emulators::slcan::serve_slcan;
use exo_emulators::slcan_adapter::Adapter;
use exo_runtime::pty::PtyMaster;
use serde_json::{Value, json};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The emulated bus: a device that answers every frame with identifier + 1 (wrapping within
/// its range), its data reversed, and a remote request with that many 0x55 bytes.
fn device(f: &Frame) -> Option<Frame> {
    let id = match f.id {
        CanId::Standard(i) => CanId::Standard((i + 1) & 0x7FF),
        CanId::Extended(i) => CanId::Extended((i + 1) & 0x1FFF_FFFF),
    };
    if f.remote {
        Frame::data(id, &[0x55; 8][..usize::from(f.len)])
    } else {
        let mut d = f.bytes().to_vec();
        d.reverse();
        Frame::data(id, &d)
    }
}

fn to_json(f: &Frame) -> Value {
    json!({
        "id": f.id.raw(),
        "ext": matches!(f.id, CanId::Extended(_)),
        "rtr": f.remote,
        "dlc": f.len,
        "data": f.bytes(),
    })
}

#[test]
fn python_can_talks_to_the_emulated_adapter_in_both_personalities() {
    if !python_oracle(&["can", "serial"], "python-can==4.6.1 pyserial==3.5") {
        return;
    }
    let std_id = |i| CanId::standard(i).unwrap();
    let frames = [
        Frame::data(std_id(0x123), &[1, 2, 3]).unwrap(),
        Frame::data(
            CanId::extended(0x1ABC_DE01).unwrap(),
            &[0, 1, 2, 3, 4, 5, 6, 7],
        )
        .unwrap(),
        Frame::remote(std_id(0x7FF), 4).unwrap(),
        Frame::data(std_id(0x080), &[]).unwrap(),
        Frame::remote(CanId::extended(0x1FFF_FFFF).unwrap(), 0).unwrap(),
    ];
    let sent = Value::Array(frames.iter().map(to_json).collect());
    let expected = Value::Array(
        frames
            .iter()
            .map(|f| to_json(&device(f).unwrap()))
            .collect(),
    );
    for personality in [Personality::Lawicel, Personality::Canable] {
        let master = PtyMaster::open().unwrap();
        let slave = master.slave_path().display().to_string();
        let stop = Arc::new(AtomicBool::new(false));
        let stop_emu = stop.clone();
        let emu = std::thread::spawn(move || {
            let mut adapter = Adapter::new(personality);
            let mut bus = |f: &Frame, back: &mut dyn FnMut(Frame)| {
                if let Some(a) = device(f) {
                    back(a);
                }
            };
            let k = serve_slcan(
                &master,
                &mut adapter,
                &mut bus,
                &mut |_| {},
                &mut |_| {},
                &|| stop_emu.load(Ordering::Relaxed),
            )
            .unwrap();
            (k, adapter)
        });
        let o = Command::new("python3")
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../tests/oracles/slcan_host.py"
            ))
            .arg(&slave)
            .arg(sent.to_string())
            .output()
            .unwrap();
        stop.store(true, Ordering::Relaxed);
        let (k, adapter) = emu.join().unwrap();
        assert!(
            o.status.success(),
            "{personality:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let got: Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(got, expected, "{personality:?}: {k:?}");
        // python-can's opening and closing were understood: 500 kbit/s, opened, then closed
        // by its shutdown; every frame went on the bus and came back; nothing was refused.
        assert_eq!(adapter.bitrate, Some(6), "{personality:?}");
        assert_eq!(adapter.open, None, "{personality:?}: {k:?}");
        assert_eq!(
            (k.transmitted, k.received),
            (5, 5),
            "{personality:?}: {k:?}"
        );
        assert_eq!(k.refused, 0, "{personality:?}: {k:?}");
    }
}
