//! One module per subcommand.

pub mod arm;
pub mod arm7;
pub mod bench;
pub mod config;
pub mod imu;
pub mod inject;
pub mod run;
pub mod run_arm;
pub mod set;
pub mod simulate;
pub mod stage;
pub mod sts;
pub mod synergy;
