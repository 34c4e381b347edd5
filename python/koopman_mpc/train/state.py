"""What a training run keeps on disk: where it writes (the model file and the run directory
beside it), the checkpoint rewritten after every epoch (model, optimizer, random state and
:class:`State`), the losses CSV and their plot."""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np
import torch

from ..model_file import write_atomic
from .net import DeepKoopman

CHECKPOINT = "checkpoint.pt"


class TrainError(RuntimeError):
    """Training cannot start or continue (bad output path, incompatible checkpoint, …)."""


@dataclass
class RunPaths:
    """Where a run writes: the model file and the run directory beside it."""

    model: str
    run_dir: str

    @property
    def checkpoint(self) -> str:
        """The checkpoint, rewritten after every epoch."""
        return os.path.join(self.run_dir, CHECKPOINT)

    @property
    def csv(self) -> str:
        """Losses per epoch."""
        return os.path.join(self.run_dir, "losses.csv")

    @property
    def png(self) -> str:
        """Plot of the loss curves."""
        return os.path.join(self.run_dir, "losses.png")

    @property
    def config(self) -> str:
        """The resolved config of the run."""
        return os.path.join(self.run_dir, "config.toml")


def default_run_dir(model_path: str) -> str:
    """``MODEL.run/`` beside the model file."""
    return os.fspath(model_path) + ".run"


def check_writable(paths: RunPaths) -> None:
    """Fails early (before loading data) when the model or run directory cannot be written."""
    model = os.path.abspath(paths.model)
    if os.path.isdir(model):
        raise TrainError(f"output `{paths.model}` is a directory; give a file name such as model.safetensors")
    for directory in (os.path.dirname(model), os.path.abspath(paths.run_dir)):
        try:
            os.makedirs(directory, exist_ok=True)
        except OSError as e:
            raise TrainError(f"cannot create directory `{directory}`: {e.strerror or e}") from None
        probe = os.path.join(directory, f".kmpc-write-test-{os.getpid()}")
        try:
            with open(probe, "wb") as f:
                f.write(b"x")
            os.remove(probe)
        except OSError as e:
            raise TrainError(f"cannot write to `{directory}`: {e.strerror or e}") from None



@dataclass
class State:
    """What a checkpoint holds besides the model and optimizer."""

    epoch: int = 0
    history: List[Dict[str, float]] = field(default_factory=list)
    best_value: float = math.inf
    best_epoch: int = 0
    best_state: Optional[Dict[str, torch.Tensor]] = None
    bad_epochs: int = 0
    lr_bad_epochs: int = 0
    lr_best: float = math.inf
    elapsed_s: float = 0.0
    finished: bool = False


def _atomic_torch_save(obj: Any, path: str) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    write_atomic(path, buf.getvalue())


def save_checkpoint(paths: RunPaths, model: DeepKoopman, opt: torch.optim.Optimizer, rng: np.random.Generator, state: State, cfg: Dict, stats: Dict, fingerprint: Dict) -> None:
    """Writes the checkpoint atomically (a reader or a crash never sees half of it)."""
    _atomic_torch_save(
        {
            "version": 1,
            "config": cfg,
            "stats": {k: np.asarray(v) for k, v in stats.items()},
            "fingerprint": fingerprint,
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "rng": rng.bit_generator.state,
            "state": state.__dict__,
        },
        paths.checkpoint,
    )


def load_checkpoint(path: str) -> Dict[str, Any]:
    """Reads a checkpoint written by :func:`save_checkpoint`."""
    if not os.path.isfile(path):
        raise TrainError(f"--resume: no checkpoint at `{path}`")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:
        raise TrainError(f"--resume: cannot read checkpoint `{path}`: {e}") from None
    if not isinstance(ck, dict) or ck.get("version") != 1:
        raise TrainError(f"--resume: `{path}` is not a koopman_mpc checkpoint")
    return ck


def write_csv(path: str, history: List[Dict[str, float]]) -> None:
    """The losses per epoch (rewritten atomically every epoch)."""
    if not history:
        return
    keys: List[str] = []
    for row in history:
        for k in row:
            if k not in keys:
                keys.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for row in history:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    write_atomic(path, buf.getvalue().encode())


def plot_history(path: str, history: List[Dict[str, float]], title: str = "") -> bool:
    """PNG of the loss curves (train and validation terms, validation heading RMSE)."""
    if not history:
        return False
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    ep = [h["epoch"] for h in history]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    for k, style in (("train_loss", "-"), ("train_lp", "-"), ("train_ll", "-"), ("train_lr", "-"), ("val_loss", "--"), ("val_lp", "--")):
        vals = [h.get(k, float("nan")) for h in history]
        if any(v > 0 for v in vals if v == v):
            ax.semilogy(ep, vals, style, label=k)
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[1]
    for k in ("val_rmse_heading", "val_rmse_heading_h"):
        vals = [h.get(k, float("nan")) for h in history]
        if any(v == v for v in vals):
            ax.semilogy(ep, vals, label=k)
    ax2 = ax.twinx()
    ax2.plot(ep, [h.get("spectral_radius", float("nan")) for h in history], "k:", label="ρ(A)")
    ax2.set_ylabel("ρ(A)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("heading RMSE (rad)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return True

