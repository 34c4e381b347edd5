"""Closed-loop comparison of control models (Ts = 0.05 s) with the Rust controller.

    python python/scripts/control_compare.py --model edmd=models/default.safetensors \
        --model deep=models/deep-koopman.safetensors [--json]

For each model, reference (circle, double lane change, square, figure eight), controller
(periodic MPC, ESO-APST-MPC ε = 0.6) and disturbance (none, the paper's t = 0 / 9 s scenario),
runs 20 s from the origin (the reference starts elsewhere: a transient, paper §5.2) and reports
the settled position RMSE and maximum |x_e|, |y_e| (t ≥ 5 s), solves and solve time.
"""

from __future__ import annotations

import argparse
import json

from koopman_mpc import KoopmanModel, mpc

REFERENCES = ["circle", "double-lane-change", "square", "figure-eight"]
CONTROLLERS = {"MPC": "mpc", "ESO-APST-MPC ε=0.6": "eso-apst:0.6"}
DISTURBANCES = {"none": None, "paper": {"scenario": "paper", "seed": 7}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", action="append", required=True, metavar="NAME=PATH")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    models = []
    for spec in args.model:
        name, _, path = spec.partition("=")
        models.append((name, KoopmanModel.load(path)))
    rows = []
    for ref in REFERENCES:
        for dname, dist in DISTURBANCES.items():
            for cname, ctrl in CONTROLLERS.items():
                for name, m in models:
                    r = mpc.run_closed_loop(m, ref, ctrl, run={"steps": args.steps, "settle_time": 5.0}, disturbance=dist)
                    mt = r["metrics"]
                    rows.append(
                        {
                            "reference": ref,
                            "disturbance": dname,
                            "controller": cname,
                            "model": name,
                            "rmse_settled": mt["rmse_position_settled"],
                            "max_xe_settled": mt["max_abs_xe_settled"],
                            "max_ye_settled": mt["max_abs_ye_settled"],
                            "solves": mt["solves"],
                            "fallbacks": mt["fallbacks"],
                            "solve_time_ms": 1000 * mt["total_solve_time"],
                        }
                    )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| reference | disturbance | controller | model | position RMSE (m) | max abs x_e, y_e (m) | solves | fallbacks | solve time (ms) |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['reference']} | {r['disturbance']} | {r['controller']} | {r['model']} | {r['rmse_settled']:.4f} | "
            f"{r['max_xe_settled']:.4f}, {r['max_ye_settled']:.4f} | {r['solves']} | {r['fallbacks']} | {r['solve_time_ms']:.0f} |"
        )


if __name__ == "__main__":
    main()
