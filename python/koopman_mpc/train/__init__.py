"""Deep Koopman training (paper §2.2) in PyTorch: ``python -m koopman_mpc.train``.

Needs the ``train`` extra (``pip install './python[train]'``). The modules: :mod:`.windows`
(the training windows), :mod:`.losses` (eqs. 14–18), :mod:`.validation`, :mod:`.state` (the
checkpoint, the losses CSV and plot), :mod:`.loop` (the epochs, early stopping and the export),
:mod:`.config` for the presets and keys, :mod:`.net` for the network, :mod:`.export` for the
model file.
"""

from __future__ import annotations

from .config import PRESETS, ConfigError, load as load_config, resolve as resolve_config, to_toml
from .loop import Result, TrainError, default_run_dir, load_trained, train

__all__ = [
    "PRESETS",
    "ConfigError",
    "Result",
    "TrainError",
    "default_run_dir",
    "load_config",
    "load_trained",
    "resolve_config",
    "to_toml",
    "train",
]
