#!/usr/bin/env python3
"""The pose filter's sweep (docs/results.md, "With the pose filter").

Every controller (APST-MPC, periodic MPC, the physics NMPC on the true bicycle) on every
reference under the realistic robot preset, noise seeds 0-4, each run with
`[solver] time_limit = 10` so that no solve stops at the wall clock (the figures are then
reproducible bit for bit); then noise alone on the circle, and APST-MPC with the filter off.
Writes one JSON line per run to OUT/runs.jsonl and prints the Markdown table.

    python3 scripts/pose_filter_sweep.py --kmpc target/release/kmpc --out results/pose-filter
"""
import argparse
import collections
import concurrent.futures as cf
import json
import os
import subprocess

REFS = ["circle", "double-lane-change", "square", "figure-eight"]
SEEDS = range(5)
TIME_LIMIT = "[solver]\ntime_limit = 10.0\n"


def jobs(out):
    tl = os.path.join(out, "tl.toml")
    off = os.path.join(out, "filter-off.toml")
    with open(tl, "w") as f:
        f.write(TIME_LIMIT)
    with open(off, "w") as f:
        f.write(TIME_LIMIT + "[observer.filter]\nenabled = false\n")
    controllers = {
        "apst": [],
        "mpc": ["--controller", "mpc"],
        "nmpc plant": ["--controller", "nmpc", "--nmpc-params", "plant"],
    }
    for r in REFS:
        for s in SEEDS:
            robot = ["--robot", "realistic", "--robot-seed", str(s)]
            for name, args in controllers.items():
                yield name, r, s, robot + ["--config", tl] + args
    for s in SEEDS:
        noise = os.path.join(out, f"noise-{s}.toml")
        with open(noise, "w") as f:
            f.write(TIME_LIMIT + f"[plant]\nseed = {s}\n[plant.measurement]\n"
                    'position_std = 0.01\nheading_std = 0.01\nheading = "wrapped"\n')
        yield "apst, noise alone", "circle", s, ["--config", noise]
        robot = ["--robot", "realistic", "--robot-seed", str(s)]
        yield "apst, filter off", "circle", s, robot + ["--config", off]


def run(kmpc, job):
    name, ref, seed, args = job
    p = subprocess.run([kmpc, "run", "--reference", ref, "--json"] + args,
                       capture_output=True, text=True)
    if p.returncode != 0:
        return dict(ctrl=name, ref=ref, seed=seed, error=p.stderr[-400:])
    m = json.loads(p.stdout)["metrics"]
    return dict(ctrl=name, ref=ref, seed=seed, rmse_mm=m["rmse_position_settled"] * 1e3,
                solves=m["solves"], fallbacks=m["fallbacks"])


def table(rows):
    cells = collections.defaultdict(dict)
    for r in rows:
        if "error" not in r:
            cells[(r["ctrl"], r["ref"])][r["seed"]] = r
    names = list(dict.fromkeys(r["ctrl"] for r in rows))
    print("| controller | " + " | ".join(REFS) + " | solves (circle) |")
    print("|---|" + "---:|" * (len(REFS) + 1))
    for name in names:
        line = []
        for ref in REFS:
            s = cells.get((name, ref))
            if not s:
                line.append("–")
                continue
            mean = sum(x["rmse_mm"] for x in s.values()) / len(s)
            each = ", ".join("%.1f" % s[k]["rmse_mm"] for k in sorted(s))
            line.append("%.1f (%s)" % (mean, each))
        c = cells.get((name, "circle"), {})
        solves = "%.0f" % (sum(x["solves"] for x in c.values()) / len(c)) if c else "–"
        print("| %s | %s | %s |" % (name, " | ".join(line), solves))
    for r in rows:
        if "error" in r or r["fallbacks"]:
            print("note:", r)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kmpc", default="target/release/kmpc")
    ap.add_argument("--out", default="results/pose-filter")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rows = []
    with open(os.path.join(a.out, "runs.jsonl"), "w") as f, cf.ThreadPoolExecutor(a.jobs) as ex:
        for res in ex.map(lambda j: run(a.kmpc, j), list(jobs(a.out))):
            f.write(json.dumps(res) + "\n")
            f.flush()
            print(res, flush=True)
            rows.append(res)
    table(rows)


if __name__ == "__main__":
    main()
