"""Data set directories written by ``kmpc dataset --out DIR``: ``DIR/{train,val,test}.npz``.

Each file holds ``x`` (N, S+1, 3), ``u`` (N, S, 2), the scalar ``dt`` and the plant's parameters.
:func:`load_split` checks shapes, dtypes and values, and names the file and the field in every
error (:class:`DataError`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Dict, Optional, Union

import numpy as np

SPLITS = ("train", "val", "test")


class DataError(ValueError):
    """A missing or malformed data set file."""


@dataclass
class Split:
    """One split: states ``x`` (N, S+1, 3) and inputs ``u`` (N, S, 2) at sample time ``dt``."""

    x: np.ndarray
    u: np.ndarray
    dt: float
    path: str
    params: Dict[str, float]

    @property
    def n(self) -> int:
        """Number of trajectories."""
        return int(self.x.shape[0])

    @property
    def steps(self) -> int:
        """Steps per trajectory."""
        return int(self.u.shape[1])


def split_path(directory: Union[str, os.PathLike], name: str) -> str:
    """``DIR/<name>.npz``."""
    return os.path.join(os.fspath(directory), f"{name}.npz")


def check_arrays(x: np.ndarray, u: np.ndarray, dt: float, where: str) -> None:
    """Checks shapes, dtypes and finiteness of one data set."""
    if x.dtype.kind != "f" or u.dtype.kind != "f":
        raise DataError(f"{where}: `x` and `u` must be floating point, found {x.dtype} and {u.dtype}")
    if x.ndim != 3 or x.shape[2] != 3 or x.shape[1] < 2 or x.shape[0] < 1:
        raise DataError(f"{where}: field `x` must have shape (N, S+1, 3) with N ≥ 1, S ≥ 1, found {x.shape}")
    n, s = x.shape[0], x.shape[1] - 1
    if u.shape != (n, s, 2):
        raise DataError(f"{where}: field `u` must have shape ({n}, {s}, 2) to match `x` {x.shape}, found {u.shape}")
    for name, arr in (("x", x), ("u", u)):
        bad = ~np.isfinite(arr)
        if bad.any():
            i, k, c = (int(v[0]) for v in np.nonzero(bad))
            raise DataError(f"{where}: field `{name}` has a non-finite value at [{i}, {k}, {c}] ({int(bad.sum())} in all)")
    if not (np.isfinite(dt) and dt > 0):
        raise DataError(f"{where}: `dt` must be a positive number, found {dt}")


def load_split(directory: Union[str, os.PathLike], name: str, min_steps: int = 1) -> Split:
    """Reads and checks ``DIR/<name>.npz``; ``min_steps`` is the shortest allowed trajectory."""
    path = split_path(directory, name)
    if not os.path.isfile(path):
        raise DataError(
            f"data set file `{path}` not found (make one with `kmpc dataset --out {os.fspath(directory)}`)"
        )
    try:
        f = np.load(path, allow_pickle=False)
    except Exception as e:  # a corrupt zip, a pickle, ...
        raise DataError(f"`{path}`: not a readable .npz file: {e}") from None
    with f:
        for key in ("x", "u", "dt"):
            if key not in f.files:
                raise DataError(f"`{path}`: missing array `{key}` (found {', '.join(f.files) or 'nothing'})")
        x = np.asarray(f["x"])
        u = np.asarray(f["u"])
        dt_arr = np.asarray(f["dt"])
        if dt_arr.size != 1:
            raise DataError(f"`{path}`: `dt` must be a scalar, found shape {dt_arr.shape}")
        dt = float(dt_arr.reshape(()))
        params = {k: float(np.asarray(f[k]).reshape(())) for k in f.files if k not in ("x", "u") and np.asarray(f[k]).size == 1}
    check_arrays(x, u, dt, f"`{path}`")
    if u.shape[1] < min_steps:
        raise DataError(f"`{path}`: trajectories have {u.shape[1]} steps, fewer than the {min_steps} needed")
    return Split(x=x.astype(np.float64, copy=False), u=u.astype(np.float64, copy=False), dt=dt, path=path, params=params)


def load_splits(
    directory: Union[str, os.PathLike], names=("train", "val"), min_steps: int = 1
) -> Dict[str, Split]:
    """Reads several splits and checks that they share ``dt``."""
    if not os.path.isdir(directory):
        raise DataError(f"data directory `{os.fspath(directory)}` not found")
    out = {n: load_split(directory, n, min_steps) for n in names}
    dts = {n: s.dt for n, s in out.items()}
    if len(set(dts.values())) > 1:
        raise DataError(f"`{os.fspath(directory)}`: the splits have different `dt`: {dts}")
    return out


def from_dict(data: Dict[str, object], where: str = "data", path: Optional[str] = None) -> Split:
    """A :class:`Split` from an in-memory data set dict (``koopman_mpc.sim.generate_dataset``)."""
    x = np.asarray(data["x"], dtype=np.float64)
    u = np.asarray(data["u"], dtype=np.float64)
    dt = float(data["dt"])  # type: ignore[arg-type]
    check_arrays(x, u, dt, where)
    params = {k: float(v) for k, v in data.items() if k not in ("x", "u") and np.ndim(v) == 0}  # type: ignore[arg-type]
    return Split(x=x, u=u, dt=dt, path=path or where, params=params)
