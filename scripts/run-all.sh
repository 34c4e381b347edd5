#!/usr/bin/env bash
# The main job on the built-in defaults: build, generate the paper's data set, and drive the
# simulated robot along every reference. Results go to results/.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
RESULTS="${RESULTS:-results}"
mkdir -p "$RESULTS"

echo "==> building (release)"
cargo build --release -p bridge
KMPC="$CARGO_TARGET_DIR/release/kmpc"

echo "==> data set: 20,000 trajectories x 200 steps at 0.02 s (paper §5.1)"
"$KMPC" dataset --out data/paper

for ref in circle double-lane-change square figure-eight; do
  echo "==> open-loop feed-forward on the $ref reference"
  "$KMPC" simulate --reference "$ref" --out "$RESULTS/simulate-$ref.csv"
done
echo "==> done: data in data/paper, results in $RESULTS/"
