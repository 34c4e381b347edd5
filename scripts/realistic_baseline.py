"""Where the controllers stand on a realistic robot: `kmpc run` (20 s from the origin) for
every controller on every reference, on the ideal plant, under the `realistic` preset and with
each of its imperfections alone; the settled position RMSE of the TRUE pose (t >= 5 s), the
mean over the noise seeds where there is noise. Prints a Markdown table (docs/results.md, "On a
realistic robot: where we stand") and writes every run's metrics as JSON.

    python3 scripts/realistic_baseline.py --kmpc target/release/kmpc --out results/realistic
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REFERENCES = ["circle", "double-lane-change", "square", "figure-eight"]

# name -> (kmpc run arguments, TOML of the controller overlay)
CONTROLLERS = {
    "apst (default)": ([], ""),
    "mpc": (["--controller", "mpc"], ""),
    "apst, observer off": ([], '[observer]\nmode = "off"\n'),
    "mpc, observer off": (["--controller", "mpc"], '[observer]\nmode = "off"\n'),
    "nmpc nominal": (["--controller", "nmpc", "--nmpc-params", "nominal"], ""),
    "nmpc plant": (["--controller", "nmpc", "--nmpc-params", "plant"], ""),
}

# name -> ([plant] TOML, noisy: averaged over the seeds)
ROBOTS = {
    "ideal": ("", False),
    "wrapped heading": ('[plant.measurement]\nheading = "wrapped"\n', False),
    "delay + lag": (
        "[plant]\ndelay = 1\n[plant.actuators]\ntime_constant = [0.2, 0.1]\nrate_limit = [2.0, 2.0]\n",
        False,
    ),
    "noise": ("[plant.measurement]\nposition_std = 0.01\nheading_std = 0.01\n", True),
    "realistic": ('[plant]\nrobot = "realistic"\n', True),
}


def run_one(kmpc: str, out: Path, controller: str, reference: str, robot: str, seed: int) -> dict:
    args, overlay = CONTROLLERS[controller]
    plant, _ = ROBOTS[robot]
    tag = f"{controller}-{reference}-{robot}-{seed}".replace(" ", "_").replace(",", "").replace("+", "")
    config = out / f"{tag}.toml"
    config.write_text(plant + overlay)
    cmd = [kmpc, "run", "--reference", reference, "--json", "--config", str(config), "--robot-seed", str(seed), *args]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return {"controller": controller, "reference": reference, "robot": robot, "seed": seed, "error": p.stderr.strip()}
    m = json.loads(p.stdout)["metrics"]
    return {"controller": controller, "reference": reference, "robot": robot, "seed": seed, "metrics": m}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kmpc", default="target/release/kmpc")
    ap.add_argument("--out", default="results/realistic")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for c in CONTROLLERS:
        for r in REFERENCES:
            for robot, (_, noisy) in ROBOTS.items():
                for s in range(a.seeds if noisy else 1):
                    jobs.append((c, r, robot, s))
    with ThreadPoolExecutor(a.jobs) as pool:
        results = list(pool.map(lambda j: run_one(a.kmpc, out, *j), jobs))
    (out / "runs.json").write_text(json.dumps(results, indent=1))
    errors = [r for r in results if "error" in r]
    for e in errors:
        print("FAILED:", e, file=sys.stderr)

    def mean(c: str, r: str, robot: str, key: str) -> float:
        v = [x["metrics"][key] for x in results if "metrics" in x and (x["controller"], x["reference"], x["robot"]) == (c, r, robot)]
        return sum(v) / len(v) if v else float("nan")

    print(f"settled position RMSE of the true pose (t >= 5 s), mm; noisy rows: mean over {a.seeds} seeds\n")
    for robot in ROBOTS:
        print(f"**{robot}**\n")
        print("| controller | " + " | ".join(REFERENCES) + " | solves (circle) |")
        print("|---|" + "---:|" * (len(REFERENCES) + 1))
        for c in CONTROLLERS:
            cells = [f"{1e3 * mean(c, r, robot, 'rmse_position_settled'):.2f}" for r in REFERENCES]
            solves = mean(c, "circle", robot, "solves")
            print(f"| {c} | " + " | ".join(cells) + f" | {solves:.0f} |")
        print()
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
