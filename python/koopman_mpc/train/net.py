"""The deep EDMD model of the paper's §2.2 in PyTorch.

* lift (eq. 11): ``z = [x ; enc((g(x) − m) / s)]`` with ``g(x) = x`` (the paper's full-state
  encoder) or ``g(x) = (sin θ, cos θ)`` (docs/design.md#symmetry); encoder widths
  ``[w 64 128 64 L−3]``;
* linear evolution (eqs. 12, 19): ``z⁺ = A z + B w`` with ``w = u`` or the input map
  ``w = [v, v tan δ / ℓ]``; bilinear option ``z⁺ = A z + B w + Σᵢ wᵢ Nᵢ z``;
* decoder (eq. 13): an MLP ``[L 128 64 64 3]`` on normalized ``z`` with de-normalized output, or
  ``x̂ = C z = z[:3]`` (``decoder = "state"``).

With ``symmetric = true`` the first three columns of ``A`` are fixed to the identity and those
of ``Nᵢ`` to zero: ``X, Y, θ`` drive only themselves, so predictions do not depend on where the
robot is (docs/design.md#symmetry), and ``ρ(A) = max(1, ρ(A[3:, 3:]))``.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from torch import nn


class Softplus30(nn.Module):
    """``ln(1 + eˣ)``, linear above 30: the Rust implementation's threshold."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        return torch.where(x > 30.0, x, torch.log1p(torch.exp(torch.clamp(x, max=30.0))))


def activation(name: str) -> nn.Module:
    """The activation module named in the model file format."""
    return {"relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU, "softplus": Softplus30}[name]()


class Mlp(nn.Module):
    """``y⁽ˡ⁾ = σ(W⁽ˡ⁾ y⁽ˡ⁻¹⁾ + b⁽ˡ⁾)`` (eq. 10), linear output layer."""

    def __init__(self, widths: Sequence[int], act: str):
        super().__init__()
        self.widths = list(widths)
        self.act_name = act
        self.linears = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.act = activation(act)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        last = len(self.linears) - 1
        for i, lin in enumerate(self.linears):
            x = lin(x)
            if i < last:
                x = self.act(x)
        return x

    def weights(self) -> List[torch.Tensor]:
        """The weight matrices (for the L2 term, eq. 17)."""
        return [lin.weight for lin in self.linears]


class DeepKoopman(nn.Module):
    """Encoder, lifted linear (or bilinear) dynamics and decoder."""

    def __init__(self, model_cfg: Dict, stats: Dict[str, np.ndarray]):
        super().__init__()
        c = model_cfg
        self.cfg = dict(c)
        self.lifted_dim = L = int(c["lifted_dim"])
        self.encoder_input = c["encoder_input"]
        self.input_map = c["input_map"]
        self.wheelbase = float(c["wheelbase"])
        self.symmetric = bool(c["symmetric"])
        self.bilinear = c["structure"] == "bilinear"
        width = 3 if self.encoder_input == "full-state" else 2
        self.encoder = Mlp([width, *c["encoder_hidden"], L - 3], c["activation"])
        self.decoder: Optional[Mlp] = None
        if c["decoder"] == "mlp":
            self.decoder = Mlp([L, *c["decoder_hidden"], 3], c["activation"])
        f = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
        self.register_buffer("enc_mean", f(stats["enc_mean"]))
        self.register_buffer("enc_std", f(stats["enc_std"]))
        self.register_buffer("x_mean", f(stats["x_mean"]))
        self.register_buffer("x_std", f(stats["x_std"]))
        # A starts at the identity (every observable persists), B and N small.
        free = L - 3 if self.symmetric else L
        a0 = torch.eye(L)[:, L - free :]
        self.a_free = nn.Parameter(a0 + 0.01 * torch.randn(L, free))
        self.b = nn.Parameter(0.01 * torch.randn(L, 2))
        self.n_free = nn.Parameter(0.01 * torch.randn(2, L, free)) if self.bilinear else None

    # -- structure ---------------------------------------------------------------------------
    def matrices(self) -> Tuple[torch.Tensor, torch.Tensor, Optional[torch.Tensor]]:
        """``A`` (L, L), ``B`` (L, 2) and ``N`` (2, L, L) or ``None``."""
        L = self.lifted_dim
        if self.symmetric:
            fixed = torch.eye(L, 3, dtype=self.a_free.dtype, device=self.a_free.device)
            a = torch.cat([fixed, self.a_free], dim=1)
            n = None
            if self.n_free is not None:
                zeros = torch.zeros(2, L, 3, dtype=self.n_free.dtype, device=self.n_free.device)
                n = torch.cat([zeros, self.n_free], dim=2)
        else:
            a, n = self.a_free, self.n_free
        return a, self.b, n

    def spectral_block(self) -> torch.Tensor:
        """The part of ``A`` whose eigenvalues are free (all of ``A``, or ``A[3:, 3:]``)."""
        a, _, _ = self.matrices()
        return a[3:, 3:] if self.symmetric else a

    # -- maps --------------------------------------------------------------------------------
    def enc_input(self, x: torch.Tensor) -> torch.Tensor:
        """``(g(x) − m) / s``."""
        if self.encoder_input == "full-state":
            g = x
        else:
            g = torch.stack([torch.sin(x[..., 2]), torch.cos(x[..., 2])], dim=-1)
        return (g - self.enc_mean) / self.enc_std

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """The learned observables ``enc(x)`` (…, L−3)."""
        return self.encoder(self.enc_input(x))

    def lift(self, x: torch.Tensor) -> torch.Tensor:
        """``z = [x ; enc(x)]`` (…, L) (eq. 11)."""
        return torch.cat([x, self.encode(x)], dim=-1)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """``x̂`` (…, 3) (eq. 13)."""
        if self.decoder is None:
            return z[..., :3]
        zn = torch.cat([(z[..., :3] - self.x_mean) / self.x_std, z[..., 3:]], dim=-1)
        return self.x_mean + self.x_std * self.decoder(zn)

    def model_input(self, u: torch.Tensor) -> torch.Tensor:
        """``w = g(u)``."""
        if self.input_map == "identity":
            return u
        v = u[..., 0]
        return torch.stack([v, v * torch.tan(u[..., 1]) / self.wheelbase], dim=-1)

    def step(self, z: torch.Tensor, w: torch.Tensor, mats=None) -> torch.Tensor:
        """``z⁺ = A z + B w (+ Σᵢ wᵢ Nᵢ z)`` for a batch (b, L), (b, 2)."""
        a, b, n = mats if mats is not None else self.matrices()
        out = z @ a.T + w @ b.T
        if n is not None:
            out = out + w[:, 0:1] * (z @ n[0].T) + w[:, 1:2] * (z @ n[1].T)
        return out

    def rollout_lifted(self, z0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Predicted ``ẑ₁ … ẑ_p`` (b, p, L) from ``z₀`` (b, L) under ``u`` (b, p, 2) (eq. 12)."""
        mats = self.matrices()
        w = self.model_input(u)
        z = z0
        out = []
        for i in range(u.shape[1]):
            z = self.step(z, w[:, i], mats)
            out.append(z)
        return torch.stack(out, dim=1)

    def predict(self, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Decoded open-loop prediction (b, p+1, 3), ``decode(lift(x₀))`` first."""
        z0 = self.lift(x0)
        zs = torch.cat([z0[:, None], self.rollout_lifted(z0, u)], dim=1)
        return self.decode(zs)

    def l2(self, reduction: str = "sum") -> torch.Tensor:
        """``‖φe‖² + ‖φd‖²`` (eq. 17) over the weight matrices; ``reduction = "mean"`` divides by
        the number of weights (a per-weight average, so that ``μ = 1`` does not swamp the fit)."""
        ws = self.encoder.weights() + (self.decoder.weights() if self.decoder is not None else [])
        total = sum((w * w).sum() for w in ws)
        if reduction == "mean":
            total = total / sum(w.numel() for w in ws)
        return total  # type: ignore[return-value]

    @torch.no_grad()
    def spectral_radius(self) -> float:
        """Largest eigenvalue magnitude of ``A``."""
        a, _, _ = self.matrices()
        return float(torch.linalg.eigvals(a.detach().double().cpu()).abs().max())


def spectral_penalty(block: torch.Tensor, rho_max: float) -> torch.Tensor:
    """``Σᵢ (|λᵢ| − ρ_max)²`` over the eigenvalues of ``block`` above ``ρ_max``.

    Each such eigenvalue is written as ``λᵢ = (V⁻¹)ᵢ M V_{:,i}`` with the eigenvectors held
    fixed: the value is exact and its gradient is the eigenvalue's first-order perturbation
    ``∂λᵢ/∂M = (V⁻¹)ᵢᴴ V_{:,i}ᵀ`` — without differentiating through ``eig`` itself, which is
    unstable for the repeated eigenvalues of a near-identity ``A``.
    """
    with torch.no_grad():
        m64 = block.detach().to(torch.float64).cpu()
        lam, v = torch.linalg.eig(m64)
        over = (lam.abs() > rho_max).nonzero().flatten()
        if over.numel() == 0:
            return block.sum() * 0.0
        try:
            vinv = torch.linalg.inv(v)
        except RuntimeError:
            return block.sum() * 0.0
        if not torch.isfinite(vinv).all() or torch.linalg.cond(v) > 1e8:
            return block.sum() * 0.0
    mc = block.to(torch.complex128 if block.dtype == torch.float64 else torch.complex64)
    dev = block.device
    total = block.sum() * 0.0
    for i in over.tolist():
        left = vinv[i].to(mc.dtype).to(dev)
        right = v[:, i].to(mc.dtype).to(dev)
        lam_i = left @ mc @ right
        total = total + (lam_i.abs() - rho_max).clamp(min=0.0) ** 2
    return total


def normalization_stats(x: np.ndarray, encoder_input: str) -> Dict[str, np.ndarray]:
    """Means and standard deviations of the states and the encoder input over ``x`` (N, S+1, 3)."""
    flat = x.reshape(-1, 3)
    x_mean = flat.mean(axis=0)
    x_std = np.maximum(flat.std(axis=0), 1e-6)
    if encoder_input == "full-state":
        g = flat
    else:
        g = np.stack([np.sin(flat[:, 2]), np.cos(flat[:, 2])], axis=1)
    enc_mean = g.mean(axis=0)
    enc_std = np.maximum(g.std(axis=0), 1e-6)
    return {"x_mean": x_mean, "x_std": x_std, "enc_mean": enc_mean, "enc_std": enc_std}


def init_seed(seed: int) -> None:
    """Seeds torch (CPU and CUDA)."""
    torch.manual_seed(seed)
    if torch.cuda.is_available():
        torch.cuda.manual_seed_all(seed)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


