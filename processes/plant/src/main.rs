//! The plant process: `exo-plant --domain NAME [--config FILE]`.
fn main() -> std::process::ExitCode {
    exo_plant::process::main()
}
