//! Synergy on the chain (`exo_types::topology`): every EMG frame that arrived (its trigger, a
//! queue: every sample feeds the filters) through the stage, a patient intent published per
//! frame; a change of the intent's source (network or admittance) is noted.

use crate::Synergy;
use exo_types::topology::{Io, Node, Topic};
use exo_types::{EmgFrame, MonoTime};

impl Node for Synergy {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        while let Some(f) = io.take_as::<EmgFrame>(Topic::Emg) {
            let before = self.source();
            if let Some(i) = self.step(&crate::Inputs { emg: Some(&f) }, now).intent {
                if self.source() != before {
                    io.note(format_args!(
                        "patient intent source changed from {} to {}",
                        before.name(),
                        self.source().name()
                    ));
                }
                io.send(Topic::Intent, i);
            }
        }
    }
}
