#!/usr/bin/env python3
"""Writes results/REPORT.md from what scripts/run-all.sh produced, each of our numbers beside the
paper's (docs/design.md#paper-figures). Standard library only.

    report.py RESULTS_DIR [--quick]

Reads RESULTS_DIR/table3/table3.json (`kmpc model eval --json`), RESULTS_DIR/experiment/
(`kmpc experiment paper`: report.md, results.json, figures) and RESULTS_DIR/bus/ (run.json from
`kmpc run --json`, replay.json from `kmpc replay --json --verify`, the daemon's summary).

REPORT.md opens with the experiment's first table (every controller on every reference, the
product's default first) and the same on the realistic robot, then the closed loop with our model (Tables 4-5, the paper's claims),
the physics NMPC baselines, the paper's model, Table 3, the bus run, and the study's setup,
figures and every run.
"""
import json
import pathlib
import re
import sys

PAPER_TABLE3 = {"linearized": 1.65, "edmd": 0.44, "deep-koopman": 0.12}
TABLE3_LABELS = {
    "linearized": "local linearization",
    "linearized-map": "local linearization + input map",
    "edmd": "EDMD, input-linear (the paper's Koopman model)",
    "edmd-map": "EDMD + input map",
    "bilinear-edmd": "bilinear EDMD",
    "bilinear-edmd-map": "bilinear EDMD + input map w = [v, v tan δ / ℓ]",
    "bilinear-edmd-rear-map": "bilinear EDMD + rear-axle map w = [v cos β, v cos β tan δ / ℓ] (our control model's kind)",
    "linearized-v1": "local linearization at u0 = (1 m/s, 0)",
    "edmd-all-regressors": "EDMD regressing on all of z (eq. 7 literally)",
    "deep-koopman": "deep Koopman (trained with --train)",
}


def load(path):
    with open(path) as f:
        return json.load(f)


def table3(results, out):
    path = results / "table3" / "table3.json"
    if not path.exists():
        out.append("Table 3 was not run.\n")
        return
    rows = load(path)
    by_model = {}
    for r in rows:
        name = pathlib.Path(r["model"]).stem
        by_model.setdefault(name, {})[r["set"]] = r
    out.append(
        "Open-loop prediction from each test trajectory's first state under the recorded inputs "
        f"({rows[0]['horizon']} steps at the data's dt; heading RMSE is Table 3's metric, eq. 49). "
        "\"far\" starts at random poses up to 50 m from the origin.\n"
    )
    out.append("| model | θ RMSE test (rad) | θ RMSE far (rad) | X, Y RMSE test (m) | θ @25 steps | paper θ RMSE |")
    out.append("|---|---:|---:|---:|---:|---:|")
    for name, sets in by_model.items():
        t = sets.get("test")
        f = sets.get("far-test") or sets.get("far")
        paper = PAPER_TABLE3.get(name)
        out.append(
            "| {} | {} | {} | {} | {} | {} |".format(
                TABLE3_LABELS.get(name, name),
                f"{t['heading_rmse']:.4f}" if t else "–",
                f"{f['heading_rmse']:.4f}" if f else "–",
                f"{t['x_rmse']:.3f}, {t['y_rmse']:.3f}" if t else "–",
                f"{t['heading_rmse_short']:.4f}" if t else "–",
                f"{paper}" if paper is not None else "–",
            )
        )
    out.append("")


def experiment_sections(results):
    """The sections (`## ` headings) of the experiment's report.md as (heading, body) pairs, its
    figure links pointed at their directory; None when the experiment was not run."""
    md = results / "experiment" / "report.md"
    if not md.exists():
        return None
    text = re.sub(r"\]\((?!https?:)([^)]+\.png)\)", r"](experiment/\1)", md.read_text())
    sections = []
    for chunk in re.split(r"^## ", text, flags=re.M)[1:]:
        heading, _, body = chunk.partition("\n")
        sections.append((heading.strip(), body.strip()))
    return sections


def take(sections, prefix):
    """Removes and returns the first section whose heading starts with `prefix`."""
    for i, (heading, body) in enumerate(sections):
        if heading.startswith(prefix):
            del sections[i]
            return heading, body
    return None


def model_roles(results):
    """The names of our model and the paper's, from results.json."""
    path = results / "experiment" / "results.json"
    ours, paper = None, None
    if path.exists():
        for m in load(path).get("models", []):
            if m.get("role") == "ours":
                ours = m["name"]
            elif m.get("role") == "paper":
                paper = m["name"]
    return ours, paper

def bus(results, out):
    d = results / "bus"
    if not (d / "replay.json").exists():
        out.append("The bus run was not made.\n")
        return
    replay = load(d / "replay.json")
    run = load(d / "run.json") if (d / "run.json").exists() else None
    spec = (d / "case.txt").read_text().strip() if (d / "case.txt").exists() else ""
    out.append(
        f"{spec} run as two processes, `kmpcd` and `kmpc plant` in lock-step mode, over the "
        "iceoryx2 bus, logged to MCAP (`bus/run.mcap`), beside the same closed loop in one process "
        "(`kmpc run`). The tracking numbers must agree exactly; solve times are wall-clock.\n"
    )
    keys = [
        ("max_abs_xe_settled", "max \\|x_e\\| after 5 s (m)"),
        ("max_abs_ye_settled", "max \\|y_e\\| after 5 s (m)"),
        ("rmse_position_settled", "position RMSE after 5 s (m)"),
        ("max_abs_xe", "max \\|x_e\\| (m)"),
        ("max_abs_ye", "max \\|y_e\\| (m)"),
        ("solves", "solves"),
        ("mean_horizon", "mean horizon"),
        ("total_solve_time", "total solve time (s)"),
    ]
    out.append("| metric | over the bus | `kmpc run` |")
    out.append("|---|---:|---:|")
    for k, label in keys:
        a = replay["metrics"].get(k)
        b = run["metrics"].get(k) if run else None
        fmt = (lambda v: f"{v:.4f}" if isinstance(v, float) else str(v))
        out.append(f"| {label} | {fmt(a) if a is not None else '–'} | {fmt(b) if b is not None else '–'} |")
    v = replay.get("verification") or {}
    out.append("")
    out.append(
        f"`kmpc replay --verify`: {'PASSED' if v.get('passed') else 'FAILED'} "
        f"({v.get('commands_checked', 0)} commands re-computed bit for bit, {v.get('mismatches', '?')} mismatches); "
        f"log: {sum(replay.get('messages', {}).values())} messages, {replay.get('dropped', 0)} dropped, "
        f"faults: {replay.get('faults') or 'none'}.\n"
    )
    if (d / "run.png").exists():
        out.append("![the bus run](bus/run.png)\n")


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    results = pathlib.Path(sys.argv[1])
    quick = "--quick" in sys.argv
    out = ["# koopman-mpc: tracking on our plant, and the paper's results", ""]
    if quick:
        out.append("**Quick run** (`--quick`): small data set and short runs; the numbers exercise every stage but are not the ones in docs/results.md.\n")
    intro = (
        "Made by `scripts/run-all.sh`. The product's default controller is APST-MPC at ε = 0.6 "
        "(`kmpc run --controller apst`: self-triggered, the offset-free observer in the body frame, "
        "the cost in the robot's units, model-consistent targets, LQR feedback between triggers), "
        "with the built-in bilinear EDMD model; the first table compares it with every other "
        "controller of the study and with a physics NMPC on the bicycle itself. After it come the "
        "paper's tables: Tang et al., deep Koopman + ESO + APST-MPC (Tables 3–5), first with our "
        "model, then with the paper's input-linear one. Our plant is the kinematic bicycle with "
        "slip and understeer of docs/design.md#plant; where the paper's claims do not hold on it, "
        "the numbers below say so. docs/results.md explains each table.\n"
    )
    sections = experiment_sections(results)
    ours, paper = model_roles(results)

    def emit(section, heading=None):
        if section is None:
            return
        h, body = section
        out.append(f"## {heading or h}\n")
        out.append(body + "\n")

    if sections is None:
        out.append("## Closed loop (`kmpc experiment paper`)\n")
        out.append("The closed-loop experiments were not run.\n")
        out.append(intro)
    else:
        emit(take(sections, "Every controller"))
        emit(take(sections, "On a realistic robot"))
        out.append("## About this report\n")
        out.append(intro)
        ours_section = take(sections, f"Model `{ours}`") if ours else None
        emit(ours_section, f"Closed loop with our model `{ours}`: Tables 4–5 and the paper's claims")
        emit(take(sections, "The physics NMPC"))
        paper_section = take(sections, f"Model `{paper}`") if paper else None
        emit(paper_section, f"The paper's model `{paper}` in the same closed loops")
        emit(take(sections, "Cases that separate"))
    out.append("## Table 3: model accuracy\n")
    table3(results, out)
    out.append("## The last run over the bus (`kmpcd` + `kmpc plant`)\n")
    bus(results, out)
    if sections is not None:
        emit(take(sections, "Setup"), "Setup of the closed-loop study (`kmpc experiment paper`)")
        # whatever is left (figures, every run, sections added later) in its own order
        for section in list(sections):
            emit(section)
    (results / "REPORT.md").write_text("\n".join(out))
    print(f"wrote {results / 'REPORT.md'}")


if __name__ == "__main__":
    main()
