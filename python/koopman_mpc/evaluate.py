"""``python -m koopman_mpc.evaluate``: the paper's Table 3 from Python, and a figure like its
Figs. 4–6.

Table 3: heading RMSE (eq. 49) of the open-loop prediction over each test trajectory (from its
first state, under its recorded inputs, every step decoded; ``koopman::eval``), also X, Y and
the RMSE over the first ``--short-horizon`` steps (the MPC's horizon). Rows: the local
linearization of the nominal model at the origin and the mean training input, EDMD fitted on the training split (the
``koopman`` crate's default dictionary, or ``--edmd-config``), and each ``--model NAME=PATH``.

Figure: the double lane change (the paper's "double-shift"): the true plant and every model
driven open loop by the reference's feed-forward input from the same initial state — heading
(Fig. 4), the steering input (Fig. 5) and the errors of X, Y, θ (Fig. 6).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Dict, List, Optional, Tuple

import numpy as np

from . import KoopmanModel, evaluate as rust_evaluate, fit_edmd, linearize, sim
from .data import DataError, load_split

PAPER_TABLE3 = {"linearized": 1.65, "edmd": 0.44, "deep-koopman": 0.12}


def _as_dict(split) -> Dict[str, object]:
    return {"x": split.x, "u": split.u, "dt": split.dt, **split.params}


def table3(
    models: List[Tuple[str, KoopmanModel]], test, short_horizon: int = 25, horizon: Optional[int] = None, threads: int = 2
) -> List[Dict[str, object]]:
    """One row per model: RMSE of X, Y, θ over ``horizon`` steps and the first ``short_horizon``."""
    rows = []
    data = _as_dict(test)
    for name, m in models:
        t = time.perf_counter()
        r = rust_evaluate(m, data, horizon=horizon, short_horizon=short_horizon, threads=threads)
        rows.append(
            {
                "model": name,
                "kind": m.kind,
                "structure": m.structure,
                "lifted_dim": m.lifted_dim,
                "rmse_heading": r["rmse"][2],
                "rmse_x": r["rmse"][0],
                "rmse_y": r["rmse"][1],
                "rmse_heading_short": r["rmse_short"][2],
                "rmse_x_short": r["rmse_short"][0],
                "rmse_y_short": r["rmse_short"][1],
                "horizon": r["horizon"],
                "short_horizon": r["short_horizon"],
                "spectral_radius": m.spectral_radius,
                "eval_s": time.perf_counter() - t,
            }
        )
    return rows


def format_table(rows: List[Dict[str, object]]) -> str:
    """Markdown table of :func:`table3` rows."""
    h = rows[0]["horizon"] if rows else 0
    hs = rows[0]["short_horizon"] if rows else 0
    out = [
        f"| model | kind | structure | L | θ RMSE ({h} steps, rad) | X, Y RMSE (m) | θ RMSE ({hs} steps) | ρ(A) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['model']} | {r['kind']} | {r['structure']} | {r['lifted_dim']} | {r['rmse_heading']:.4f} | "
            f"{r['rmse_x']:.3f}, {r['rmse_y']:.3f} | {r['rmse_heading_short']:.4f} | {r['spectral_radius']:.5f} |"
        )
    return "\n".join(out)


def lane_change_figure(models: List[Tuple[str, KoopmanModel]], dt: float, duration: float, path: str, plant_config=None) -> Dict[str, float]:
    """Figs. 4–6 for the double lane change; returns each model's heading RMSE on it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = sim.reference("double-lane-change", dt, duration)
    u = np.ascontiguousarray(ref["u_r"][:-1])
    x0 = ref["x_r"][0]
    plant = sim.Plant(dt, plant_config)
    truth = plant.rollout(x0, u)
    t = ref["t"]
    preds = {name: m.rollout(x0, u) for name, m in models}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 12), sharex=True)
    ax[0].plot(t, truth[:, 2], "k", lw=2, label="true (plant)")
    ax[1].plot(t[:-1], u[:, 1], "k", label="steering δ (the same for every model)")
    scores = {}
    for i, (name, p) in enumerate(preds.items()):
        c = colors[i % len(colors)]
        e = p - truth
        ax[0].plot(t, p[:, 2], "--", color=c, label=f"{name} (θ RMSE {np.sqrt(np.mean(e[1:, 2] ** 2)):.3g} rad)")
        ax[2].plot(t, e[:, 2], color=c, label=name)
        ax[3].semilogy(t[1:], np.maximum(np.hypot(e[1:, 0], e[1:, 1]), 1e-6), color=c, label=name)
        scores[name] = float(np.sqrt(np.mean(e[1:, 2] ** 2)))
    lo, hi = float(truth[:, 2].min()), float(truth[:, 2].max())
    pad = max(0.5 * (hi - lo), 0.2)
    ax[0].set_ylim(lo - pad, hi + pad)  # a diverging model leaves the plot instead of hiding the rest
    ax[2].set_ylim(-pad, pad)
    ax[0].set_ylabel("heading θ (rad)")
    ax[0].set_title(f"Fig. 4: heading over the double lane change (open loop, dt = {dt} s)")
    ax[1].set_ylabel("δ (rad)")
    ax[1].set_title("Fig. 5: front wheel steering angle (feed-forward of the reference)")
    ax[2].set_ylabel("θ̂ − θ (rad)")
    ax[2].set_title("Fig. 6: modelling errors, heading")
    ax[3].set_ylabel("|(X̂, Ŷ) − (X, Y)| (m)")
    ax[3].set_title("Fig. 6 (cont.): position error")
    ax[3].set_xlabel("t (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return scores


def plant_applied(plant, u: np.ndarray) -> np.ndarray:
    """The steering the wheels see (saturated)."""
    return np.array([plant.applied_input(ui, 0.0)[1] for ui in u])


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(
        prog="python -m koopman_mpc.evaluate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", required=True, help="data set directory (DIR/train.npz for EDMD, DIR/<split>.npz)")
    ap.add_argument("--model", action="append", default=[], metavar="NAME=PATH", help="a model file to score (repeatable)")
    ap.add_argument("--split", default="test", help="split to score on (default test)")
    ap.add_argument("--no-baselines", action="store_true", help="skip the linearization and EDMD rows")
    ap.add_argument("--edmd-config", help="EdmdConfig as TOML file (default: the koopman crate's default)")
    ap.add_argument("--horizon", type=int, help="steps predicted (default: the whole trajectory)")
    ap.add_argument("--short-horizon", type=int, default=25, help="the shorter horizon (default 25, the MPC's)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--plot", help="write the Figs. 4–6 PNG here")
    ap.add_argument("--duration", type=float, default=20.0, help="length of the lane change for the figure (s)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args(argv)
    try:
        test = load_split(args.data, args.split)
        models: List[Tuple[str, KoopmanModel]] = []
        if not args.no_baselines:
            train = load_split(args.data, "train")
            u0 = train.u.reshape(-1, 2).mean(axis=0)  # the mean training input, as `kmpc model fit`
            models.append(("local linearization", linearize(u0=u0, dt=test.dt)))
            cfg = None
            if args.edmd_config:
                with open(args.edmd_config) as f:
                    cfg = f.read()
            models.append(("EDMD", fit_edmd(_as_dict(train), cfg)))
        for spec in args.model:
            name, sep, path = spec.partition("=")
            if not sep:
                name, path = os.path.basename(spec), spec
            models.append((name, KoopmanModel.load(path)))
        if not models:
            print("error: nothing to evaluate (give --model NAME=PATH or drop --no-baselines)", file=sys.stderr)
            return 2
        rows = table3(models, test, args.short_horizon, args.horizon, args.threads)
    except (DataError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.plot:
        scores = lane_change_figure(models, test.dt, args.duration, args.plot)
        for r in rows:
            r["lane_change_rmse_heading"] = scores[r["model"]]
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_table(rows))
        print(f"\npaper's Table 3 (heading RMSE): {PAPER_TABLE3}")
        if args.plot:
            print(f"figure written to {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
