#!/usr/bin/env bash
# Table 3 on the paper-sized data set (20,000 × 200 steps at 0.02 s): heading RMSE of the
# open-loop prediction for local linearization, EDMD and bilinear EDMD, each with and without the
# input map, on the test split and the far-from-origin test set. Models go to results/table3/.
#
#   scripts/table3.sh            (KMPC=path/to/kmpc to use a prebuilt binary; DATA, OUT to
#                                 change the data set and output directories; EXTRA_MODELS, a
#                                 space-separated list of model files, adds rows)
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ -z "${KMPC:-}" ]]; then
    cargo build --release -p kmpc
    KMPC="${CARGO_TARGET_DIR:-target}/release/kmpc"
fi
DATA=${DATA:-data/paper}
OUT=${OUT:-results/table3}
[[ -f "$DATA/train.npz" ]] || "$KMPC" dataset --out "$DATA"
mkdir -p "$OUT"
fit() { local name=$1; shift; "$KMPC" model fit --data "$DATA" --out "$OUT/$name.safetensors" "$@"; }
fit linearized              --method linearized
fit linearized-map          --method linearized --input-map
fit edmd                    --method edmd
fit edmd-map                --method edmd --input-map
fit bilinear-edmd           --method bilinear-edmd
fit bilinear-edmd-map       --method bilinear-edmd --input-map
fit bilinear-edmd-rear-map  --method bilinear-edmd --input-map rear-speed-yaw-rate
# sensitivity / paper-literal variants
fit linearized-v1           --method linearized --u0 1.0,0
fit edmd-all-regressors     --method edmd --regressors all
models=()
for m in linearized linearized-map edmd edmd-map bilinear-edmd bilinear-edmd-map bilinear-edmd-rear-map linearized-v1 edmd-all-regressors; do
    models+=(--model "$OUT/$m.safetensors")
done
for m in ${EXTRA_MODELS:-}; do
    models+=(--model "$m")
done
"$KMPC" model eval --data "$DATA" "${models[@]}"
"$KMPC" model eval --data "$DATA" "${models[@]}" --json > "$OUT/table3.json"
