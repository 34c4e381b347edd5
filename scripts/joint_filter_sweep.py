#!/usr/bin/env python3
"""The joint filter's sweep (docs/results.md, "The pose and the disturbance together").

APST-MPC (the default controller) on every reference under the realistic robot preset, noise
seeds 0-4, without and with the paper's disturbance (`--disturbance paper`, seed 7), with the
pose and the disturbance estimated together (`[observer.filter] joint = true`, the default) and
with the cascade of the pose filter and the observer (`joint = false`, the controller before);
with the disturbance also the physics NMPC on the true bicycle told the true disturbance
(`--nmpc-oracle-disturbance`). Every run has `[solver] time_limit = 10` so that no solve stops
at the wall clock (the figures are then reproducible bit for bit). Writes one JSON line per run
to OUT/runs.jsonl and prints the Markdown table.

    python3 scripts/joint_filter_sweep.py --kmpc target/release/kmpc --out results/joint
"""
import argparse
import collections
import concurrent.futures as cf
import json
import os
import subprocess

REFS = ["circle", "double-lane-change", "square", "figure-eight"]
TIME_LIMIT = "[solver]\ntime_limit = 10.0\n"


def jobs(out, seeds, nmpc):
    tl = os.path.join(out, "tl.toml")
    cascade = os.path.join(out, "cascade.toml")
    with open(tl, "w") as f:
        f.write(TIME_LIMIT)
    with open(cascade, "w") as f:
        f.write(TIME_LIMIT + "[observer.filter]\njoint = false\n")
    for dist in ["none", "paper"]:
        for r in REFS:
            for s in seeds:
                base = ["--robot", "realistic", "--robot-seed", str(s), "--disturbance", dist]
                yield "joint", dist, r, s, base + ["--config", tl]
                yield "cascade", dist, r, s, base + ["--config", cascade]
                if nmpc and dist == "paper":
                    yield "nmpc oracle", dist, r, s, base + [
                        "--config", tl, "--controller", "nmpc", "--nmpc-params", "plant",
                        "--nmpc-oracle-disturbance"]


def run(kmpc, job):
    name, dist, ref, seed, args = job
    p = subprocess.run([kmpc, "run", "--reference", ref, "--json"] + args,
                       capture_output=True, text=True)
    row = dict(ctrl=name, dist=dist, ref=ref, seed=seed)
    if p.returncode != 0:
        return dict(row, error=p.stderr[-400:])
    m = json.loads(p.stdout)["metrics"]
    return dict(row, rmse_mm=m["rmse_position_settled"] * 1e3, solves=m["solves"],
                fallbacks=m["fallbacks"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--kmpc", default="target/release/kmpc")
    ap.add_argument("--out", default="results/joint")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-nmpc", action="store_true")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    todo = list(jobs(a.out, range(a.seeds), not a.no_nmpc))
    with cf.ThreadPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(lambda j: run(a.kmpc, j), todo))
    with open(os.path.join(a.out, "runs.jsonl"), "w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    cells = collections.defaultdict(list)
    for r in rows:
        if "error" in r:
            print("error", r)
            continue
        cells[(r["dist"], r["ctrl"], r["ref"])].append(r)
    print("| disturbance, estimator | " + " | ".join(REFS) + " | solves (circle) |")
    print("|---|" + "---:|" * (len(REFS) + 1))
    for dist in ["none", "paper"]:
        for ctrl in ["joint", "cascade", "nmpc oracle"]:
            if (dist, ctrl, REFS[0]) not in cells:
                continue
            out = []
            for ref in REFS:
                c = cells[(dist, ctrl, ref)]
                mean = sum(x["rmse_mm"] for x in c) / len(c)
                seeds = ", ".join(f"{x['rmse_mm']:.1f}" for x in sorted(c, key=lambda x: x["seed"]))
                out.append(f"{mean:.1f} ({seeds})")
            c = cells[(dist, ctrl, "circle")]
            solves = sum(x["solves"] for x in c) / len(c)
            print(f"| {dist}, {ctrl} | " + " | ".join(out) + f" | {solves:.0f} |")


if __name__ == "__main__":
    main()
