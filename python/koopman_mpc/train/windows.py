"""Training windows (paper §5.1): every epoch draws for each training trajectory a start offset
``s ∈ [0, p]`` and cuts it into consecutive ``p``-step windows starting at ``s, s+p, …``
(``x_k … x_{k+p}``, ``u_k … u_{k+p−1}``); the windows are shuffled into batches. Validation uses
fixed windows starting at ``0, p, 2p, …``.
"""

from __future__ import annotations

import numpy as np
import torch


def draw_windows(rng: np.random.Generator, n: int, steps: int, p: int, mode: str = "all") -> np.ndarray:
    """(trajectory, start) of the windows of one epoch, shuffled: offsets ``s ∈ [0, p]``;
    ``mode = "all"`` cuts every trajectory into the windows ``s, s+p, …``, ``"one"`` takes the
    window at ``s`` only."""
    offsets = rng.integers(0, min(p, steps - p) + 1, size=n)
    if mode == "one":
        pairs = np.stack([np.arange(n), offsets], axis=1)
        return pairs[rng.permutation(n)]
    j = np.arange(steps // p + 1)
    starts = offsets[:, None] + p * j[None, :]
    valid = starts + p <= steps
    traj = np.broadcast_to(np.arange(n)[:, None], starts.shape)[valid]
    pairs = np.stack([traj, starts[valid]], axis=1)
    if len(pairs) == 0:  # every offset too late: fall back to the first window
        pairs = np.stack([np.arange(n), np.zeros(n, dtype=np.int64)], axis=1)
    return pairs[rng.permutation(len(pairs))]


def fixed_windows(n: int, steps: int, p: int) -> np.ndarray:
    """Deterministic windows for validation: starts ``0, p, 2p, …``."""
    starts = np.arange(0, steps - p + 1, p)
    return np.stack(np.meshgrid(np.arange(n), starts, indexing="ij"), axis=-1).reshape(-1, 2)


def gather(x: torch.Tensor, u: torch.Tensor, pairs: torch.Tensor, p: int):
    """Window tensors (b, p+1, 3) and (b, p, 2) for the (trajectory, start) pairs."""
    ti = pairs[:, 0:1]
    si = pairs[:, 1:2] + torch.arange(p + 1, device=pairs.device)[None, :]
    return x[ti, si], u[ti, si[:, :p]]

