"""The loss terms of a batch of windows (eqs. 14–18), means over the batch and the ``p`` steps,
squared 2-norms:

* ``Lp = 1/p Σᵢ ‖x_{k+i} − dec(ẑ_{k+i})‖²`` with ``ẑ_{k+i} = 𝔉ⁱ Φ_k`` (eqs. 12, 14);
* ``Ll = 1/p Σᵢ ‖z_{k+i} − ẑ_{k+i}‖²``, ``z = lift(x)`` (eq. 15); with ``linear_loss =
  "relative"`` the encoder part is divided by the batch variance of the encoder outputs, so
  shrinking the encoder cannot lower it (the collapse of docs/design.md#training);
* ``Lr = 1/p Σᵢ ‖x_{k+i} − dec(z_{k+i})‖²`` (eq. 16);
* ``L2 = ‖φe‖² + ‖φd‖²`` over the weight matrices (eq. 17), or its per-weight mean
  (``l2 = "mean"``);
* ``L = α Lp + β Ll + γ Lr + μ L2`` (eq. 18), plus ``w_ρ Σ (|λ| − ρ_max)²₊`` over the
  eigenvalues of ``A`` when ``a_constraint = "penalty"``.

With ``normalize_states`` the state errors are divided by the training standard deviation of
each component (metres and radians would otherwise weigh X, Y far above θ).
"""

from __future__ import annotations

from typing import Dict

import torch

from .net import DeepKoopman, spectral_penalty

LOSS_KEYS = ("loss", "lp", "ll", "lr", "l2", "rho_pen")
"""The terms summed over an epoch and written to the history (``train_<key>``)."""


def window_losses(model: DeepKoopman, xw: torch.Tensor, uw: torch.Tensor, cfg: Dict) -> Dict[str, torch.Tensor]:
    """The loss terms of eqs. 14–17 for a batch of windows."""
    lc = cfg["loss"]
    p = uw.shape[1]
    z_true = model.lift(xw)
    z_pred = model.rollout_lifted(z_true[:, 0], uw)
    dec = model.decode(torch.cat([z_pred, z_true[:, 1:]], dim=1))
    x_pred, x_rec = dec[:, :p], dec[:, p:]
    target = xw[:, 1:]
    scale = (1.0 / model.x_std) if lc["normalize_states"] else torch.ones_like(model.x_std)
    lp = (((target - x_pred) * scale) ** 2).sum(-1).mean()
    lr = (((target - x_rec) * scale) ** 2).sum(-1).mean()
    dz = z_true[:, 1:] - z_pred
    ll_x = ((dz[..., :3] * scale) ** 2).sum(-1).mean()
    ll_e = (dz[..., 3:] ** 2).sum(-1).mean()
    enc = z_true[..., 3:].reshape(-1, z_true.shape[-1] - 3)
    enc_var = enc.var(dim=0).sum()
    if lc["linear_loss"] == "relative":
        ll_e = ll_e / (enc_var + 1e-8)
    return {"lp": lp, "ll": ll_x + ll_e, "lr": lr, "enc_var": enc_var.detach()}


def total_loss(terms: Dict[str, torch.Tensor], model: DeepKoopman, cfg: Dict, with_reg: bool = True) -> Dict[str, torch.Tensor]:
    """``α Lp + β Ll + γ Lr (+ μ L2 + spectral penalty)``."""
    lc, mc = cfg["loss"], cfg["model"]
    loss = lc["alpha"] * terms["lp"] + lc["beta"] * terms["ll"] + lc["gamma"] * terms["lr"]
    out = dict(terms)
    zero = loss * 0.0
    out["l2"] = model.l2(lc["l2"]) if with_reg and lc["mu"] > 0 else zero
    out["rho_pen"] = zero
    if with_reg:
        loss = loss + lc["mu"] * out["l2"]
        if mc["a_constraint"] == "penalty":
            out["rho_pen"] = spectral_penalty(model.spectral_block(), mc["spectral_max"])
            loss = loss + mc["spectral_weight"] * out["rho_pen"]
    out["loss"] = loss
    return out

