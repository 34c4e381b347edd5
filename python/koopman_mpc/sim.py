"""The simulated robot, its references and the paper's data set (the Rust ``sim`` crate).

Configurations are dicts (or TOML text) with the fields of the Rust config structs; unknown
keys are errors. Data sets are dicts of arrays exactly like the ``.npz`` files written by
``kmpc dataset`` (``x`` (N, S+1, 3), ``u`` (N, S, 2), ``dt`` and the plant parameters), so
``dict(numpy.load(path))`` and :func:`generate_dataset` are interchangeable.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Mapping, Optional, Union

import numpy as np

from ._native import (
    Plant,
    Robot,
    default_dataset_config,
    default_plant_config,
    generate_dataset,
    generate_far_test,
    nominal_params,
    plant_params,
    reference,
    split_dataset,
    wrap_angle,
)

__all__ = [
    "Plant",
    "Robot",
    "default_dataset_config",
    "default_plant_config",
    "generate_dataset",
    "generate_far_test",
    "generate_splits",
    "load_dataset",
    "nominal_params",
    "plant_params",
    "reference",
    "save_dataset",
    "split_dataset",
    "wrap_angle",
]

Dataset = Dict[str, Any]


def generate_splits(config: Optional[Union[Mapping[str, Any], str]] = None) -> Dict[str, Dataset]:
    """Generates a data set and splits it (train/val/test) like ``kmpc dataset``."""
    data = generate_dataset(config)
    return split_dataset(data, config)


def save_dataset(path: Union[str, os.PathLike], data: Mapping[str, Any]) -> None:
    """Writes one split as an uncompressed ``.npz`` with the keys of ``kmpc dataset``."""
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in data.items()}
    tmp = f"{os.fspath(path)}.tmp{os.getpid()}.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_dataset(path: Union[str, os.PathLike]) -> Dataset:
    """Reads a ``.npz`` data set file into a dict (scalars as Python floats)."""
    with np.load(path, allow_pickle=False) as f:
        out: Dataset = {}
        for k in f.files:
            v = f[k]
            out[k] = float(v) if v.shape == () else v
    return out
