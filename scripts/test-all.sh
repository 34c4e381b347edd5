#!/usr/bin/env bash
# Sets up what the tests need and runs all of them: formatting, lints, the Rust tests and the
# Python tests. Exits non-zero when anything fails.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"

step() { printf '\n==> %s\n' "$*"; }

step "toolchain components"
if command -v rustup >/dev/null 2>&1; then
  rustup component add rustfmt clippy >/dev/null 2>&1 || true
fi

step "python test dependencies (numpy, pytest, mcap, lz4; iceoryx2 for the intruder of tests/e2e; websockets and foxglove-schemas-protobuf for the live view and the Foxglove messages; rosbags for the rosbag2 import; cyclonedds for the ROS 2 peer of the bridge test)"
python3 -m pip install --quiet --disable-pip-version-check numpy pytest mcap lz4 iceoryx2==0.10.0 websockets foxglove-schemas-protobuf rosbags==0.11.9 cyclonedds==11.0.1

step "cargo fmt --check"
cargo fmt --all --check

step "cargo clippy --all-targets -- -D warnings"
cargo clippy --workspace --all-targets -- -D warnings

step "kmpc and kmpcd without their default features (live view, zstd), as scripts/run-all.sh builds them: lints and kmpcd's unit tests"
cargo clippy -p kmpc -p kmpcd --no-default-features --all-targets -- -D warnings
cargo test -p kmpcd --no-default-features --lib

step "the crate graph: the bus depends on iceoryx2 and serde only, clap and plotters in kmpc only"
bash scripts/check-layers.sh

step "cargo test --workspace"
# CI explores the same property-test cases every run (a fixed seed); elsewhere each run draws new ones
if [[ "${CI:-}" == "true" ]]; then export PROPTEST_RNG_SEED="${PROPTEST_RNG_SEED:-20261221}"; fi
cargo test --workspace

step "kmpc, kmpcd and kmpc-ros2 for the Python tests (built by cargo test for their integration tests)"
# a separate `cargo build` would resolve other features and build the dependencies again
for bin in kmpc kmpcd kmpc-ros2; do
  [[ -x "$CARGO_TARGET_DIR/debug/$bin" ]] || { echo "cargo test did not build $bin" >&2; exit 1; }
done
export KMPC_PROFILE=debug

step "pytest tests/python (data files, MCAP logs, the tutorial)"
python3 -m pytest -q tests/python

step "the Python package: pip install './python[train]' in a fresh venv, then pytest python/tests"
bash python/ci.sh

step "kmpc soak: 60 s of the real-time plant and kmpcd at 20 Hz, logging, no hogs (fails on a missed deadline)"
"$CARGO_TARGET_DIR/debug/kmpc" soak --duration 60 --hogs 0

if rustup run nightly rustc --version >/dev/null 2>&1; then step "fuzz targets, a few seconds each (nightly; scripts/fuzz.sh)"; bash scripts/fuzz.sh --smoke; fi

echo
echo "all tests passed"
