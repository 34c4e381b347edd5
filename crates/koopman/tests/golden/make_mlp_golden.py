#!/usr/bin/env python3
"""Golden values for the deep-Koopman forward pass, computed independently with numpy.

Writes, next to this script:
  deep_model.safetensors  a deep Koopman model (paper sizes: L = 13, encoder [3 64 128 64 10],
                          decoder [13 128 64 64 3]) written with numpy alone, exactly as
                          docs/model-format.md describes (so the Rust reader is checked against
                          an independent writer);
  deep_model_expected.json  lift, step, decode and a rollout for a few states and inputs, and the
                          activations on a grid.

Run:  python3 crates/koopman/tests/golden/make_mlp_golden.py
"""
import json
import os
import struct

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
rng = np.random.default_rng(20240613)


def write_model(path, tensors, metadata):
    header, blobs, offset = {"__metadata__": metadata}, [], 0
    for name, arr in tensors.items():
        data = np.ascontiguousarray(arr, dtype="<f8").tobytes()
        header[name] = {"dtype": "F64", "shape": list(arr.shape),
                        "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


ACT = {
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "silu": lambda x: x / (1.0 + np.exp(-x)),
    "softplus": lambda x: np.where(x > 30.0, x, np.log1p(np.exp(np.minimum(x, 30.0)))),
}


def layers(widths):
    ws, bs = [], []
    for n_in, n_out in zip(widths[:-1], widths[1:]):
        ws.append(rng.normal(0.0, 1.0 / np.sqrt(n_in), size=(n_out, n_in)))
        bs.append(rng.normal(0.0, 0.1, size=n_out))
    return ws, bs


def forward(ws, bs, act, y):
    for l, (w, b) in enumerate(zip(ws, bs)):
        y = w @ y + b
        if l < len(ws) - 1:
            y = ACT[act](y)
    return y


L = 13
enc_widths, dec_widths = [3, 64, 128, 64, L - 3], [L, 128, 64, 64, 3]
enc_act, dec_act = "relu", "tanh"
enc_w, enc_b = layers(enc_widths)
dec_w, dec_b = layers(dec_widths)
mean = np.array([0.5, -0.25, 0.1])
std = np.array([4.0, 3.0, 1.5])
A = np.eye(L) * 0.97 + rng.normal(0.0, 0.02, size=(L, L))
B = rng.normal(0.0, 0.05, size=(L, 2))
C = rng.normal(0.0, 0.3, size=(3, L))
C[:, :3] += np.eye(3)


def lift(x):
    return np.concatenate([x, forward(enc_w, enc_b, enc_act, (x - mean) / std)])


def decode(z):
    return forward(dec_w, dec_b, dec_act, z)


meta = {
    "format": "koopman-mpc-model", "format_version": "1",
    "kind": "deep-koopman", "structure": "linear",
    "state_dim": "3", "input_dim": "2", "lifted_dim": str(L), "dt": repr(0.02),
    "input_map": json.dumps({"type": "identity"}),
    "observables": json.dumps({"type": "encoder", "input": "full-state",
                               "activation": enc_act, "layers": enc_widths}),
    "decoder": json.dumps({"activation": dec_act, "layers": dec_widths}),
    "provenance": json.dumps({"method": "golden", "script": "make_mlp_golden.py"}),
}
tensors = {"a": A, "b": B, "c": C, "encoder.input_mean": mean, "encoder.input_std": std}
for l, (w, b) in enumerate(zip(enc_w, enc_b)):
    tensors[f"encoder.{l}.weight"], tensors[f"encoder.{l}.bias"] = w, b
for l, (w, b) in enumerate(zip(dec_w, dec_b)):
    tensors[f"decoder.{l}.weight"], tensors[f"decoder.{l}.bias"] = w, b
write_model(os.path.join(HERE, "deep_model.safetensors"), tensors, meta)

states = [np.array(s) for s in ([0.0, 0.0, 0.0], [1.5, -2.0, 0.7], [-8.0, 11.0, -3.1], [25.0, 30.0, 6.0])]
u = np.array([0.8, 0.2])
cases = []
for x in states:
    z = lift(x)
    zn = A @ z + B @ u
    cases.append({"x": x.tolist(), "u": u.tolist(), "z": z.tolist(), "z_next": zn.tolist(),
                  "decode_z": decode(z).tolist(), "output_z": (C @ z).tolist(),
                  "decode_z_next": decode(zn).tolist()})
inputs = [[0.5 + 0.1 * k, 0.3 * np.sin(k)] for k in range(10)]
z = lift(states[1])
rollout = [decode(z).tolist()]
for w in inputs:
    z = A @ z + B @ np.array(w)
    rollout.append(decode(z).tolist())
grid = np.linspace(-40.0, 40.0, 161)
expected = {
    "cases": cases,
    "rollout": {"x0": states[1].tolist(), "inputs": inputs, "states": rollout},
    "activations": {"x": grid.tolist(), **{k: f(grid).tolist() for k, f in ACT.items()}},
}
with open(os.path.join(HERE, "deep_model_expected.json"), "w") as f:
    json.dump(expected, f, indent=1)
print("wrote deep_model.safetensors and deep_model_expected.json")
