//! The joint process: `exo-joint --domain NAME [--config FILE]`.
fn main() -> std::process::ExitCode {
    exo_joint::process::main()
}
