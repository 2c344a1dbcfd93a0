//! The cartesian process: `exo-cartesian --domain NAME [--config FILE]`.
fn main() -> std::process::ExitCode {
    exo_cartesian::process::main()
}
