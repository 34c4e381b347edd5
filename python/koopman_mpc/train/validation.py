"""Validation of a model during training: the losses on fixed windows, and open-loop rollout
RMSEs over whole trajectories and over horizon-long windows (Table 3's metric)."""

from __future__ import annotations

from typing import Dict

import torch

from .losses import total_loss, window_losses
from .net import DeepKoopman
from .windows import fixed_windows, gather


@torch.no_grad()
def rollout_metrics(model: DeepKoopman, x: torch.Tensor, u: torch.Tensor, horizon: int = 25, chunk: int = 1000) -> Dict[str, float]:
    """Open-loop RMSE over whole trajectories from ``x₀`` (Table 3's metric: heading, also X, Y)
    and over ``horizon``-step windows from the true state every ``horizon`` steps. The heading
    error is not wrapped (as in ``koopman::eval``: the data's heading is continuous)."""
    sq = torch.zeros(3, dtype=torch.float64)
    sq_h = torch.zeros(3, dtype=torch.float64)
    count = 0
    count_h = 0
    steps = u.shape[1]
    for i in range(0, x.shape[0], chunk):
        xb, ub = x[i : i + chunk], u[i : i + chunk]
        pred = model.predict(xb[:, 0], ub)
        err = pred[:, 1:] - xb[:, 1:]
        sq += (err.double() ** 2).sum(dim=(0, 1)).cpu()
        count += err.shape[0] * err.shape[1]
        if steps >= horizon:
            pairs = torch.as_tensor(fixed_windows(xb.shape[0], steps, horizon), device=x.device)
            xw, uw = gather(xb, ub, pairs, horizon)
            pw = model.predict(xw[:, 0], uw)
            ew = pw[:, 1:] - xw[:, 1:]
            sq_h += (ew.double() ** 2).sum(dim=(0, 1)).cpu()
            count_h += ew.shape[0] * ew.shape[1]
    rmse = (sq / max(count, 1)).sqrt()
    out = {"rmse_x": float(rmse[0]), "rmse_y": float(rmse[1]), "rmse_heading": float(rmse[2])}
    if count_h:
        rh = (sq_h / count_h).sqrt()
        out.update({"rmse_x_h": float(rh[0]), "rmse_y_h": float(rh[1]), "rmse_heading_h": float(rh[2])})
    return out


@torch.no_grad()
def validate(model: DeepKoopman, val: Dict[str, torch.Tensor], cfg: Dict) -> Dict[str, float]:
    """Validation loss on fixed windows and rollout RMSEs on the first trajectories."""
    model.eval()
    p = cfg["loss"]["horizon"]
    pairs = val["pairs"]
    sums = {k: 0.0 for k in ("loss", "lp", "ll", "lr")}
    n = 0
    bs = 4096
    for i in range(0, pairs.shape[0], bs):
        xw, uw = gather(val["x"], val["u"], pairs[i : i + bs], p)
        t = total_loss(window_losses(model, xw, uw, cfg), model, cfg, with_reg=False)
        b = xw.shape[0]
        for k in sums:
            sums[k] += float(t[k]) * b
        n += b
    out = {f"val_{k}": v / max(n, 1) for k, v in sums.items()}
    vc = cfg["validation"]
    k = vc["rollout_trajectories"]
    if k > 0:
        steps = vc["rollout_steps"] or val["u"].shape[1]
        m = rollout_metrics(model, val["x"][:k, : steps + 1], val["u"][:k, :steps])
        out.update({f"val_{a}": b for a, b in m.items()})
    model.train()
    return out

