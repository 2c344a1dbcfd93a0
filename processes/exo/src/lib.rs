//! # exo: the exo-pipeline command line
//!
//! `exo run` launches the six processes and supervises them; `exo simulate` runs the same
//! stages in lock-step in one process; `exo config` shows and checks configurations;
//! `exo stage NAME` is how `exo run` starts each child (one binary, six processes, each named
//! on its command line).

pub mod arm;
pub mod bench;
pub mod cli;
pub mod command;
pub mod imu;
pub mod sts;
pub mod summary;
pub mod synergy;
pub mod threads;
pub mod transport;

use exo_runtime::process::exit;
use std::process::ExitCode;

/// Runs a parsed command line; returns the documented exit status.
pub fn run_cli(cli: cli::Cli) -> ExitCode {
    use cli::Command;
    if !matches!(
        cli.command,
        Command::Stage(_)
            | Command::BenchPeer(_)
            | Command::UdsStage(_)
            | Command::BenchHog
            | Command::Inject(_)
    ) {
        exo_runtime::args::init_logging(cli.verbose);
    }
    let result = match &cli.command {
        Command::Run(a) => return command::run::execute(&cli, a),
        Command::Stage(s) => return command::stage::execute(&cli, s),
        Command::Bench(a) => return command::bench::execute(&cli, a),
        Command::BenchPeer(a) => return command::bench::peer(&cli, a),
        Command::UdsStage(a) => return command::bench::uds_stage(&cli, a),
        Command::BenchHog => return command::bench::hog(),
        Command::Inject(a) => return command::inject::execute(&cli, a),
        Command::Set(a) => {
            return match command::set::execute(&cli, a) {
                Ok(code) => ExitCode::from(code),
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::from(exit::CONFIG)
                }
            };
        }
        Command::Simulate(a) => command::simulate::execute(&cli, a),
        Command::Config(c) => command::config::execute(&cli, c),
        Command::Imu(cli::ImuCommand::Fuse(a)) => command::imu::execute(a),
        Command::Imu(cli::ImuCommand::Sts(a)) => command::sts::execute(a),
        Command::Synergy(c) => command::synergy::execute(&cli, c),
        Command::Phantom(a) => command::arm::phantom(&cli, a),
        Command::Calibrate(a) => command::arm::calibrate(a),
        Command::Track(a) => command::arm::track(&cli, a),
        Command::Fastrak(cli::FastrakCommand::Record(a)) => command::arm::record(&cli, a),
        Command::Arm(cli::ArmCommand::Ik(a)) => command::arm7::ik(a),
        Command::Arm(cli::ArmCommand::Sweep(a)) => command::arm7::sweep(a),
        Command::Arm(cli::ArmCommand::Reach(a)) => command::arm7::reach(&cli, a),
    };
    match result {
        Ok(()) => ExitCode::from(exit::OK),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::CONFIG)
        }
    }
}
