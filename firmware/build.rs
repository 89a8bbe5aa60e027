//! Puts the right `memory.x` on the linker's search path for the target being built
//! (cortex-m-rt's `link.x` includes it).
use std::{env, fs, path::PathBuf};

fn main() {
    let target = env::var("TARGET").unwrap_or_default();
    // Both supported targets run on QEMU's MPS2 boards (AN386 for the M4F, AN385 for the
    // M3), which share one memory map; a real board adds its own file here.
    let memory = match target.as_str() {
        "thumbv7em-none-eabihf" | "thumbv7m-none-eabi" => "memory-mps2.x",
        other => panic!("rail-firmware: no memory map for target `{other}` (add one in build.rs)"),
    };
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::copy(memory, out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed={memory}");
    println!("cargo:rerun-if-changed=build.rs");
}
