//! The CiA 402 state machine of `exo_devices::canopen` against the python `canopen` package's
//! tables (`canopen.profiles.p402.State402`, an independent implementation of the profile):
//! every state's statusword mask and value, and every transition's controlword, as the drive
//! side (`drive_transition`, the emulated drive) and the master side (`State402`,
//! `towards_operation_enabled`) read them. `.ci/run` installs `canopen` and sets
//! `EXO_REQUIRE_ORACLES=1`; elsewhere the test is skipped with a line saying what to install.

use exo_devices::canopen::{State402, cw, drive_transition, towards_operation_enabled};
use serde_json::Value;
use std::process::Command;

#[path = "../../../tests/common/mod.rs"]
mod common;
use common::python_oracle;

fn state(name: &str) -> Option<State402> {
    use State402::*;
    Some(match name {
        "NOT READY TO SWITCH ON" => NotReadyToSwitchOn,
        "SWITCH ON DISABLED" => SwitchOnDisabled,
        "READY TO SWITCH ON" => ReadyToSwitchOn,
        "SWITCHED ON" => SwitchedOn,
        "OPERATION ENABLED" => OperationEnabled,
        "QUICK STOP ACTIVE" => QuickStopActive,
        "FAULT REACTION ACTIVE" => FaultReactionActive,
        "FAULT" => Fault,
        _ => return None,
    })
}

fn tables() -> Option<Value> {
    if !python_oracle(&["canopen"], "canopen==2.3.0") {
        return None;
    }
    let o = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/oracles/p402_tables.py"
        ))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    Some(serde_json::from_slice(&o.stdout).unwrap())
}

#[test]
fn the_drive_profile_agrees_with_python_canopens_tables() {
    let Some(t) = tables() else { return };
    // Every state python knows reads back from its mask and value, and the word our emulated
    // drive reports for it passes python's mask.
    let masks = t["sw_mask"].as_object().unwrap();
    assert_eq!(masks.len(), 8);
    for (name, mv) in masks {
        let s = state(name).unwrap_or_else(|| panic!("{name}"));
        let (mask, value) = (
            mv[0].as_u64().unwrap() as u16,
            mv[1].as_u64().unwrap() as u16,
        );
        assert_eq!(State402::from_statusword(value), Some(s), "{name}");
        assert_eq!(s.statusword() & mask, value, "{name}");
    }
    // Every transition a controlword causes: our drive goes where python's table says. The
    // ones python lists with word 0 from a state our drive leaves on its own (start-up, the
    // fault reaction) are the drive's, not a controlword's.
    let mut checked = 0;
    for tr in t["transitions"].as_array().unwrap() {
        let (from, to, word) = (
            tr[0].as_str().unwrap(),
            tr[1].as_str().unwrap(),
            tr[2].as_u64().unwrap() as u16,
        );
        let (Some(a), Some(b)) = (state(from), state(to)) else {
            continue; // "START"
        };
        if matches!(
            a,
            State402::NotReadyToSwitchOn | State402::FaultReactionActive
        ) {
            continue;
        }
        // The fault reset is an edge: the word before it has bit 7 clear.
        assert_eq!(
            drive_transition(a, word, 0),
            b,
            "{from} -> {to} by 0x{word:02X}"
        );
        checked += 1;
    }
    assert!(checked >= 13, "{checked}");
    // And the master's next word from each state is one python's table allows from there.
    for (name, _) in masks {
        let s = state(name).unwrap();
        let w = towards_operation_enabled(s, cw::DISABLE_VOLTAGE);
        if s == State402::OperationEnabled || drive_transition(s, w, 0) == s {
            continue; // nothing to do there, or the drive leaves it on its own
        }
        let allowed = t["transitions"].as_array().unwrap().iter().any(|tr| {
            tr[0].as_str() == Some(name.as_str()) && tr[2].as_u64() == Some(u64::from(w))
        });
        assert!(allowed, "{name}: 0x{w:02X}");
    }
}

/// The python `canopen` master (its SDO client, NMT and CiA 402 tables) drives the plant's
/// emulated drive through python-can's SLCAN interface and the emulated adapter on a real
/// pseudo-terminal: every layer below the drives process that issue 19 asks for, from an
/// independent implementation's side.
#[test]
fn python_canopen_masters_the_emulated_drive_over_slcan() {
    use exo_devices::can::Frame;
    use exo_devices::canopen::{Cob, NodeId, SdoRequest, classify};
    use exo_devices::slcan::Personality;
    use exo_emulators::canopen_drive::EmulatedDrive;
    use exo_emulators::slcan::serve_slcan;
    use exo_emulators::slcan_adapter::Adapter;
    use exo_runtime::pty::PtyMaster;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    if !python_oracle(
        &["can", "serial", "canopen"],
        "python-can==4.6.1 pyserial==3.5 canopen==2.3.0",
    ) {
        return;
    }
    let id = NodeId::new(5).unwrap();
    let master = PtyMaster::open().unwrap();
    let slave = master.slave_path().display().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_emu = stop.clone();
    let emu = std::thread::spawn(move || {
        let mut drive = EmulatedDrive::new(id);
        let mut adapter = Adapter::new(Personality::Lawicel);
        let mut bus = |f: &Frame, back: &mut dyn FnMut(Frame)| {
            drive.handle(f, 0, back);
            // The test's overload: a target torque above the rated one trips the drive.
            if classify(f.id) == Cob::SdoRequest(id)
                && let Ok((_, SdoRequest::Download { at, data, .. })) = SdoRequest::parse(f)
                && at.index == 0x6071
                && i16::from_le_bytes([data[0], data[1]]) > 1000
            {
                drive.fault(0x2310);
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
        (k, drive.state())
    });
    let o = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/oracles/canopen_master.py"
        ))
        .arg(&slave)
        .arg("5")
        .output()
        .unwrap();
    stop.store(true, Ordering::Relaxed);
    let (k, last) = emu.join().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got: Value = serde_json::from_slice(&o.stdout).unwrap();
    let path = |s: &[&str]| Value::from(s.to_vec());
    assert_eq!(got["mode_display"], 10, "{got}");
    assert_eq!(got["heartbeat_ms"], 100, "{got}");
    assert_eq!(got["device_type"], 0x0002_0192, "{got}"); // CiA 402, servo drive
    assert_eq!(got["missing_abort"], 0x0602_0000, "{got}"); // object does not exist
    let up = [
        "SWITCH ON DISABLED",
        "READY TO SWITCH ON",
        "SWITCHED ON",
        "OPERATION ENABLED",
    ];
    assert_eq!(got["to_enabled"], path(&up), "{got}");
    assert_eq!(got["after_overload"], "FAULT", "{got}");
    let mut back = vec!["FAULT"];
    back.extend(up);
    assert_eq!(got["back_to_enabled"], path(&back), "{got}");
    assert_eq!(last, State402::OperationEnabled);
    assert_eq!(k.refused, 0, "{k:?}");
}

/// `exo drives probe` against drives the plant emulates behind an SLCAN adapter on a
/// pseudo-terminal: two of the three configured drives present, booted and unconfigured.
#[test]
fn exo_drives_probe_reads_every_drive_and_names_the_one_that_does_not_answer() {
    use exo_devices::can::Frame;
    use exo_devices::slcan::Personality;
    use exo_emulators::emulated_bus::EmulatedBus;
    use exo_emulators::slcan::serve_slcan;
    use exo_emulators::slcan_adapter::Adapter;
    use exo_runtime::pty::PtyMaster;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    let joints = exo_drives::Config::default().joints;
    let master = PtyMaster::open().unwrap();
    let slave = master.slave_path().to_path_buf();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_emu = stop.clone();
    let emu = std::thread::spawn(move || {
        // Nodes 1 and 2 only; the knee's drive (node 2) at joint angle -0.5 rad.
        let mut bus = EmulatedBus::new(&joints[..2], &[]);
        bus.measure(&[0.1, -0.5, 0.0], &[0.0; 3]);
        let mut on_frame = |f: &Frame, back: &mut dyn FnMut(Frame)| bus.handle(f, 0, back);
        serve_slcan(
            &master,
            &mut Adapter::new(Personality::Canable),
            &mut on_frame,
            &mut |_| {},
            &mut |_| {},
            &|| stop_emu.load(Ordering::Relaxed),
        )
        .unwrap()
    });
    // A CANable acknowledges no command: the configuration says which adapter is there.
    let cfg = std::env::temp_dir().join(format!("exo-probe-{}.toml", std::process::id()));
    std::fs::write(&cfg, "[drives]\nadapter = \"canable\"\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_exo"))
        .arg("--config")
        .arg(&cfg)
        .args(["drives", "probe", "--format", "json", "--port"])
        .arg(&slave)
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&cfg);
    stop.store(true, Ordering::Relaxed);
    let k = emu.join().unwrap();
    // Node 3 never answers: exit status 1, the rows say which.
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rows: Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for r in &rows[..2] {
        assert_eq!(r["ok"], true, "{r}");
        assert_eq!(r["device_type"], "0x00020192", "{r}");
        assert_eq!(r["state"], "SwitchOnDisabled", "{r}");
    }
    let knee: f64 = rows[1]["angle_rad"].as_str().unwrap().parse().unwrap();
    assert!((knee + 0.5).abs() < 1e-5, "{knee}");
    assert_eq!(rows[2]["ok"], false);
    assert!(
        rows[2]["device_type"]["error"]
            .as_str()
            .unwrap()
            .contains("no answer"),
        "{}",
        rows[2]
    );
    assert_eq!(k.refused, 0, "{k:?}");
}
