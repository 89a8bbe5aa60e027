#!/usr/bin/env bash
# Firmware integration check: rail-core on an emulated Cortex-M4F and
# Cortex-M3, bit for bit against the host, and the C ABI from a C program.
#
# 1. installs what it needs (rustup targets, qemu-system-arm) if missing;
# 2. runs the rail-stream input on the host (cargo run -p rail-stream --example bits);
# 3. builds firmware/ in release for thumbv7em-none-eabihf and thumbv7m-none-eabi, runs
#    both under QEMU (mps2-an386 Cortex-M4, mps2-an385 Cortex-M3, -icount shift=0) and
#    diffs their bit-pattern lines with the host's (NaN already printed as one class);
# 4. builds rail-ffi's staticlib, compiles rail-ffi/tests/c/stream_test.c with the
#    system cc, runs it and diffs it with the host; builds the no_std staticlib for
#    the M4F; checks that rail-ffi/include/rail.h is what cbindgen generates;
# 5. prints the budgets (instructions per step, flash, RAM, size of the controller).
#
# Exit status non-zero on any mismatch or failure. Idempotent; a warm run takes well
# under a minute. FIRMWARE_ENFORCE_BUDGET=1 also fails when the worst M4F step exceeds
# 15,000 instructions or the in-place construction needs more than 8 KB of stack;
# FIRMWARE_SKIP_HEADER=1 skips the header test (when the caller runs `cargo test -p
# rail-ffi` anyway).
set -euo pipefail

cd "$(dirname "$0")/.."
ROOT=$(pwd)
TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
OUT=$TARGET_DIR/firmware-ci
mkdir -p "$OUT"
BUDGET=15000
# Stack for building the controller in place (Rail::default_in + reconfigure). A copy of
# the ~21 KB model on the stack, which the in-place path exists to avoid, exceeds it.
STACK_BUDGET=8192
LEN_EXPECTED=480

say() { printf '\n== %s\n' "$*"; }
die() { printf 'firmware.sh: FAIL: %s\n' "$*" >&2; exit 1; }

say "tools"
for t in thumbv7em-none-eabihf thumbv7m-none-eabi; do
    if ! rustup target list --installed | grep -qx "$t"; then
        rustup target add "$t"
    fi
done
if ! command -v qemu-system-arm >/dev/null 2>&1; then
    SUDO=
    if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends qemu-system-arm >/dev/null
fi
command -v cc >/dev/null 2>&1 || die "no system C compiler (cc)"
qemu-system-arm --version | head -1

# Lines starting with '#' are comments (header, budgets) and not part of the diff.
# NaN compares as a class: the printers already map every NaN to 7fc00000
# (rail_stream::bits, the C test's bits); as a second guard any 8-digit hex word with an
# all-ones exponent and a nonzero mantissa is mapped there too (infinities kept).
body() {
    grep -v '^#' "$1" | sed -E 's/\b(7f|ff)800000\b/INF\1/g; s/\b(7f|ff)[89a-f][0-9a-f]{5}\b/7fc00000/g; s/INF(7f|ff)/\1800000/g'
}

# Compare two runs bit for bit (NaN as a class, see `body`); every other value,
# including -0.0, subnormals and infinities, must match exactly.
compare() {
    local want=$1 got=$2 what=$3 n
    n=$(body "$got" | wc -l)
    [ "$n" -eq "$LEN_EXPECTED" ] || die "$what printed $n lines, expected $LEN_EXPECTED ($got)"
    if ! diff -u <(body "$want") <(body "$got") >"$OUT/diff.txt"; then
        head -20 "$OUT/diff.txt" >&2
        die "$what differs from the host (full diff: $OUT/diff.txt)"
    fi
    echo "$what: $n lines identical to the host"
}

say "host reference"
cargo run -q -p rail-stream --example bits >"$OUT/host.txt"
echo "host: $(body "$OUT/host.txt" | wc -l) lines"

say "firmware images"
# The firmware crate is outside the workspace and has its own target folder and
# .cargo/config.toml: build it from its own directory.
(
    cd firmware
    env -u CARGO_TARGET_DIR cargo build -q --release --target thumbv7em-none-eabihf
    env -u CARGO_TARGET_DIR cargo build -q --release --target thumbv7m-none-eabi
)
M4=$ROOT/firmware/target/thumbv7em-none-eabihf/release/rail-firmware
M3=$ROOT/firmware/target/thumbv7m-none-eabi/release/rail-firmware

run_qemu() { # cpu machine image output
    local rc=0
    timeout 120 qemu-system-arm -cpu "$1" -machine "$2" -nographic -monitor none -serial none \
        -icount shift=0 -semihosting-config enable=on,target=native -kernel "$3" \
        </dev/null >"$4" || rc=$?
    [ "$rc" -eq 0 ] || { tail -3 "$4" >&2; die "$1 image on $2 exited with status $rc"; }
}
run_qemu cortex-m4 mps2-an386 "$M4" "$OUT/m4f.txt"
compare "$OUT/host.txt" "$OUT/m4f.txt" "Cortex-M4F (thumbv7em-none-eabihf, QEMU mps2-an386)"
run_qemu cortex-m3 mps2-an385 "$M3" "$OUT/m3.txt"
compare "$OUT/host.txt" "$OUT/m3.txt" "Cortex-M3 soft-float (thumbv7m-none-eabi, QEMU mps2-an385)"

say "C ABI"
cargo build -q --release -p rail-ffi --features stream
cc -std=c11 -Wall -Wextra -Werror -pedantic -O2 -DRAIL_FFI_STREAM -I rail-ffi/include \
    rail-ffi/tests/c/stream_test.c "$TARGET_DIR/release/librail_ffi.a" \
    -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc -o "$OUT/stream_test"
"$OUT/stream_test" >"$OUT/c.txt" || { tail -3 "$OUT/c.txt" >&2; die "C test failed"; }
compare "$OUT/host.txt" "$OUT/c.txt" "C test (rail-ffi staticlib, system cc)"
# The same sources as a no_std staticlib for the microcontroller.
cargo build -q --release -p rail-ffi --target thumbv7em-none-eabihf --no-default-features --features panic-halt
echo "no_std staticlib: $(du -h "$TARGET_DIR/thumbv7em-none-eabihf/release/librail_ffi.a" | cut -f1) for thumbv7em-none-eabihf"
if [ "${FIRMWARE_SKIP_HEADER:-0}" != 1 ]; then
    cargo test -q -p rail-ffi --lib header_is_up_to_date >"$OUT/header.txt" 2>&1 ||
        { tail -5 "$OUT/header.txt" >&2; die "rail-ffi/include/rail.h is out of date"; }
    echo "rail-ffi/include/rail.h is up to date"
fi

say "budgets"
for f in m4f m3; do
    echo "[$f]"
    grep '^# icount\|^# memory' "$OUT/$f.txt" | sed 's/^# /  /'
done
echo "[host] $(grep '^# host' "$OUT/host.txt" | sed 's/^# host: //')"
if command -v size >/dev/null 2>&1; then
    echo "[sections, Cortex-M4F image]"
    size -A "$M4" | grep -E '^\.(vector_table|text|rodata|data|bss|uninit) ' | sed 's/^/  /'
fi
worst=$(sed -n 's/^# icount step: worst \([0-9]*\) insns.*/\1/p' "$OUT/m4f.txt")
[ -n "$worst" ] || die "no instruction count in the Cortex-M4F output"
if [ "$worst" -le "$BUDGET" ]; then
    echo "worst Cortex-M4F step: $worst instructions, within the $BUDGET budget"
else
    echo "worst Cortex-M4F step: $worst instructions, OVER the $BUDGET budget"
    [ "${FIRMWARE_ENFORCE_BUDGET:-0}" != 1 ] || die "instruction budget exceeded"
fi
stack=$(sed -n 's/.*stack high-water [0-9]*: construction \([0-9]*\),.*/\1/p' "$OUT/m4f.txt")
[ -n "$stack" ] || die "no construction stack figure in the Cortex-M4F output"
if [ "$stack" -le "$STACK_BUDGET" ]; then
    echo "Cortex-M4F construction stack: $stack B, within the $STACK_BUDGET B budget"
else
    echo "Cortex-M4F construction stack: $stack B, OVER the $STACK_BUDGET B budget"
    [ "${FIRMWARE_ENFORCE_BUDGET:-0}" != 1 ] || die "construction stack budget exceeded"
fi
say "firmware checks passed"
