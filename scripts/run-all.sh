#!/usr/bin/env bash
# The main job: from a fresh clone to the paper's results on our plant, on the built-in default
# models. Builds, generates the paper's data set, evaluates the models (Table 3), runs the
# closed-loop experiments (Tables 4-5), runs the last case again as two processes over the bus
# (kmpcd + kmpc plant, logged to MCAP), and writes results/REPORT.md with the figures.
#
#   scripts/run-all.sh            the full job (about 4 minutes on 2 cores, 3 of them the build)
#   scripts/run-all.sh --quick    every stage on small sizes (CI)
#   scripts/run-all.sh --train    also train a deep Koopman model (PyTorch; 10+ minutes more)
#
#   RESULTS=dir   where the results go (default results/)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
QUICK=0
TRAIN=0
for arg in "$@"; do
  case "$arg" in
    --quick) QUICK=1 ;;
    --train) TRAIN=1 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "unknown option $arg (allowed: --quick, --train)" >&2; exit 2 ;;
  esac
done
RESULTS="${RESULTS:-results}"
mkdir -p "$RESULTS"
RESULTS=$(cd "$RESULTS" && pwd)
STAGE=0
stage() { STAGE=$((STAGE + 1)); printf '\n==> [%d/7] %s  (%s)\n' "$STAGE" "$*" "$(date +%T)"; }

stage "checking the tools"
command -v cargo >/dev/null || { echo "cargo not found: install Rust with rustup" >&2; exit 1; }
command -v python3 >/dev/null || { echo "python3 not found" >&2; exit 1; }

stage "building kmpc and kmpcd (release, without the live view and zstd, which the main job does not use)"
# the default features (`cargo build --release -p kmpc -p kmpcd`) add the live view and the
# import of zstd-compressed rosbag2 bags: a fifth more to build
cargo build --release -p kmpc -p kmpcd --no-default-features
BIN="$CARGO_TARGET_DIR/release"
KMPC="$BIN/kmpc"
KMPCD="$BIN/kmpcd"

if [[ $QUICK == 1 ]]; then
  DATA="$RESULTS/data-quick"; TRAJ=2000; DURATION=10
else
  DATA="data/paper"; TRAJ=20000; DURATION=20
fi
stage "data set: $TRAJ trajectories x 200 steps at 0.02 s (paper §5.1)"
"$KMPC" dataset --out "$DATA" --trajectories "$TRAJ"

stage "Table 3: local linearization, EDMD, bilinear EDMD (+ input map)"
OUT="$RESULTS/table3"
EXTRA_MODELS=""
if [[ $TRAIN == 1 ]]; then
  echo "training a deep Koopman model (python -m koopman_mpc.train, preset paper-tuned)"
  VENV="$ROOT/python/.venv"
  [[ -x "$VENV/bin/python" ]] || python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet "$ROOT/python[train]"
  TRAIN_CONFIG=python/configs/paper-tuned.toml
  [[ $QUICK == 1 ]] && TRAIN_CONFIG=python/configs/fast.toml
  mkdir -p "$OUT"
  "$VENV/bin/python" -m koopman_mpc.train --config "$TRAIN_CONFIG" --data "$DATA" --out "$OUT/deep-koopman.safetensors"
  EXTRA_MODELS="$OUT/deep-koopman.safetensors"
fi
KMPC="$KMPC" DATA="$DATA" OUT="$OUT" EXTRA_MODELS="$EXTRA_MODELS" bash scripts/table3.sh

stage "Tables 4-5: the closed-loop study of §5.2 (kmpc experiment paper)"
EXPERIMENT_ARGS=(--out "$RESULTS/experiment" --duration "$DURATION")
# the quick report: the realistic robot's sweeps on fewer points and one noise seed
[[ $QUICK == 1 ]] && EXPERIMENT_ARGS+=(--quick)
"$KMPC" experiment paper "${EXPERIMENT_ARGS[@]}"

stage "the last case over the bus: ESO-APST-MPC on the square under the paper's disturbance"
B="$RESULTS/bus"
rm -rf "$B"; mkdir -p "$B"
echo "ESO-APST-MPC (ε = 0.6) on the square under the paper's disturbance, ${DURATION} s," > "$B/case.txt"
"$KMPC" run --reference square --controller eso-apst --disturbance paper --duration "$DURATION" --json > "$B/run.json"
{
  printf '[bus]\nrobot = "report"\niceoryx_prefix = "kmpcreport%s_"\n\n[model]\nbuiltin = "default"\n\n' "$$"
  python3 scripts/json_to_toml.py "$B/run.json" config controller
  printf '[reference]\nduration = %s\n\n[reference.path]\nkind = "square"\n\n' "$DURATION"
  printf '[logging]\npath = "run.mcap"\n\n'
  printf '[plant]\nmode = "lock-step"\nduration = %s\n\n[plant.disturbance]\nscenario = "paper"\nseed = 7\n' "$DURATION"
} > "$B/kmpcd.toml"
"$KMPCD" --config "$B/kmpcd.toml" --json > "$B/daemon.json" &
DAEMON=$!
trap 'kill -TERM $DAEMON 2>/dev/null || true; rm -f /dev/shm/kmpcreport$$_*' EXIT
"$KMPC" plant --config "$B/kmpcd.toml"
kill -INT "$DAEMON"
wait "$DAEMON"
trap - EXIT
rm -f /dev/shm/kmpcreport$$_*
"$KMPC" replay "$B/run.mcap" --verify --plot "$B/run.png"
"$KMPC" replay "$B/run.mcap" --verify --json > "$B/replay.json"

stage "report"
REPORT_ARGS=("$RESULTS")
[[ $QUICK == 1 ]] && REPORT_ARGS+=(--quick)
python3 scripts/report.py "${REPORT_ARGS[@]}"
echo "done: $RESULTS/REPORT.md"
