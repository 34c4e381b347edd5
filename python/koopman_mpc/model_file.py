"""Writing and reading the model file format (docs/model-format.md) with numpy and json only.

:func:`write_model` is what the trainer uses; :class:`koopman_mpc.KoopmanModel` (Rust) reads the
result. The write is atomic: a temporary file in the same directory, then a rename, so an
interrupted write never leaves half a model.
"""

from __future__ import annotations

import json
import os
import struct
from typing import Dict, Mapping, Tuple, Union

import numpy as np

FORMAT_NAME = "koopman-mpc-model"
FORMAT_VERSION = 1


def model_bytes(tensors: Mapping[str, np.ndarray], metadata: Mapping[str, str]) -> bytes:
    """The bytes of a model file: 8-byte header length, JSON header, float64 data."""
    for k, v in metadata.items():
        if not isinstance(v, str):
            raise TypeError(f"metadata `{k}` must be a string (safetensors rule), got {type(v).__name__}")
    header: Dict[str, object] = {"__metadata__": dict(metadata)}
    blobs = []
    offset = 0
    for name in sorted(tensors):
        arr = np.asarray(tensors[name])
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"tensor `{name}` has non-finite values")
        data = np.ascontiguousarray(arr, dtype="<f8").tobytes()
        header[name] = {"dtype": "F64", "shape": list(arr.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + b"".join(blobs)


def write_atomic(path: Union[str, os.PathLike], data: bytes) -> None:
    """Writes ``data`` to ``path`` through a temporary file in the same directory and a rename."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = os.path.join(directory, f".{os.path.basename(path)}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_model(path: Union[str, os.PathLike], tensors: Mapping[str, np.ndarray], metadata: Mapping[str, str]) -> None:
    """Writes a model file atomically."""
    write_atomic(path, model_bytes(tensors, metadata))


def read_model(path: Union[str, os.PathLike]) -> Tuple[Dict[str, np.ndarray], Dict[str, str]]:
    """Reads the tensors and metadata of a model file (no validation beyond the container)."""
    with open(path, "rb") as f:
        raw = f.read()
    if len(raw) < 8:
        raise ValueError(f"`{path}`: truncated (shorter than 8 bytes)")
    (n,) = struct.unpack("<Q", raw[:8])
    if 8 + n > len(raw):
        raise ValueError(f"`{path}`: header length {n} exceeds the file")
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    data = raw[8 + n :]
    tensors = {}
    for name, t in header.items():
        if t["dtype"] != "F64":
            raise ValueError(f"`{path}`: tensor `{name}` has dtype {t['dtype']} (only F64)")
        b, e = t["data_offsets"]
        tensors[name] = np.frombuffer(data[b:e], dtype="<f8").reshape(t["shape"]).copy()
    return tensors, meta
