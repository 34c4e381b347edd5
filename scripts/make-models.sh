#!/usr/bin/env bash
# Regenerates the built-in control models (Ts = 0.05 s, the MPC's sample time):
#   models/paper-linear.safetensors  the paper's input-linear EDMD (z⁺ = A z + B u, no input map)
#   models/default.safetensors       bilinear EDMD with the input map w = [v cos β, v cos β tan δ / ℓ]
#   models/realistic.safetensors     the same structure from the realistic robot's noisy log
#                                    (--robot realistic: measured poses, commands sent), the
#                                    actuators' values reconstructed, instrumental variables
# Both use the default dictionary [X, Y, θ, sin θ, cos θ, sin 2θ, cos 2θ] (docs/design.md#symmetry).
# The data set is generated if missing (seed 0); the result is bit-reproducible.
#
#   scripts/make-models.sh            (KMPC=path/to/kmpc to use a prebuilt binary)
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ -z "${KMPC:-}" ]]; then
    cargo build --release -p kmpc
    KMPC="${CARGO_TARGET_DIR:-target}/release/kmpc"
fi
DATA=data/ts005
if [[ ! -f "$DATA/train.npz" ]]; then
    "$KMPC" dataset --dt 0.05 --out "$DATA"
fi
mkdir -p models
"$KMPC" model fit --method edmd --data "$DATA" --out models/paper-linear.safetensors
"$KMPC" model fit --method bilinear-edmd --input-map rear-speed-yaw-rate --data "$DATA" --out models/default.safetensors
"$KMPC" model eval --data "$DATA" --model models/paper-linear.safetensors --model models/default.safetensors
REAL=data/realistic
if [[ ! -f "$REAL/train.npz" ]]; then
    "$KMPC" dataset --dt 0.05 --robot realistic --out "$REAL"
fi
"$KMPC" model fit --method bilinear-edmd --input-map rear-speed-yaw-rate --data "$REAL" \
    --actuation realistic --estimator instrumental-variables --out models/realistic.safetensors
