#!/usr/bin/env python3
"""The controller's QPs through a second, independent solver, in the same run as ours.

Runs `kmpc bench --export-qps` (periodic MPC, N = 25, the 20-s circle: the relaxed QP of each
of its 400 solves, with Clarabel's solution and the median times, measured in Rust, of Clarabel
alone and of the controller's solve: the unconstrained minimizer first, Clarabel where it is
infeasible), then solves every problem with

  * DAQP (dual active-set, dense: `pip install daqp`), the solver the issue compared against;
  * OSQP (ADMM, sparse: `pip install osqp`), eps_abs = eps_rel = 1e-6;
  * Clarabel's own Python package (`pip install clarabel`), to show what the Python call adds.

Each Python figure is the median over the problems of the best of --repeats calls (setup and
solve: every problem is new to them), wall clock around the call, plus the solver's own
timer where it reports one (DAQP's `solve_time`, OSQP's `run_time`, Clarabel's `solve_time`).
The objectives are checked against Clarabel's (relative difference printed; a failure where
DAQP's exact active-set solution differs by more than 10× Clarabel's tolerance).

    cargo build --release -p kmpc
    python3 scripts/second_solver.py --kmpc target/release/kmpc [--json]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np


def load(kmpc: str, model: str, repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "qps.json")
        subprocess.run([kmpc, "bench", "--model", model, "--repeats", str(repeats),
                        "--export-qps", path], check=True)
        with open(path) as f:
            return json.load(f)


def best_of(repeats: int, call):
    """The result of the fastest of `repeats` calls, and its wall-clock time (s)."""
    best, result = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = call()
        t = time.perf_counter() - t0
        if t < best:
            best, result = t, r
    return result, best


def objective(qp, w):
    return 0.5 * w @ qp["P"] @ w + qp["q"] @ w


def run_daqp(qp, repeats):
    import daqp
    H, f, A, b = qp["P"], qp["q"], qp["A"], qp["b"]
    lower = np.full_like(b, -1e30)
    sense = np.zeros(len(b), dtype=np.int32)
    (w, _, flag, info), wall = best_of(repeats, lambda: daqp.solve(H, f, A, b, lower, sense))
    assert flag >= 1, f"DAQP exit flag {flag}"
    return w, wall, info.get("solve_time")


def run_osqp(qp, repeats):
    import osqp
    from scipy import sparse
    P, A = sparse.csc_matrix(np.triu(qp["P"])), sparse.csc_matrix(qp["A"])
    lower = np.full_like(qp["b"], -np.inf)

    def call():
        s = osqp.OSQP()
        s.setup(P, qp["q"], A, lower, qp["b"], verbose=False, eps_abs=1e-6, eps_rel=1e-6)
        return s.solve()

    r, wall = best_of(repeats, call)
    assert r.info.status_val == 1, r.info.status
    return r.x, wall, r.info.run_time


def run_clarabel(qp, repeats, tolerance):
    import clarabel
    from scipy import sparse
    P, A = sparse.csc_matrix(np.triu(qp["P"])), sparse.csc_matrix(qp["A"])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = tolerance

    def call():
        return clarabel.DefaultSolver(P, qp["q"], A, qp["b"],
                                      [clarabel.NonnegativeConeT(len(qp["b"]))], settings).solve()

    r, wall = best_of(repeats, call)
    return np.array(r.x), wall, r.solve_time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kmpc", default="target/release/kmpc")
    ap.add_argument("--model", default="default")
    ap.add_argument("--repeats", type=int, default=5, help="calls per problem (best taken)")
    ap.add_argument("--qps", help="an export of `kmpc bench --export-qps` instead of running it")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.qps:
        with open(args.qps) as f:
            export = json.load(f)
    else:
        export = load(args.kmpc, args.model, args.repeats)
    qps = [dict(P=np.array(q["p"]), q=np.array(q["q"]), A=np.array(q["a"]), b=np.array(q["b"]),
                w=np.array(q["solution"]), clarabel=q["clarabel_s"], ours=q["ours_s"],
                unconstrained=q["unconstrained"]) for q in export["qps"]]
    solvers = {
        "daqp": lambda qp: run_daqp(qp, args.repeats),
        "osqp": lambda qp: run_osqp(qp, args.repeats),
        "clarabel_python": lambda qp: run_clarabel(qp, args.repeats, export["clarabel_tolerance"]),
    }
    report = {"source": export["source"], "problems": len(qps),
              "variables": len(qps[0]["q"]) if qps else 0,
              "rows": len(qps[0]["b"]) if qps else 0,
              "clarabel_rust_median_s": statistics.median(q["clarabel"] for q in qps),
              "ours_median_s": statistics.median(q["ours"] for q in qps),
              "ours_unconstrained_fraction": sum(q["unconstrained"] for q in qps) / max(1, len(qps))}
    for name, solve in solvers.items():
        walls, internal, gaps = [], [], []
        for qp in qps:
            w, wall, own = solve(qp)
            walls.append(wall)
            if own is not None:
                internal.append(own)
            ours, theirs = objective(qp, qp["w"]), objective(qp, w)
            gaps.append(abs(ours - theirs) / max(1.0, abs(theirs)))
        report[name] = {
            "median_wall_s": statistics.median(walls),
            "median_own_timer_s": statistics.median(internal) if internal else None,
            "max_relative_objective_difference": max(gaps),
            "ours_over_it_wall": report["ours_median_s"] / statistics.median(walls),
            "clarabel_rust_over_it_wall": report["clarabel_rust_median_s"] / statistics.median(walls),
        }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{report['problems']} QPs ({report['variables']} variables, {report['rows']} rows): "
              f"{report['source']}")
        print(f"  Clarabel (Rust, in place)        median {report['clarabel_rust_median_s'] * 1e6:8.1f} µs")
        print(f"  ours (unconstrained first, then Clarabel) median {report['ours_median_s'] * 1e6:8.1f} µs; "
              f"the unconstrained minimizer feasible in {report['ours_unconstrained_fraction']:.0%}")
        for name in solvers:
            r = report[name]
            own = r["median_own_timer_s"]
            own = f", own timer {own * 1e6:7.1f} µs" if own is not None else ""
            print(f"  {name:32s} median {r['median_wall_s'] * 1e6:8.1f} µs{own}; ours/it "
                  f"{r['ours_over_it_wall']:.2f}; objective within {r['max_relative_objective_difference']:.1e}")
    bound = 10 * export["clarabel_tolerance"]
    if report["daqp"]["max_relative_objective_difference"] > bound:
        print(f"Clarabel's objectives differ from DAQP's exact ones by more than {bound:g}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
