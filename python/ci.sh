#!/usr/bin/env bash
# CI for the Python package: a fresh virtual environment, `pip install './python[train]'` (which
# builds the pyo3 extension with maturin) plus pytest, then the pytest suite against the
# installed package.
#
# Usage: python/ci.sh [PYTEST_ARGS...]
#   KMPC_CI_VENV   where to create the environment (default: target/python-ci-venv; recreated)
#   PYTHON         interpreter for the environment (default: python3)
#   CARGO_TARGET_DIR is honoured (default: target/ at the repository root)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(dirname "$here")"
venv="${KMPC_CI_VENV:-$root/target/python-ci-venv}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"

rm -rf "$venv"
"${PYTHON:-python3}" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
# no wheel cache: PyTorch and its CUDA libraries are several GB, and a copy in the cache
# doubles what this step needs on disk
"$venv/bin/python" -m pip install --quiet --no-cache-dir "$here[train]" pytest
# run from outside the source tree so that `import koopman_mpc` is the installed package
cd "$venv"
"$venv/bin/python" -c 'import koopman_mpc, torch; print("koopman_mpc", koopman_mpc.__version__, "from", koopman_mpc.__file__, "| torch", torch.__version__)'
status=0
"$venv/bin/pytest" -q -p no:cacheprovider "$here/tests" "$@" || status=$?
# in CI the environment (PyTorch with its CUDA libraries, several GB) goes once it has served:
# the main job that runs next does not use it
if [[ "${CI:-}" == "true" ]]; then
  cd "$root"
  rm -rf "$venv"
fi
exit "$status"
