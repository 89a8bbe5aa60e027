//! The `rail` command line, built from this crate alone (the workspace's `rail` binary
//! is the same program).
fn main() -> std::process::ExitCode {
    rail_train::cli::main()
}
