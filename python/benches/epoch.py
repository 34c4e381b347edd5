"""Benchmark: one training epoch of the paper preset on the paper-sized data set (CPU).

    python python/benches/epoch.py --data data/paper [--threads 1] [--windows all|one] [--json]

Times, separately: reading and checking DIR/train.npz + val.npz, moving them into tensors, the
window draw of one epoch, the window gathers of all its batches (the "data loading" of an
epoch), the optimizer steps of the epoch, and one validation pass.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

import numpy as np
import torch

from koopman_mpc.data import load_splits
from koopman_mpc.train import resolve_config
from koopman_mpc.train.losses import total_loss, window_losses
from koopman_mpc.train.validation import validate
from koopman_mpc.train.windows import draw_windows, fixed_windows, gather
from koopman_mpc.train.net import DeepKoopman, normalization_stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--windows", choices=["all", "one"], default="all")
    ap.add_argument("--batches", type=int, default=0, help="time only this many batches and extrapolate (0 = the whole epoch)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cfg = resolve_config({"preset": args.preset, "threads": args.threads, "loss": {"windows": args.windows}})
    torch.set_flush_denormal(True)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    p, bs = cfg["loss"]["horizon"], cfg["optim"]["batch_size"]
    out = {"preset": args.preset, "threads": args.threads, "windows": args.windows, "batch_size": bs, "horizon": p}

    t = time.perf_counter()
    splits = load_splits(args.data, ("train", "val"), min_steps=p)
    out["read_npz_s"] = time.perf_counter() - t
    tr, va = splits["train"], splits["val"]
    t = time.perf_counter()
    x = torch.as_tensor(tr.x, dtype=torch.float32)
    u = torch.as_tensor(tr.u, dtype=torch.float32)
    val = {"x": torch.as_tensor(va.x, dtype=torch.float32), "u": torch.as_tensor(va.u, dtype=torch.float32), "pairs": torch.as_tensor(fixed_windows(va.n, va.steps, p))}
    out["to_tensors_s"] = time.perf_counter() - t
    model = DeepKoopman(cfg["model"], normalization_stats(tr.x, cfg["model"]["encoder_input"])).float()
    opt = torch.optim.Adam(model.parameters(), lr=cfg["optim"]["lr"])
    rng = np.random.default_rng(0)

    t = time.perf_counter()
    pairs = torch.as_tensor(draw_windows(rng, x.shape[0], u.shape[1], p, args.windows))
    out["draw_windows_s"] = time.perf_counter() - t
    nb = math.ceil(pairs.shape[0] / bs)
    run = nb if args.batches <= 0 else min(nb, args.batches)
    out["windows"] = int(pairs.shape[0])
    out["batches_per_epoch"] = nb
    gather_s = 0.0
    step_s = 0.0
    for b in range(run):
        t = time.perf_counter()
        xw, uw = gather(x, u, pairs[b * bs : (b + 1) * bs], p)
        gather_s += time.perf_counter() - t
        t = time.perf_counter()
        terms = total_loss(window_losses(model, xw, uw, cfg), model, cfg)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
        step_s += time.perf_counter() - t
    scale = nb / run
    out["batches_timed"] = run
    out["gather_epoch_s"] = gather_s * scale
    out["steps_epoch_s"] = step_s * scale
    out["ms_per_batch"] = 1000 * step_s / run
    out["epoch_s"] = out["draw_windows_s"] + out["gather_epoch_s"] + out["steps_epoch_s"]
    out["data_fraction"] = (out["draw_windows_s"] + out["gather_epoch_s"]) / out["epoch_s"]
    t = time.perf_counter()
    validate(model, val, cfg)
    out["validation_s"] = time.perf_counter() - t
    out["torch"] = torch.__version__
    out["cpu"] = platform.processor() or platform.machine()
    out["load_average"] = os.getloadavg()
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:20s} {v:.4g}" if isinstance(v, float) else f"{k:20s} {v}")


if __name__ == "__main__":
    main()
