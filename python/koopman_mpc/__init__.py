"""koopman-mpc from Python.

The native extension (``koopman_mpc._native``, Rust through pyo3) runs the same code as the
``kmpc`` command line and the daemon:

* :mod:`koopman_mpc.sim` — the simulated robot, references and the paper's data set;
* :mod:`koopman_mpc.eso` — the extended state observer and the ``(CB)†`` compensator;
* :mod:`koopman_mpc.mpc` — the (APST-)MPC controller and its closed-loop runner;
* :class:`KoopmanModel` — every lifted model kind (linearization, EDMD, bilinear EDMD, deep
  Koopman): lift, step, output, decode, rollout; load/save in the model file format
  (docs/model-format.md).

Training the deep Koopman model needs the ``train`` extra (PyTorch):
``python -m koopman_mpc.train --config CONFIG --data DIR --out MODEL``.

Errors of the Rust code raise :class:`KmpcError` (a :class:`ValueError`) or one of its
subclasses :class:`SimError` and :class:`ModelError`, with the Rust message; arrays of the wrong
shape or dtype raise :class:`ValueError` naming the argument.
"""

from __future__ import annotations

from . import eso, mpc, sim
from ._native import (
    KmpcError,
    KoopmanModel,
    ModelError,
    SimError,
    __version__,
    default_edmd_config,
    evaluate,
    fit_edmd,
    linearize,
)

__all__ = [
    "KmpcError",
    "KoopmanModel",
    "ModelError",
    "SimError",
    "__version__",
    "default_edmd_config",
    "evaluate",
    "fit_edmd",
    "linearize",
    "eso",
    "mpc",
    "sim",
]
