//! The `rail` command line: `rail demo`, `rail train`, `rail eval`, `rail pendulum`.
//!
//! `cargo run --release -- demo` from the workspace root is the README's main job.
fn main() -> std::process::ExitCode {
    rail_train::cli::main()
}
