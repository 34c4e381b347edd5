"""Export of a trained :class:`~koopman_mpc.train.net.DeepKoopman` to the Rust model format.

The decoder's input and output normalizations are folded into its first and last layers
(``W₁' = W₁ diag(1/s_z)``, ``b₁' = b₁ − W₁ (m_z / s_z)``; ``W' = diag(s_x) W``,
``b' = s_x ⊙ b + m_x``), so the file's decoder reads the raw ``z`` and returns ``x`` in metres and
radians, as docs/model-format.md specifies. Everything is converted to float64 first.
"""

from __future__ import annotations

import copy
import json
from typing import Dict, Mapping, Optional, Tuple

import numpy as np
import torch

from ..model_file import FORMAT_NAME, FORMAT_VERSION, model_bytes, write_atomic
from .net import DeepKoopman


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().to(torch.float64).cpu().numpy().copy()


def model_tensors(model: DeepKoopman) -> Tuple[Dict[str, np.ndarray], Dict[str, str]]:
    """Tensors and metadata (without ``dt`` and provenance) of the model file."""
    a, b, n = model.matrices()
    L = model.lifted_dim
    tensors: Dict[str, np.ndarray] = {"a": _np(a), "b": _np(b)}
    c = np.zeros((3, L))
    c[:, :3] = np.eye(3)
    tensors["c"] = c
    if n is not None:
        tensors["n0"] = _np(n[0])
        tensors["n1"] = _np(n[1])
    for i, lin in enumerate(model.encoder.linears):
        tensors[f"encoder.{i}.weight"] = _np(lin.weight)
        tensors[f"encoder.{i}.bias"] = _np(lin.bias)
    tensors["encoder.input_mean"] = _np(model.enc_mean)
    tensors["encoder.input_std"] = _np(model.enc_std)
    decoder_meta: Optional[Dict[str, object]] = None
    if model.decoder is not None:
        lins = list(model.decoder.linears)
        ws = [_np(lin.weight) for lin in lins]
        bs = [_np(lin.bias) for lin in lins]
        z_mean = np.zeros(L)
        z_std = np.ones(L)
        z_mean[:3] = _np(model.x_mean)
        z_std[:3] = _np(model.x_std)
        # first layer reads (z − m_z) / s_z
        bs[0] = bs[0] - ws[0] @ (z_mean / z_std)
        ws[0] = ws[0] / z_std[None, :]
        # last layer's output y maps to m_x + s_x ⊙ y
        x_mean, x_std = _np(model.x_mean), _np(model.x_std)
        ws[-1] = x_std[:, None] * ws[-1]
        bs[-1] = x_std * bs[-1] + x_mean
        for i, (w, bb) in enumerate(zip(ws, bs)):
            tensors[f"decoder.{i}.weight"] = w
            tensors[f"decoder.{i}.bias"] = bb
        decoder_meta = {"activation": model.decoder.act_name, "layers": model.decoder.widths}
    input_map: Dict[str, object] = {"type": "identity"}
    if model.input_map == "speed-yaw-rate":
        input_map = {"type": "speed-yaw-rate", "wheelbase": model.wheelbase}
    meta = {
        "format": FORMAT_NAME,
        "format_version": str(FORMAT_VERSION),
        "kind": "deep-koopman",
        "structure": "bilinear" if n is not None else "linear",
        "state_dim": "3",
        "input_dim": "2",
        "lifted_dim": str(L),
        "input_map": json.dumps(input_map),
        "observables": json.dumps(
            {
                "type": "encoder",
                "input": model.encoder_input,
                "activation": model.encoder.act_name,
                "layers": model.encoder.widths,
            }
        ),
        "decoder": json.dumps(decoder_meta),
    }
    return tensors, meta


def export_bytes(model: DeepKoopman, dt: float, provenance: Mapping[str, object]) -> bytes:
    """The model file's bytes."""
    tensors, meta = model_tensors(model)
    meta["dt"] = repr(float(dt))
    meta["provenance"] = json.dumps({str(k): str(v) for k, v in provenance.items()})
    return model_bytes(tensors, meta)


def export(model: DeepKoopman, path: str, dt: float, provenance: Mapping[str, object]) -> None:
    """Writes the model file atomically (temporary file + rename)."""
    write_atomic(path, export_bytes(model, dt, provenance))


@torch.no_grad()
def parity(model: DeepKoopman, path: str, x: np.ndarray, u: np.ndarray) -> Dict[str, float]:
    """Largest differences between the Rust model loaded from ``path`` and ``model`` (run in
    float64 on the CPU) on trajectories ``x`` (N, S+1, 3), ``u`` (N, S, 2): lift of every state,
    one step from every state, and the open-loop rollout from ``x₀``."""
    from .. import KoopmanModel

    m64 = copy.deepcopy(model).to(device="cpu", dtype=torch.float64).eval()
    rust = KoopmanModel.load(path)
    xs = np.ascontiguousarray(x, dtype=np.float64)
    us = np.ascontiguousarray(u, dtype=np.float64)
    flat_x = xs[:, :-1].reshape(-1, 3)
    flat_u = us.reshape(-1, 2)
    z_t = m64.lift(torch.from_numpy(flat_x))
    z_r = rust.lift(flat_x)
    step_t = m64.step(z_t, m64.model_input(torch.from_numpy(flat_u)))
    step_r = rust.step(z_r, flat_u)
    roll_t = m64.predict(torch.from_numpy(xs[:, 0]), torch.from_numpy(us)).numpy()
    roll_r = rust.rollout(xs[:, 0], us)
    dec_t = m64.decode(z_t).numpy()
    dec_r = rust.decode(z_r)
    return {
        "lift": float(np.abs(z_t.numpy() - z_r).max()),
        "step": float(np.abs(step_t.numpy() - step_r).max()),
        "decode": float(np.abs(dec_t - dec_r).max()),
        "rollout": float(np.abs(roll_t - roll_r).max()),
    }
