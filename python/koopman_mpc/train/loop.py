"""The training loop: Adam over the shuffled windows (:mod:`.windows`) with the losses of
eqs. 14–18 (:mod:`.losses`), validation (:mod:`.validation`), learning-rate decay, early stopping,
the checkpoint and losses after every epoch (:mod:`.state`), and the export of the best epoch's
model (:mod:`.export`).
"""

from __future__ import annotations

import copy
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from typing import Any, Dict, List, Optional

import numpy as np
import torch

from .. import data as data_mod
from ..model_file import write_atomic
from . import config as config_mod
from .export import export_bytes
from .losses import LOSS_KEYS, total_loss, window_losses
from .net import DeepKoopman, count_parameters, init_seed, normalization_stats
from .state import (
    CHECKPOINT,
    RunPaths,
    State,
    TrainError,
    check_writable,
    default_run_dir,
    load_checkpoint,
    plot_history,
    save_checkpoint,
    write_csv,
)
from .validation import validate
from .windows import draw_windows, fixed_windows, gather

__all__ = ["Result", "TrainError", "default_run_dir", "load_trained", "pick_device", "train"]


def pick_device(name: str) -> torch.device:
    """``auto``: CUDA when available, else CPU."""
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainError("config: `device = \"cuda\"` but no CUDA device is available")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


@dataclass
class Result:
    """Outcome of :func:`train`."""

    model_path: Optional[str]
    run_dir: str
    epochs: int
    best_epoch: int
    best: Dict[str, float]
    history: List[Dict[str, float]]
    train_time_s: float
    spectral_radius: float
    interrupted: bool = False
    stop_reason: str = ""


def _to_tensor(a: np.ndarray, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(a), dtype=dtype).to(device)


@dataclass
class _Run:
    """Everything one training run holds between its steps (built by :func:`_set_up`)."""

    cfg: Dict
    data_dir: Optional[str]
    paths: RunPaths
    train_split: data_mod.Split
    fingerprint: Dict[str, Any]
    stats: Dict
    device: torch.device
    dtype: torch.dtype
    rng: np.random.Generator
    model: DeepKoopman
    opt: torch.optim.Optimizer
    state: State
    x_train: torch.Tensor
    u_train: torch.Tensor
    val: Dict[str, torch.Tensor]


@dataclass
class _EpochTrain:
    """What one pass over the training windows measured (:func:`_train_epoch`)."""

    sums: Dict[str, float]
    seen: int
    data_time: float
    train_time: float
    bar: Any


def train(
    cfg: Dict,
    data_dir: Optional[str],
    out: str,
    *,
    run_dir: Optional[str] = None,
    resume: bool = False,
    progress: bool = True,
    splits: Optional[Dict[str, data_mod.Split]] = None,
    log=print,
) -> Result:
    """Trains a deep Koopman model and writes it to ``out`` (see the module docs).

    ``splits`` (``{"train": Split, "val": Split}``) replaces ``data_dir`` for in-memory data.
    Raises :class:`TrainError`, :class:`~koopman_mpc.train.config.ConfigError` or
    :class:`~koopman_mpc.data.DataError` before training when something is wrong;
    ``KeyboardInterrupt`` after leaving the last epoch's checkpoint (no model is written).

    The steps: :func:`_set_up` (checks, data, model, optimizer, or the checkpoint to resume
    from), per epoch :func:`_train_epoch` (Adam over the shuffled windows), :func:`_validate_epoch`
    (the validation losses and rollouts) and :func:`_end_epoch` (best model, learning-rate decay,
    early stopping, checkpoint), then :func:`_export` (the best epoch's model file).
    """
    run = _set_up(cfg, data_dir, out, run_dir=run_dir, resume=resume, splits=splits, log=log)
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    oc = cfg["optim"]
    state = run.state
    interrupted = False
    stop_reason = ""
    t_start = time.perf_counter() - state.elapsed_s
    try:
        while state.epoch < oc["max_epochs"] and not state.finished:
            epoch = state.epoch + 1
            ep = _train_epoch(run, epoch, tqdm if progress else None)
            row = _validate_epoch(run, epoch, ep)
            improved, reason = _end_epoch(run, epoch, row, t_start)
            stop_reason = reason or stop_reason
            _log_epoch(row, ep, improved, tqdm, log)
        if not stop_reason:
            stop_reason = f"max_epochs ({oc['max_epochs']}) reached"
    except KeyboardInterrupt:
        interrupted = True
    total_time = time.perf_counter() - t_start
    write_csv(run.paths.csv, state.history)
    plot_history(run.paths.png, state.history, title=f"deep Koopman ({cfg['']['preset']} preset)")
    if interrupted:
        log(
            f"interrupted during epoch {state.epoch + 1}: checkpoint of epoch {state.epoch} kept at "
            f"`{run.paths.checkpoint}`; no model written. Continue with --resume."
        )
        raise KeyboardInterrupt
    return _export(run, total_time, stop_reason, log)


def _set_up(
    cfg: Dict,
    data_dir: Optional[str],
    out: str,
    *,
    run_dir: Optional[str],
    resume: bool,
    splits: Optional[Dict[str, data_mod.Split]],
    log,
) -> _Run:
    """Checks the config, the output and the data, then builds the model and the optimizer
    (fresh, seeded, with a first checkpoint; or from the checkpoint when resuming). Everything
    that can be refused is refused here, before the first epoch."""
    paths = RunPaths(model=out, run_dir=run_dir or default_run_dir(out))
    checkpoint = None
    if resume:
        checkpoint = load_checkpoint(paths.checkpoint)
        checkpoint["config"] = config_mod.upgrade(checkpoint["config"])
        diff = config_mod.differences(checkpoint["config"], cfg)
        if diff:
            raise TrainError(
                f"--resume: the config differs from the checkpoint's in {', '.join(diff)} "
                f"(only {', '.join(config_mod.resumable_keys())} may change)"
            )
    check_writable(paths)
    g = cfg[""]
    p = cfg["loss"]["horizon"]
    if splits is None:
        if data_dir is None:
            raise TrainError("no data: give --data DIR")
        splits = data_mod.load_splits(data_dir, ("train", "val"), min_steps=p)
    else:
        for name in ("train", "val"):
            if splits[name].steps < p:
                raise data_mod.DataError(f"{name}: trajectories have {splits[name].steps} steps, fewer than the horizon {p}")
    train_split, val_split = splits["train"], splits["val"]
    if train_split.dt != val_split.dt:
        raise data_mod.DataError(f"train and val splits have different dt ({train_split.dt}, {val_split.dt})")
    max_n = cfg["optim"]["max_train_trajectories"]
    x_train_np = train_split.x[:max_n] if max_n else train_split.x
    u_train_np = train_split.u[:max_n] if max_n else train_split.u
    fingerprint = {"train_shape": list(x_train_np.shape), "val_shape": list(val_split.x.shape), "dt": train_split.dt}
    if checkpoint is not None and checkpoint["fingerprint"] != fingerprint:
        raise TrainError(f"--resume: the data differ from the checkpoint's ({checkpoint['fingerprint']} vs {fingerprint})")

    torch.set_flush_denormal(True)
    torch.set_num_threads(g["threads"])
    device = pick_device(g["device"])
    dtype = torch.float64 if g["dtype"] == "float64" else torch.float32
    if device.type == "cpu":
        torch.use_deterministic_algorithms(True)
    init_seed(g["seed"])
    rng = np.random.default_rng(g["seed"])

    stats = normalization_stats(x_train_np, cfg["model"]["encoder_input"]) if checkpoint is None else checkpoint["stats"]
    model = DeepKoopman(cfg["model"], stats).to(dtype=dtype, device=device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg["optim"]["lr"])
    state = State()
    if checkpoint is not None:
        model.load_state_dict(checkpoint["model"])
        opt.load_state_dict(checkpoint["optimizer"])
        rng.bit_generator.state = checkpoint["rng"]
        state = State(**checkpoint["state"])
        log(f"resuming from `{paths.checkpoint}` after epoch {state.epoch}")
    else:
        save_checkpoint(paths, model, opt, rng, state, cfg, stats, fingerprint)
    write_atomic(paths.config, config_mod.to_toml(cfg).encode())

    x_train = _to_tensor(x_train_np, device, dtype)
    u_train = _to_tensor(u_train_np, device, dtype)
    val = {
        "x": _to_tensor(val_split.x, device, dtype),
        "u": _to_tensor(val_split.u, device, dtype),
        "pairs": torch.as_tensor(fixed_windows(val_split.n, val_split.steps, p), device=device),
    }
    if cfg["optim"]["monitor"] == "val_rmse_heading" and cfg["validation"]["rollout_trajectories"] == 0:
        raise TrainError("config: `optim.monitor = \"val_rmse_heading\"` needs `validation.rollout_trajectories > 0`")
    log(
        f"training {cfg['model']['structure']} deep Koopman (preset {g['preset']}, L={cfg['model']['lifted_dim']}, "
        f"{count_parameters(model)} parameters) on {device} ({dtype}, {g['threads']} threads): "
        f"{x_train.shape[0]} train / {val['x'].shape[0]} val trajectories of {train_split.steps} steps, dt {train_split.dt}"
    )
    return _Run(
        cfg=cfg,
        data_dir=data_dir,
        paths=paths,
        train_split=train_split,
        fingerprint=fingerprint,
        stats=stats,
        device=device,
        dtype=dtype,
        rng=rng,
        model=model,
        opt=opt,
        state=state,
        x_train=x_train,
        u_train=u_train,
        val=val,
    )


def _train_epoch(run: _Run, epoch: int, tqdm) -> _EpochTrain:
    """One pass of Adam over this epoch's windows (drawn from ``run.rng``), in batches; the
    mean loss terms over the windows. ``tqdm``: the progress bar's class, or ``None``."""
    cfg, oc, p = run.cfg, run.cfg["optim"], run.cfg["loss"]["horizon"]
    model, opt = run.model, run.opt
    t0 = time.perf_counter()
    pairs = torch.as_tensor(
        draw_windows(run.rng, run.x_train.shape[0], run.u_train.shape[1], p, cfg["loss"]["windows"]), device=run.device
    )
    nb = math.ceil(pairs.shape[0] / oc["batch_size"])
    sums = {k: 0.0 for k in LOSS_KEYS}
    seen = 0
    data_time = 0.0
    bar = None
    if tqdm is not None:
        bar = tqdm(total=nb, desc=f"epoch {epoch}", leave=False, dynamic_ncols=True, file=sys.stderr)
    for bi in range(nb):
        td = time.perf_counter()
        xw, uw = gather(run.x_train, run.u_train, pairs[bi * oc["batch_size"] : (bi + 1) * oc["batch_size"]], p)
        data_time += time.perf_counter() - td
        terms = total_loss(window_losses(model, xw, uw, cfg), model, cfg)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        if oc["grad_clip"] > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), oc["grad_clip"])
        opt.step()
        b = xw.shape[0]
        for k in LOSS_KEYS:
            sums[k] += float(terms[k].detach()) * b
        seen += b
        if not math.isfinite(float(terms["loss"].detach())):
            raise TrainError(
                f"epoch {epoch}: the loss became {float(terms['loss'].detach())} (lower `optim.lr` or set `optim.grad_clip`)"
            )
        if bar is not None:
            bar.update(1)
            if bi % 10 == 0 or bi == nb - 1:
                bar.set_postfix({k: f"{sums[k] / seen:.3g}" for k in ("loss", "lp", "ll", "lr")}, refresh=False)
    if bar is not None:
        bar.close()
    return _EpochTrain(sums=sums, seen=seen, data_time=data_time, train_time=time.perf_counter() - t0, bar=bar)


def _validate_epoch(run: _Run, epoch: int, ep: _EpochTrain) -> Dict[str, float]:
    """The epoch's row of the history: the training means, the validation losses and rollout
    RMSEs, ``ρ(A)``, the spread of the encoder's outputs (a collapse shows here) and the
    times."""
    model = run.model
    row: Dict[str, float] = {"epoch": epoch, "lr": run.opt.param_groups[0]["lr"]}
    row.update({f"train_{k}": v / max(ep.seen, 1) for k, v in ep.sums.items()})
    tv = time.perf_counter()
    row.update(validate(model, run.val, run.cfg))
    row["spectral_radius"] = model.spectral_radius()
    with torch.no_grad():
        enc = model.encode(run.x_train[:256].reshape(-1, 3))
        row["encoder_std"] = float(enc.std(dim=0).mean())
    row["epoch_time_s"] = ep.train_time
    row["data_time_s"] = ep.data_time
    row["val_time_s"] = time.perf_counter() - tv
    return row


def _end_epoch(run: _Run, epoch: int, row: Dict[str, float], t_start: float):
    """Records the epoch: keeps the best weights by the monitored value, decays the learning
    rate on a plateau, decides on early stopping or the time budget, and writes the checkpoint
    and the losses CSV. Returns (improved, the stop reason or "")."""
    oc, state, model, opt = run.cfg["optim"], run.state, run.model, run.opt
    monitor = oc["monitor"]
    stop_reason = ""
    state.history.append(row)
    state.epoch = epoch
    value = row[monitor]
    improved = value < state.best_value * (1.0 - oc["min_delta"]) if math.isfinite(state.best_value) else True
    if improved:
        state.best_value = value
        state.best_epoch = epoch
        state.best_state = {k: v.detach().clone().cpu() for k, v in model.state_dict().items()}
        state.bad_epochs = 0
    else:
        state.bad_epochs += 1
    # learning-rate decay on a plateau of the monitored value
    if oc["lr_decay_factor"] < 1.0:
        if value < state.lr_best:
            state.lr_best = value
            state.lr_bad_epochs = 0
        else:
            state.lr_bad_epochs += 1
            if state.lr_bad_epochs > oc["lr_decay_patience"]:
                for grp in opt.param_groups:
                    grp["lr"] = max(grp["lr"] * oc["lr_decay_factor"], oc["min_lr"])
                state.lr_bad_epochs = 0
    state.elapsed_s = time.perf_counter() - t_start
    if state.bad_epochs > oc["patience"]:
        state.finished = True
        stop_reason = f"early stop: no improvement of {monitor} for {state.bad_epochs} epochs"
    elif oc["max_time_min"] > 0 and state.elapsed_s > 60 * oc["max_time_min"]:
        state.finished = True
        stop_reason = f"time budget of {oc['max_time_min']} min reached"
    save_checkpoint(run.paths, model, opt, run.rng, state, run.cfg, run.stats, run.fingerprint)
    write_csv(run.paths.csv, state.history)
    return improved, stop_reason


def _log_epoch(row: Dict[str, float], ep: _EpochTrain, improved: bool, tqdm, log) -> None:
    """One line per epoch: through tqdm while a bar is shown, else ``log``."""
    msg = (
        f"epoch {int(row['epoch']):4d}  loss {row['train_loss']:.4g} (Lp {row['train_lp']:.3g} Ll {row['train_ll']:.3g} "
        f"Lr {row['train_lr']:.3g} L2 {row['train_l2']:.3g})  val {row['val_loss']:.4g}"
    )
    if "val_rmse_heading" in row:
        msg += f"  θ-RMSE {row['val_rmse_heading']:.4f}"
    msg += f"  ρ(A) {row['spectral_radius']:.4f}  {ep.train_time:.1f}s" + ("  *" if improved else "")
    if ep.bar is not None:
        tqdm.write(msg, file=sys.stderr)
    else:
        log(msg)


def _export(run: _Run, total_time: float, stop_reason: str, log) -> Result:
    """Loads the best epoch's weights and writes the model file (atomically) with its
    provenance; the :class:`Result` of the run."""
    cfg, state, model, paths = run.cfg, run.state, run.model, run.paths
    g = cfg[""]
    if state.best_state is None:
        raise TrainError("no epoch finished: nothing to export")
    model.load_state_dict({k: v.to(run.device) for k, v in state.best_state.items()})
    best = {k: v for k, v in state.history[state.best_epoch - 1].items()}
    rho = model.spectral_radius()
    provenance = {
        "method": "deep-koopman",
        "trainer": "koopman_mpc.train",
        "preset": g["preset"],
        "config": json.dumps(cfg[""] | {s: cfg[s] for s in cfg if s}),
        "data": os.fspath(run.data_dir) if run.data_dir else "in-memory",
        "epochs": state.epoch,
        "best_epoch": state.best_epoch,
        "val_rmse_heading": best.get("val_rmse_heading", float("nan")),
        "val_loss": best.get("val_loss", float("nan")),
        "spectral_radius": rho,
        "train_time_s": round(total_time, 1),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }
    model_cpu = copy.deepcopy(model).to("cpu")
    write_atomic(paths.model, export_bytes(model_cpu, run.train_split.dt, provenance))
    log(
        f"{stop_reason}; best epoch {state.best_epoch} ({cfg['optim']['monitor']} {state.best_value:.5g}), ρ(A) {rho:.5f}, "
        f"{total_time:.0f} s; model written to `{paths.model}`"
    )
    return Result(
        model_path=paths.model,
        run_dir=paths.run_dir,
        epochs=state.epoch,
        best_epoch=state.best_epoch,
        best=best,
        history=state.history,
        train_time_s=total_time,
        spectral_radius=rho,
        stop_reason=stop_reason,
    )


def load_trained(run_dir: str, which: str = "best") -> DeepKoopman:
    """The PyTorch model of a run's checkpoint (``best`` or ``last``), in float64 on the CPU."""
    ck = load_checkpoint(os.path.join(run_dir, CHECKPOINT))
    model = DeepKoopman(config_mod.upgrade(ck["config"])["model"], ck["stats"]).to(torch.float64)
    sd = ck["state"]["best_state"] if which == "best" and ck["state"]["best_state"] is not None else ck["model"]
    model.load_state_dict({k: v.to(torch.float64) if v.is_floating_point() else v for k, v in sd.items()})
    return model.eval()
