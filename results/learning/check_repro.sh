#!/bin/sh
# Re-run the short HACO run of results/learning/repro_haco_2k and check that its eval.json
# and windows.jsonl come out bit for bit the same (the determinism of the full runs, at a
# few minutes' cost). From the repository root: results/learning/check_repro.sh
set -eu
here=$(cd "$(dirname "$0")" && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cargo build --release --bin rail
rail=./target/release/rail
[ -n "${CARGO_TARGET_DIR:-}" ] && rail="$CARGO_TARGET_DIR/release/rail"
"$rail" train --algo haco --steps 2000 --batch 256 --observation v2 --obs-norm --threads 1 --quiet \
    --checkpoint-every 1000 --out "$tmp/run"
"$rail" eval --run "$tmp/run" --scenes 10 --attacks none --quiet > /dev/null
cmp "$tmp/run/eval.json" "$here/repro_haco_2k/eval.json"
cmp "$tmp/run/windows.jsonl" "$here/repro_haco_2k/windows.jsonl"
echo "repro_haco_2k: eval.json and windows.jsonl reproduced bit for bit"
