#!/usr/bin/env bash
# The cargo-fuzz targets of fuzz/ (docs/benchmarks.md, "Fuzzing"), on nightly.
#
#   bash scripts/fuzz.sh --smoke            every target for a few seconds (CI)
#   bash scripts/fuzz.sh --runs 1000000     every target for that many executions
#   bash scripts/fuzz.sh --time 600         every target for that many seconds
#   ... [TARGET ...]                        only these targets
#
# Each target starts from its committed seeds (fuzz/seeds/TARGET) and the corpus it grew
# before (fuzz/corpus/TARGET, git-ignored); a crash is written to fuzz/artifacts/TARGET and
# fails the script. One process per target (no -jobs), 1 s per input at most, 512 MB of memory.
# Without a nightly toolchain it says so and exits 0. Installs cargo-fuzz when it is missing.
# SMOKE_SECONDS (default 5) sets the smoke run's time per target; FUZZ_NICE (default 10) the
# niceness of the long runs; FUZZ_TARGET_DIR the build directory (default fuzz/target).
set -euo pipefail
cd "$(dirname "$0")/.."

mode=""
amount=""
targets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --smoke) mode=smoke ;;
    --runs) mode=runs; amount="${2:?--runs needs a number}"; shift ;;
    --time) mode=time; amount="${2:?--time needs seconds}"; shift ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) targets+=("$1") ;;
  esac
  shift
done
if [ -z "$mode" ]; then
  echo "usage: bash scripts/fuzz.sh --smoke | --runs N | --time SECONDS [TARGET ...]" >&2
  exit 2
fi

if ! command -v rustup >/dev/null 2>&1 || ! rustup run nightly rustc --version >/dev/null 2>&1; then
  echo "fuzz.sh: no nightly toolchain (cargo-fuzz needs one: rustup toolchain install nightly); skipping the fuzz targets"
  exit 0
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "fuzz.sh: installing cargo-fuzz"
  cargo install cargo-fuzz
fi

# the fuzz crate has its own workspace and target directory (fuzz/target, or FUZZ_TARGET_DIR),
# whatever the caller's CARGO_TARGET_DIR
unset CARGO_TARGET_DIR
cd fuzz
target_dir="${FUZZ_TARGET_DIR:-$PWD/target}"
export CARGO_TARGET_DIR="$target_dir"
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo +nightly fuzz list)
fi

# -a: debug assertions and overflow checks, as in the stable tests. No sanitizer: the code
# under test is safe Rust (AddressSanitizer would only double the build and the run time).
build_flags=(-a -s none)
limits=(-timeout=1 -rss_limit_mb=512 -malloc_limit_mb=512 -print_final_stats=1)
case "$mode" in
  smoke) run_flags=(-max_total_time="${SMOKE_SECONDS:-5}" -seed=1) ;;
  runs) run_flags=(-runs="$amount") ;;
  time) run_flags=(-max_total_time="$amount") ;;
esac

started=$(date +%s)
cargo +nightly fuzz build "${build_flags[@]}"
echo "fuzz.sh: built ${#targets[@]} targets in $(($(date +%s) - started)) s"
# the built binaries are run directly: `cargo fuzz run` would rebuild whenever a source file
# changed in between, and every target then runs the same build
bin_dir="$target_dir/$(rustc +nightly -vV | sed -n 's/^host: //p')/release"

nice_cmd=()
if [ "$mode" != smoke ]; then
  nice_cmd=(nice -n "${FUZZ_NICE:-10}")
fi
failed=()
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t" "artifacts/$t"
  t0=$(date +%s)
  log="$target_dir/fuzz-$t.log"
  echo "==> $t"
  if "${nice_cmd[@]}" "$bin_dir/$t" -artifact_prefix="artifacts/$t/" "${limits[@]}" \
    "${run_flags[@]}" "corpus/$t" "seeds/$t" >"$log" 2>&1; then
    status=ok
  else
    status=FAILED
    failed+=("$t")
  fi
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || true)
  echo "    $status: ${execs:-?} executions in $(($(date +%s) - t0)) s (log: $log)"
  if [ "$status" = FAILED ]; then
    grep -E 'panicked|ERROR|SUMMARY|Test unit written' "$log" | head -20 | sed 's/^/    /'
  fi
done
echo "fuzz.sh: ${#targets[@]} targets in $(($(date +%s) - started)) s"
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzz.sh: crashes in: ${failed[*]} (inputs in fuzz/artifacts/)" >&2
  exit 1
fi
