//! The host side of the firmware diff: runs the stream through `Rail` and prints the
//! header and one bit-pattern line per tick, exactly as the firmware image does over
//! semihosting (and as `examples/firmware_loop.rs --bits` does from the root package).
//!
//! `cargo run -p rail-stream --example bits > host.txt`
//!
//! It depends only on rail-core and rail-stream, so `.ci/firmware.sh` builds it in
//! seconds.

use rail_core::Rail;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut rail: Rail = Rail::new(rail_stream::config()?)?;
    println!("{}", rail_stream::HEADER);
    for i in 0..rail_stream::LEN {
        let (input, takeover) = rail_stream::tick(i);
        let out = rail.step(&input);
        let fb = rail.feedback(takeover);
        let line = rail_stream::line(&out, &fb).map_err(|_| "bit-pattern line overflowed its buffer")?;
        println!("{line}");
    }
    println!("# host: size_of::<Rail>() = {} B", core::mem::size_of::<Rail>());
    Ok(())
}
