//! The acquisition process: `exo-acquisition --domain NAME [--config FILE]`.
fn main() -> std::process::ExitCode {
    exo_acquisition::process::main()
}
