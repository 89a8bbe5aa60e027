#!/usr/bin/env bash
# `rail experiment --backend slurm` for real: start the single-node cluster
# (scripts/slurm-single-node.sh), run the quick Table I once through Slurm and once
# locally, and check that both give the same table bit for bit. Needs root (the cluster's
# daemons). Usage: scripts/check-slurm-backend.sh [path/to/rail]
set -euo pipefail
cd "$(dirname "$0")/.."
rail=${1:-}
if [ -z "$rail" ]; then
  cargo build --release --bin rail
  rail="${CARGO_TARGET_DIR:-target}/release/rail"
fi
rail=$(realpath "$rail")
scripts/slurm-single-node.sh start
tmp=$(mktemp -d /tmp/rail-slurm-check.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
"$rail" experiment table1 --quick --root "$tmp/slurm" --backend slurm --quiet > "$tmp/slurm.out"
"$rail" experiment table1 --quick --root "$tmp/local" --quiet > "$tmp/local.out"
for f in table1/table.json table1/table.md; do
  cmp "$tmp/slurm/quick/$f" "$tmp/local/quick/$f"
done
grep -q "#SBATCH --array=0-6" "$tmp/slurm/quick/slurm/table1.sbatch"
# Resubmitting a finished experiment submits nothing and rebuilds the same table.
"$rail" experiment table1 --quick --root "$tmp/slurm" --backend slurm --quiet > "$tmp/again.out"
grep -q "7 jobs (7 done)" "$tmp/again.out"
cmp "$tmp/slurm/quick/table1/table.json" "$tmp/local/quick/table1/table.json"
echo "slurm backend: the quick Table I through a Slurm array equals the local run"
