"""The tracking controller (paper §4, SPEC §4) from the Rust ``apst_mpc`` crate: periodic MPC,
APST-MPC (self-triggered, adaptive horizon) and either with the ESO.

``config`` is ``None`` (the periodic MPC of §5.2: Ts = 0.05 s, N0 = 25), a preset name
(``"mpc"``, ``"apst:0.6"``, ``"eso-apst:0.6"``, ``"paper:0.6"``), or a ``ControllerConfig``
dict / TOML text.
"""

from __future__ import annotations

from ._native import Controller, MpcError, run_closed_loop

__all__ = ["Controller", "MpcError", "run_closed_loop"]
