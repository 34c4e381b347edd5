"""The extended state observer (paper §3, docs/design.md#observer) and the input compensator (eq.
29), from the Rust ``eso`` crate.

Each sample, give the measured output ``y(k)`` and the model's one-step prediction
``y_n(k) = C(A φ(y(k)) + B w(k))``; :attr:`Eso.disturbance` is ``d̂``, used as
``u = u_n − (CB)† d̂`` (:class:`Compensator`) or added to the MPC's predictions.
"""

from __future__ import annotations

from ._native import Compensator, Eso, EsoError

__all__ = ["Compensator", "Eso", "EsoError"]
