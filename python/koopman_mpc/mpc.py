"""The tracking controller (paper §4, docs/design.md#mpc) from the Rust ``apst_mpc`` crate: periodic
MPC, APST-MPC (self-triggered, adaptive horizon) and either with the ESO.

``config`` is ``None`` (periodic MPC at Ts = 0.05 s, N0 = 25, with the offset-free observer:
docs/design.md), a preset name (``"mpc"``, ``"apst:0.6"``, ``"eso-apst:0.6"`` (the paper's input
compensation), ``"mpc-no-observer"``, ``"apst-no-observer:0.6"``, ``"paper:0.6"``), or a
``ControllerConfig`` dict / TOML text.
"""

from __future__ import annotations

from ._native import Controller, MpcError, run_closed_loop

__all__ = ["Controller", "MpcError", "run_closed_loop"]
