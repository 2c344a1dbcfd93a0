//! Acquisition on the chain (`exo_types::topology`): every raw sample that arrived, one step
//! each, in the order their consumers wake (the IMU first: fusion's trigger; EMG next:
//! synergy's; the loads last, fusion reads them as a latest value). On the upper limb the
//! FASTRAK driver's thread publishes the tracker frames itself (a device, not a node); on the
//! lower limb's devices the MTi's and the Trigno's readers publish the IMU samples and the EMG
//! frames, and the node takes only the raw streams still on a topic ([`Raw`]).

use crate::Acquisition;
use exo_types::topology::{Io, Node, Topic};
use exo_types::{MonoTime, RawEmg, RawFootLoad, RawImu};

/// Which raw streams the node takes from topics (the others come from device drivers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Raw {
    /// The raw IMU topic.
    pub imu: bool,
    /// The raw EMG topic.
    pub emg: bool,
    /// The raw foot-load topic.
    pub foot: bool,
}

impl Raw {
    /// Every raw stream on a topic (the simulated plant's chain).
    pub const ALL: Raw = Raw {
        imu: true,
        emg: true,
        foot: true,
    };
}

impl Node for Acquisition {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        self.tick_raw(io, now, Raw::ALL);
    }
}

impl Acquisition {
    /// One tick of the raw streams `raw` names (a stream a driver publishes is never taken).
    pub fn tick_raw(&mut self, io: &mut dyn Io, now: MonoTime, raw: Raw) {
        while raw.imu
            && let Some(m) = io.take_as::<RawImu>(Topic::RawImu)
        {
            let inputs = crate::Inputs {
                imu: Some(&m),
                ..crate::Inputs::default()
            };
            if let Some(s) = self.step(&inputs, now).imu {
                io.send(Topic::Imu, s);
            }
        }
        while raw.emg
            && let Some(m) = io.take_as::<RawEmg>(Topic::RawEmg)
        {
            let inputs = crate::Inputs {
                emg: Some(&m),
                ..crate::Inputs::default()
            };
            if let Some(s) = self.step(&inputs, now).emg {
                io.send(Topic::Emg, s);
            }
        }
        while raw.foot
            && let Some(m) = io.take_as::<RawFootLoad>(Topic::RawFoot)
        {
            let inputs = crate::Inputs {
                foot: Some(&m),
                ..crate::Inputs::default()
            };
            if let Some(s) = self.step(&inputs, now).foot {
                io.send(Topic::Foot, s);
            }
        }
    }
}
