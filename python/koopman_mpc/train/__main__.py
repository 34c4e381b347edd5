"""``python -m koopman_mpc.train --config CONFIG.toml --data DIR --out MODEL``."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from typing import List, Optional

HELP = """\
Train the deep Koopman model of the paper's §2.2 (deep EDMD: z = [x; enc(x)], learnable A, B,
loss α Lp + β Ll + γ Lr + μ L2 over p-step windows, Adam) on a data set written by
`kmpc dataset --out DIR` (DIR/train.npz and DIR/val.npz), and write it in the model file format
(docs/model-format.md) that every kmpc command reads.

Presets (the base values a config file overrides):
  paper    Table 2: lr 1e-4, batch 128, L 13, p 43, α=β=γ=μ=1, full-state encoder, MLP decoder,
           input-linear model, A unconstrained
  default  ours (docs/design.md#symmetry): encoder reads (sin θ, cos θ), X, Y, θ only as the
           identity part of z, spectral radius of A kept ≤ 1 (penalty), lr 1e-3 with decay,
           relative Ll
  fast     a small network for tests

The run directory (default MODEL.run/) holds checkpoint.pt (rewritten after every epoch:
--resume continues from it), losses.csv, losses.png and config.toml. Ctrl-C keeps the last
epoch's checkpoint and writes no model (SIGTERM too); the model file is written once, atomically, at the end.
"""


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; returns the exit status (0, 2 for bad input, 130 when interrupted)."""
    ap = argparse.ArgumentParser(
        prog="python -m koopman_mpc.train", description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--config", help="TOML config (keys: see python/configs/*.toml); omitted: the preset alone")
    ap.add_argument("--preset", choices=["paper", "default", "fast"], help="preset (overrides the file's `preset`)")
    ap.add_argument("--data", required=True, help="data set directory (DIR/train.npz, DIR/val.npz)")
    ap.add_argument("--out", required=True, help="model file to write (e.g. model.safetensors)")
    ap.add_argument("--run-dir", help="checkpoints, losses CSV/PNG (default: OUT.run)")
    ap.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt")
    ap.add_argument("--threads", type=int, help="torch CPU threads (overrides `threads`, default 2)")
    ap.add_argument("--device", choices=["auto", "cpu", "cuda"], help="overrides `device`")
    ap.add_argument("--max-epochs", type=int, help="overrides `optim.max_epochs`")
    ap.add_argument("--max-time-min", type=float, help="overrides `optim.max_time_min` (wall-clock budget, 0 = none)")
    ap.add_argument("--seed", type=int, help="overrides `seed`")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-verify", action="store_true", help="skip the Rust-vs-PyTorch check of the export")
    ap.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    args = ap.parse_args(argv)

    from .config import ConfigError, load, resolve

    log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    try:
        cfg = load(args.config, args.preset) if args.config else resolve({}, args.preset or "default")
        overrides = {"threads": args.threads, "device": args.device, "seed": args.seed}
        user = {k: v for k, v in overrides.items() if v is not None}
        optim = {"max_epochs": args.max_epochs, "max_time_min": args.max_time_min}
        from .config import set_checked

        for k, v in user.items():
            set_checked(cfg, "", k, v)
        for k, v in optim.items():
            if v is not None:
                set_checked(cfg, "optim", k, v)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    try:
        import torch  # noqa: F401
    except ImportError:
        print("error: training needs PyTorch: pip install './python[train]'", file=sys.stderr)
        return 2
    from ..data import DataError, load_splits
    from .loop import TrainError, train

    def on_term(_sig, _frame):
        raise KeyboardInterrupt  # SIGTERM ends like Ctrl-C: last checkpoint kept, no model

    signal.signal(signal.SIGTERM, on_term)
    try:
        result = train(cfg, args.data, args.out, run_dir=args.run_dir, resume=args.resume, progress=not args.no_progress, log=log)
    except (ConfigError, DataError, TrainError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    summary = {
        "model": result.model_path,
        "run_dir": result.run_dir,
        "epochs": result.epochs,
        "best_epoch": result.best_epoch,
        "stop_reason": result.stop_reason,
        "train_time_s": result.train_time_s,
        "spectral_radius": result.spectral_radius,
        "best": result.best,
    }
    if not args.no_verify:
        try:
            from .export import parity
            from .loop import load_trained

            val = load_splits(args.data, ("val",))["val"]
            k = min(64, val.n)
            summary["parity_max_abs"] = parity(load_trained(result.run_dir), result.model_path, val.x[:k], val.u[:k])
            worst = max(summary["parity_max_abs"].values())
            log(f"export check (Rust vs PyTorch, float64, {k} val trajectories): max |Δ| {worst:.2e}")
            if not math.isfinite(worst) or worst > 1e-6:
                print("error: the exported model disagrees with PyTorch", file=sys.stderr)
                return 1
        except ImportError as e:
            log(f"export check skipped: {e}")
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
