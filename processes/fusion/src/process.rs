//! The process around the stage.
/// Runs the process.
pub fn main() -> std::process::ExitCode { std::process::ExitCode::FAILURE }
