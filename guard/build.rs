fn main() {
    // A no_std binary still starts through the C runtime on the host; link libc for
    // `__libc_start_main`, `memcpy` and `memset`. Bare-metal targets get those from
    // compiler_builtins and have no C runtime.
    if std::env::var("CARGO_CFG_TARGET_OS").is_ok_and(|os| os != "none") {
        println!("cargo:rustc-link-lib=c");
    }
}
