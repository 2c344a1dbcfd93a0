//! The synergy process: `exo-synergy --domain NAME [--config FILE]`.
fn main() -> std::process::ExitCode {
    exo_synergy::process::main()
}
