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

step "python test dependencies"
python3 -m pip install --quiet --disable-pip-version-check numpy pytest

step "cargo fmt --check"
cargo fmt --all --check

step "cargo clippy --all-targets -- -D warnings"
cargo clippy --workspace --all-targets -- -D warnings

step "cargo test --workspace"
cargo test --workspace

step "cargo build -p bridge (kmpc for the Python tests)"
cargo build -p bridge

step "pytest tests/python"
python3 -m pytest -q tests/python

echo
echo "all tests passed"
