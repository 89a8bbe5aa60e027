fn main() {
    // A no_std binary still starts through the C runtime on the host; link libc for
    // `__libc_start_main`, `memcpy` and `memset`.
    println!("cargo:rustc-link-lib=c");
}
