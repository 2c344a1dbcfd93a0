//! Service names of the chain. The runtime prefixes each with the run's domain, so two pipelines
//! on one machine never share a service. Each data topic is paired with an event service named
//! `<topic>/event` that its publisher notifies, so consumers sleep until data arrives.

/// Raw IMU samples from the device (or the plant) to acquisition.
pub const RAW_IMU: &str = "device/imu";
/// Raw foot load cells from the device (or the plant) to acquisition.
pub const RAW_FOOT: &str = "device/foot";
/// Raw EMG batches from the ADC (or the plant) to acquisition.
pub const RAW_EMG: &str = "device/emg";
/// Validated IMU samples, acquisition to fusion.
pub const IMU: &str = "acq/imu";
/// Validated foot loads, acquisition to fusion.
pub const FOOT: &str = "acq/foot";
/// Validated EMG, acquisition to synergy.
pub const EMG: &str = "acq/emg";
/// Validated FASTRAK frames, acquisition to fusion.
pub const TRACKER: &str = "acq/tracker";
/// Arm joint angles from the tracker, fusion to cartesian (upper-limb profile).
pub const ARM: &str = "fusion/arm";
/// The simulated arm's true joint angles, plant to the supervisor (upper-limb profile).
pub const ARM_TRUTH: &str = "sim/arm_truth";
/// The tracked arm against the exoskeleton's pose, cartesian to the supervisor (upper limb).
pub const ARM_DEVIATION: &str = "cartesian/arm_deviation";
/// Joint encoder states, plant/drives to the joint stage (its only subscriber: a 1 kHz topic).
pub const JOINT_STATE: &str = "drive/joint_state";
/// Every joint state again, off the 1 kHz loop: for fusion, the supervisor, the bench.
pub const JOINT_STATE_COPY: &str = "drive/joint_state_copy";
/// Body state, fusion to cartesian.
pub const BODY_STATE: &str = "fusion/body_state";
/// Patient intent, synergy to cartesian.
pub const INTENT: &str = "synergy/intent";
/// Joint references, cartesian to joint.
pub const JOINT_REFERENCE: &str = "cartesian/joint_reference";
/// Task references and estimates, cartesian to the recorder.
pub const TASK_STATE: &str = "cartesian/task_state";
/// Torque commands, joint to plant/drives (their only subscriber: a 1 kHz topic).
pub const JOINT_COMMAND: &str = "joint/command";
/// Every torque command again, off the 1 kHz loop: for the supervisor, the bench.
pub const JOINT_COMMAND_COPY: &str = "joint/command_copy";
/// Supervisor and therapist commands.
pub const CONTROL: &str = "supervisor/control";
/// Therapist settings (`exo set`) to cartesian.
pub const SETTINGS: &str = "therapist/settings";
/// The therapist's emergency stop and its release (the console, exo stop) to the joint stage.
pub const STOP: &str = "therapist/stop";

/// The heartbeat topic of a stage: `status/<stage>`.
pub fn status(stage: crate::Stage) -> String {
    format!("status/{}", stage.lower())
}
