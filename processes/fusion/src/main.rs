//! The fusion process: `exo-fusion --domain NAME [--config FILE]`.
fn main() -> std::process::ExitCode {
    exo_fusion::process::main()
}
