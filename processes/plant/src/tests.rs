use super::*;
use exo_types::{JointMode, Reject};

const MS: u64 = 1_000_000;

fn quiet() -> Config {
    let mut c = Config::default();
    c.noise.encoder_angle_rad = 0.0;
    c.noise.encoder_velocity_radps = 0.0;
    c.noise.gyro_radps = 0.0;
    c.noise.gyro_bias_radps = 0.0;
    c.noise.accel_mps2 = 0.0;
    c.noise.load_cell_n = 0.0;
    c
}

fn hold_command(p: &Plant, seq: u64) -> JointCommand {
    // Per-leg gravity torque plus damping: keeps the chain still where it is.
    let t = p.truth();
    let g = p.model.gravity_torque(&t.angle) * 0.5;
    let mut c = JointCommand::zeroed();
    c.header = Header::new(Stage::Joint, seq, 0);
    c.count = 3;
    c.mode = JointMode::Hold as u8;
    for j in 0..3 {
        c.torque_nm[j] = g[j] - 300.0 * t.velocity[j];
    }
    c
}

#[test]
fn default_config_is_valid_and_errors_name_the_field() {
    assert!(Config::default().validate().is_ok());
    let c = Config {
        sensor_rate_hz: 50.0,
        ..Config::default()
    };
    assert_eq!(c.validate().unwrap_err().field, "sensor_rate_hz");
    let mut c = Config::default();
    c.patient.baseline_activation[2] = 1.5;
    assert_eq!(
        c.validate().unwrap_err().field,
        "patient.baseline_activation"
    );
    let mut c = Config::default();
    c.initial_angle_rad[1] = 0.5;
    assert_eq!(c.validate().unwrap_err().field, "initial_angle_rad");
}

#[test]
fn sensors_come_at_120_hz_and_emg_loses_no_sample() {
    let mut p = Plant::new(&Config::default()).unwrap();
    let (mut imu, mut foot, mut emg_samples, mut states) = (0, 0, 0usize, 0);
    for k in 0..3000 {
        let o = p.step(&Inputs::default(), MonoTime(k * MS));
        states += usize::from(o.joint_state.is_some());
        imu += usize::from(o.imu.is_some());
        foot += usize::from(o.foot.is_some());
        if let Some(e) = o.emg {
            assert_eq!(e.channels, 6);
            assert!(e.samples <= 9);
            emg_samples += usize::from(e.samples);
        }
    }
    assert_eq!(states, 3000);
    assert_eq!((imu, foot), (360, 360));
    // Every EMG sample up to the last sensor tick was delivered.
    assert_eq!(emg_samples + p.emg_count, 3000);
}

#[test]
fn load_cells_carry_the_weight_and_their_cop_is_the_static_cog() {
    let mut c = quiet();
    c.initial_angle_rad = [0.05, -0.2, 0.1];
    let mut p = Plant::new(&c).unwrap();
    let mut last = None;
    for k in 0..20 {
        let cmd = hold_command(&p, k + 1);
        let o = p.step(
            &Inputs {
                command: Some(&cmd),
            },
            MonoTime(k * MS),
        );
        if o.foot.is_some() {
            last = o.foot;
        }
    }
    let f = last.unwrap();
    let forces: Vec<f64> = f
        .counts
        .iter()
        .map(|c| *c as f64 * device::LOAD_NEWTONS_PER_COUNT)
        .collect();
    let total: f64 = forces.iter().sum();
    let w = p.model.params().total_kg() * G;
    assert!((total - w).abs() < 0.5, "{total} vs {w}");
    let cop: f64 = forces
        .iter()
        .zip(LOAD_CELL_POSITIONS)
        .map(|(f, p)| f * p[0])
        .sum::<f64>()
        / total;
    let cog = p.truth().cog[0];
    assert!((cop - cog).abs() < 1e-3, "cop {cop} cog {cog}");
}

#[test]
fn imu_at_rest_reads_gravity_in_the_tilted_trunk_frame() {
    let mut c = quiet();
    c.initial_angle_rad = [0.1, -0.3, 0.5];
    let mut p = Plant::new(&c).unwrap();
    let cmd = hold_command(&p, 1);
    let o = p.step(
        &Inputs {
            command: Some(&cmd),
        },
        MonoTime(0),
    );
    let imu = o.imu.unwrap();
    let scale = device::STANDARD_G / device::ACCEL_COUNTS_PER_G;
    let ax = imu.accel_counts[0] as f64 * scale;
    let az = imu.accel_counts[2] as f64 * scale;
    let pitch = (-ax).atan2(az);
    assert!((pitch - 0.3).abs() < 0.01, "{pitch}");
    assert!(((ax * ax + az * az).sqrt() - G).abs() < 0.05);
}

#[test]
fn drives_disable_within_the_timeout_when_commands_stop() {
    let mut p = Plant::new(&quiet()).unwrap();
    for k in 0..100 {
        let cmd = hold_command(&p, k + 1);
        p.step(
            &Inputs {
                command: Some(&cmd),
            },
            MonoTime(k * MS),
        );
        assert!(p.truth().drive_enabled);
    }
    // Commands stop after t = 99 ms; the drives must be off by 99 + 2.5 ms (the timeout), at a tick.
    let mut off_at = None;
    for k in 100..120 {
        p.step(&Inputs::default(), MonoTime(k * MS));
        if !p.truth().drive_enabled && off_at.is_none() {
            off_at = Some(k);
        }
    }
    let k = off_at.unwrap();
    assert!(k - 99 <= 4, "disabled after {} ms", k - 99);
    assert!(k - 99 >= 3, "disabled early, after {} ms", k - 99);
    assert_eq!(p.truth().motor_torque, Vector3::zeros());
    assert_eq!(p.disable_events(), 1);
}

#[test]
fn inactive_or_fault_commands_apply_no_torque() {
    let mut p = Plant::new(&quiet()).unwrap();
    let mut cmd = hold_command(&p, 1);
    cmd.mode = JointMode::Fault as u8;
    cmd.torque_nm[0] = 100.0;
    p.step(
        &Inputs {
            command: Some(&cmd),
        },
        MonoTime(0),
    );
    assert!(!p.truth().drive_enabled);
    assert_eq!(p.truth().motor_torque, Vector3::zeros());
}

#[test]
fn the_drive_flags_say_why_the_drives_are_off() {
    use exo_types::drive::*;
    let mut p = Plant::new(&quiet()).unwrap();
    // Steps every millisecond up to `ms` (the drive's watchdog counts plant periods), the
    // command at `ms`; the drive flags of that tick's joint state.
    let mut tick = 0;
    let mut flags = |p: &mut Plant, cmd: Option<&JointCommand>, ms: u64| {
        while tick < ms {
            p.step(&Inputs::default(), MonoTime(tick * MS));
            tick += 1;
        }
        tick = ms + 1;
        p.step(&Inputs { command: cmd }, MonoTime(ms * MS))
            .joint_state
            .unwrap()
            .drive_flags
    };
    // Before any command: braked, no cause.
    let f = flags(&mut p, None, 0);
    assert_eq!(f, BRAKE);
    assert_eq!(why_off(f), Some("no command yet"));
    // A fresh Fault command is a commanded disable, not a timeout.
    let mut fault = hold_command(&p, 1);
    fault.mode = JointMode::Fault as u8;
    let f = flags(&mut p, Some(&fault), 1);
    assert_eq!(f, BRAKE | FAULT_COMMANDED);
    assert_eq!(why_off(f), Some("Fault commanded"));
    // While it stays the newest and fresh (2.5 ms timeout), still the Fault.
    assert_eq!(flags(&mut p, None, 3), BRAKE | FAULT_COMMANDED);
    // Stale: now it is a timeout.
    assert_eq!(flags(&mut p, None, 5), BRAKE | COMMAND_TIMEOUT);
    // Inactive: commanded off.
    let mut off = hold_command(&p, 2);
    off.mode = JointMode::Inactive as u8;
    let f = flags(&mut p, Some(&off), 6);
    assert_eq!(f, BRAKE | COMMANDED_OFF);
    assert_eq!(why_off(f), Some("commanded off"));
    // Hold: on; a refused command keeps the last accepted one and says so; the next good one
    // clears it.
    let hold = hold_command(&p, 3);
    assert_eq!(flags(&mut p, Some(&hold), 7), ENABLED);
    assert_eq!(why_off(ENABLED), None);
    let mut nan = hold_command(&p, 4);
    nan.torque_nm[0] = f64::NAN;
    assert_eq!(flags(&mut p, Some(&nan), 8), ENABLED | COMMAND_REFUSED);
    let hold = hold_command(&p, 5);
    assert_eq!(flags(&mut p, Some(&hold), 9), ENABLED);
    // Commands stop: on until the timeout, then a timeout (the drives stopped themselves),
    // latched as a trip.
    assert_eq!(flags(&mut p, None, 11), ENABLED);
    let f = flags(&mut p, None, 13);
    assert_eq!(f, BRAKE | COMMAND_TIMEOUT | TRIPPED);
    assert_eq!(why_off(f), Some("command timeout"));
    // Refused while off: off for the old reason, and refused.
    let mut big = hold_command(&p, 6);
    big.torque_nm[1] = 1e4;
    let f = flags(&mut p, Some(&big), 14);
    assert_eq!(f, BRAKE | COMMAND_TIMEOUT | TRIPPED | COMMAND_REFUSED);
    // A fresh Track command does not re-enable a tripped drive: it stays off, no torque.
    let mut track = hold_command(&p, 7);
    track.mode = JointMode::Track as u8;
    let f = flags(&mut p, Some(&track), 15);
    assert_eq!(f, BRAKE | TRIPPED);
    assert_eq!(
        why_off(f),
        Some("tripped, awaiting re-enable at the measured pose")
    );
    assert_eq!(p.truth().motor_torque, Vector3::zeros());
    assert_eq!(flags(&mut p, Some(&track), 16), BRAKE | TRIPPED);
    // A fresh SafeHold (the joint stage holding where it measures the joints) re-enables them
    // and clears the latch; Track then keeps them on.
    let mut safe = hold_command(&p, 8);
    safe.mode = JointMode::SafeHold as u8;
    assert_eq!(flags(&mut p, Some(&safe), 17), ENABLED);
    assert_eq!(flags(&mut p, Some(&track), 18), ENABLED);
    // Commanded off while on is no trip: a later Track command turns them back on.
    assert_eq!(flags(&mut p, Some(&off), 19), BRAKE | COMMANDED_OFF);
    assert_eq!(flags(&mut p, Some(&track), 20), ENABLED);
}

#[test]
fn bad_commands_are_rejected_by_reason_and_not_applied() {
    let mut p = Plant::new(&quiet()).unwrap();
    let good = hold_command(&p, 1);
    let mut nan = good;
    nan.torque_nm[1] = f64::NAN;
    let mut count = good;
    count.count = 7;
    let mut big = good;
    big.torque_nm[2] = 1e4;
    let mut code = good;
    code.mode = 42;
    for c in [nan, count, big, code] {
        p.step(&Inputs { command: Some(&c) }, MonoTime(0));
        assert!(!p.truth().drive_enabled);
    }
    let r = p.counters().rejections;
    assert_eq!(r[Reject::NonFinite as usize], 1);
    assert_eq!(r[Reject::BadCount as usize], 1);
    assert_eq!(r[Reject::OutOfRange as usize], 1);
    assert_eq!(r[Reject::BadCode as usize], 1);
}

#[test]
fn emg_rms_follows_the_baseline_activation() {
    let mut c = Config::default();
    c.noise.emg_v = 0.0;
    c.patient.baseline_activation = [0.1, 0.2, 0.3, 0.05, 0.0, 0.4];
    let mut p = Plant::new(&c).unwrap();
    let mut ss = [0.0f64; 6];
    let mut n = 0usize;
    for k in 0..12_000u64 {
        if let Some(e) = p.step(&Inputs::default(), MonoTime(k * MS)).emg
            && k > 2000
        {
            for row in e.counts.iter().take(usize::from(e.samples)) {
                for (acc, count) in ss.iter_mut().zip(row) {
                    let v = f64::from(*count) * device::EMG_VOLTS_PER_COUNT;
                    *acc += v * v;
                }
                n += 1;
            }
        }
    }
    for (m, sum) in ss.iter().enumerate() {
        let rms = (sum / n as f64).sqrt();
        let want = c.patient.baseline_activation[m] * c.patient.mvc_emg_v;
        assert!(
            (rms - want).abs() < 0.05 * want + 1e-6,
            "muscle {m}: {rms} vs {want}"
        );
    }
}

#[test]
fn same_seed_gives_bit_identical_streams() {
    let run = || {
        let mut p = Plant::new(&Config::default()).unwrap();
        let mut h = 0u64;
        for k in 0..500u64 {
            let o = p.step(&Inputs::default(), MonoTime(k * MS));
            let s = o.joint_state.unwrap();
            h = h.wrapping_mul(31).wrapping_add(s.angle_rad[0].to_bits());
            if let Some(i) = o.imu {
                h = h.wrapping_mul(31).wrapping_add(i.gyro_counts[1] as u64);
            }
        }
        h
    };
    assert_eq!(run(), run());
}

#[test]
fn braked_chain_without_commands_sinks_slowly_not_freely() {
    let mut c = quiet();
    c.initial_angle_rad = [0.05, -0.1, 0.05];
    let mut p = Plant::new(&c).unwrap();
    for k in 0..500 {
        p.step(&Inputs::default(), MonoTime(k * MS));
    }
    // Half a second with brakes only: the joints move, but far less than a free fall would.
    let t = p.truth();
    assert!(t.velocity.norm() < 0.5, "{}", t.velocity);
}

#[test]
fn deferred_sensors_are_the_same_samples_taken_later_and_none_is_lost() {
    // A process steps, publishes the joint state, and takes the sensors half a period later;
    // lock-step takes them at the tick. Same physics, same samples, later stamps.
    let mut lock = Plant::new(&Config::default()).unwrap();
    let mut proc = Plant::new(&Config::default()).unwrap();
    let (mut imus, mut emg_samples) = (0, 0);
    for k in 0..1000u64 {
        let a = lock.step(&Inputs::default(), MonoTime(k * MS));
        let b = proc.step_deferred(&Inputs::default(), MonoTime(k * MS));
        assert!(b.imu.is_none() && b.foot.is_none() && b.emg.is_none());
        assert_eq!(a.joint_state, b.joint_state);
        assert_eq!(proc.sensors_due(), a.imu.is_some(), "tick {k}");
        let s = proc.sensors(MonoTime(k * MS + MS / 2));
        assert!(!proc.sensors_due());
        match (a.imu, s.imu) {
            (Some(x), Some(y)) => {
                imus += 1;
                assert_eq!(x.gyro_counts, y.gyro_counts);
                assert_eq!(x.accel_counts, y.accel_counts);
                assert_eq!(y.header.origin_ns, x.header.origin_ns + MS / 2);
            }
            (None, None) => {}
            other => panic!("tick {k}: {other:?}"),
        }
        if let (Some(x), Some(y)) = (a.emg, s.emg) {
            assert_eq!(x.samples, y.samples);
            assert_eq!(x.counts, y.counts);
            emg_samples += y.samples as u64;
        }
        assert_eq!(a.foot.is_some(), s.foot.is_some());
    }
    assert_eq!(imus, 120);
    // Every 1 kHz EMG sample is in some batch (the last batch may still be open).
    assert!((990..=1000).contains(&emg_samples), "{emg_samples}");
    // Nothing due: nothing comes.
    assert!(proc.sensors(MonoTime(2000 * MS)).imu.is_none());
    // A sample not taken before the next tick is still taken, not dropped.
    let mut p = Plant::new(&Config::default()).unwrap();
    let _ = p.step_deferred(&Inputs::default(), MonoTime(0));
    assert!(p.sensors_due());
    let _ = p.step_deferred(&Inputs::default(), MonoTime(MS));
    assert!(p.sensors(MonoTime(MS + MS / 2)).imu.is_some());
}

#[test]
fn the_sensor_offset_must_leave_the_period_room() {
    for ok in [0.0, 0.5, 0.9] {
        let c = Config {
            sensor_offset_ms: ok,
            ..Config::default()
        };
        assert!(c.validate().is_ok(), "{ok}");
    }
    for bad in [-0.1, 0.95, f64::NAN] {
        let c = Config {
            sensor_offset_ms: bad,
            ..Config::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "sensor_offset_ms", "{bad}");
    }
}

#[test]
fn the_drive_watchdog_counts_plant_periods_so_a_plant_stall_is_no_command_timeout() {
    let mut p = Plant::new(&quiet()).unwrap();
    let cmd = hold_command(&p, 1);
    p.step(
        &Inputs {
            command: Some(&cmd),
        },
        MonoTime(0),
    );
    assert!(p.truth().drive_enabled);
    // The plant process wakes 6 ms late (descheduled): one period of the simulated world has
    // passed, the command is one period old, the drives stay on.
    let s = p
        .step(&Inputs::default(), MonoTime(6 * MS))
        .joint_state
        .unwrap();
    assert!(p.truth().drive_enabled);
    assert_eq!(s.drive_flags, exo_types::drive::ENABLED);
    // Three periods without a command trip them, whatever the clock says.
    for k in 0..2 {
        p.step(&Inputs::default(), MonoTime((7 + k) * MS));
    }
    let s = p
        .step(&Inputs::default(), MonoTime(7 * MS))
        .joint_state
        .unwrap();
    assert!(!p.truth().drive_enabled);
    use exo_types::drive::*;
    assert_eq!(s.drive_flags, BRAKE | COMMAND_TIMEOUT | TRIPPED);
}
