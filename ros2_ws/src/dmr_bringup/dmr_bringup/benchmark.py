"""`./dmr bench paper`: the study of Tables III and IV on the library-level closed loop.

The three cases (measurement noise, unmodeled dynamics, parametric uncertainty) x the three
shipped trials x the five controllers (robust, smc, pid, pd, lyapunov), several seeds each, with
the particle filter in the loop, in parallel on a Dask cluster (local by default, `--scheduler`). Written as Markdown and JSON, with
the paper's published numbers beside ours.

Improvement (footnote 1 of the paper): per trial the average steady-state error is
(e_x_ss + e_y_ss + e_th_ss) / 3 (in %, "> 100" counted as 100); the improvement of A over B is
the mean over the three trials of avg_ss(B) - avg_ss(A), in percentage points. On the paper's own
Table III this gives 5.3, 22.3 and 28.8 for the printed 5.1, 22.2 and 28.7 (the first differs:
a misprinted entry, presumably), and on Table IV 26.2, 25.1 and 31.7 over PID for the printed
26.1, 25.1 and 31.6.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from dmr_dynamics.model import CASES

from .closed_loop import simulate
from .cluster import as_completed_results, dask_client
from .outputs import json_ready, make_out_folder
from .progress import Progress
from .scenario import CASE_POSE_NOISE, PAPER_TRIALS, PAPER_VELOCITY_NOISE, MocapNoise, load_scenario

PAPER_CASES = tuple(c for c in CASES if c != "nominal")  # Section V's three
COMPARED_CONTROLLERS = ("robust", "smc", "pid", "pd", "lyapunov")  # Table IV's

# Table III: case -> controller -> per trial (e_rms x cm, y cm, th rad), (e_ss x, y, th %); 100 stands for "> 100"
PAPER_TABLE_III = {
    "measurement_noise": {
        "smc": [((5.5, 10.1, 0.15), (0.05, 27.7, 12.1)), ((6.0, 8.2, 0.08), (1.5, 5.9, 34.8)), ((19.7, 19.5, 0.28), (6.6, 7.8, 29.2))],
        "robust": [((6, 6.8, 0.07), (4.7, 12, 9.4)), ((5.1, 6, 0.06), (0.02, 5.5, 18.5)), ((17.3, 11.7, 0.26), (5.1, 2.5, 20.5))],
    },
    "unmodeled_dynamics": {
        "smc": [((24.1, 17, 0.16), (10.3, 11.3, 31.2)), ((35.0, 27, 0.32), (4.4, 13.1, 75.2)), ((17.5, 35.4, 0.44), (9.5, 28.4, 100))],
        "robust": [((19.7, 6.8, 0.09), (4.4, 4.9, 24.1)), ((5.6, 4.8, 0.08), (0.1, 7.6, 18.9)), ((6.3, 14.7, 0.24), (1.08, 3.5, 18.4))],
    },
    "parametric_uncertainty": {
        "smc": [((21, 15.9, 0.19), (3.9, 2.1, 100)), ((21.5, 34.8, 0.4), (2.8, 24.9, 77.9)), ((21.0, 17.3, 0.33), (5.3, 10.9, 100))],
        "robust": [((17.2, 9.5, 0.15), (3.7, 5.0, 17.8)), ((8, 4.1, 0.07), (0.01, 1.7, 21.8)), ((12.8, 13.2, 0.28), (1.1, 2.2, 15.4))],
    },
}
PAPER_IMPROVEMENT_III = {"measurement_noise": 5.1, "unmodeled_dynamics": 22.2, "parametric_uncertainty": 28.7}
# Table IV: trial 1 parametric uncertainty, trials 2-3 unmodeled dynamics: e_rms, e_ss, (sigma_uR, sigma_uL)
TABLE_IV_CASES = ("parametric_uncertainty", "unmodeled_dynamics", "unmodeled_dynamics")
PAPER_TABLE_IV = {
    "robust": [
        ((17.2, 9.5, 0.15), (3.7, 5.0, 17.8), (2.9, 2.5)),
        ((5.6, 4.8, 0.08), (0.1, 7.6, 18.9), (3.2, 3.1)),
        ((6.3, 14.7, 0.24), (1.08, 3.5, 18.4), (3.5, 3.2)),
    ],
    "lyapunov": [
        ((16.2, 28.3, 0.24), (4.0, 12.7, 100), (2.2, 1.7)),
        ((12.6, 13.2, 0.09), (0.8, 16.8, 80.6), (2.9, 2.8)),
        ((22.9, 23.1, 0.36), (10.3, 5.7, 100), (2.4, 1.9)),
    ],
    "pd": [
        ((46.4, 28.8, 0.3), (12.3, 24.7, 100), (0.8, 0.9)),
        ((37.5, 29.2, 0.34), (5.2, 17.7, 87.5), (2.5, 1.7)),
        ((28.1, 19.5, 0.31), (16.6, 7.5, 100), (2.6, 2.4)),
    ],
    "pid": [
        ((9.5, 12.7, 0.16), (4.0, 1.0, 100), (1.7, 1.9)),
        ((14.4, 10.6, 0.12), (4.6, 16.5, 80.9), (2.1, 2.0)),
        ((29.1, 20.8, 0.37), (13.4, 4.7, 100), (3.1, 2.9)),
    ],
}
PAPER_IMPROVEMENT_IV_PID = (26.1, 25.1, 31.6)


def average_ss(e_ss) -> float:
    """Footnote 1: (e_x_ss + e_y_ss + e_th_ss) / 3, with '> 100' counted as 100."""
    return sum(min(float(v), 100.0) for v in e_ss) / 3.0


def improvement(ours_ss, theirs_ss) -> float:
    """Mean over trials of avg_ss(theirs) - avg_ss(ours), percentage points (footnote 1)."""
    return float(np.mean([average_ss(b) - average_ss(a) for a, b in zip(ours_ss, theirs_ss)]))


def _job(args):
    trial, case, controller, seed, duration = args
    pos, head = CASE_POSE_NOISE[case]
    scenario = load_scenario(trial).with_(
        case=case,
        controller=controller,
        seed=seed,
        noise=MocapNoise(pos, head, *PAPER_VELOCITY_NOISE),
        **({"duration": duration} if duration else {}),
    )
    try:
        m = simulate(scenario).metrics
    except ValueError as exc:  # a controller that folds the robots up scores its failure
        return args, {"failed": str(exc)}
    return args, {"e_rms": m["e_rms"], "e_ss": m["e_ss"], "voltage_std": m["voltage_std"]}


def run(seeds=3, duration=None, workers=None, progress=True, scheduler=None):
    """Every cell of Tables III and IV on `seeds` seeds, on a Dask cluster (cluster.dask_client)."""
    jobs = [(t, c, k, s, duration) for c in PAPER_CASES for t in PAPER_TRIALS for k in COMPARED_CONTROLLERS for s in range(1, seeds + 1)]
    results = {}
    start = time.perf_counter()
    bar = Progress(len(jobs)) if progress else None
    with dask_client(scheduler, workers) as client:
        for i, (_, (key, value)) in enumerate(as_completed_results(client, _job, jobs), 1):
            results[key] = value
            if bar:
                bar.update(i)
    if bar:
        bar.close()
    return results, time.perf_counter() - start


def summarise(results):
    """case -> trial -> controller -> mean and std over seeds of e_rms (cm, cm, rad), e_ss (%), sigma_u (V)."""
    out = {}
    for (trial, case, controller, _seed, _), value in results.items():
        out.setdefault(case, {}).setdefault(trial, {}).setdefault(controller, []).append(value)
    table = {}
    for case, trials in out.items():
        for trial, controllers in trials.items():
            for controller, runs in controllers.items():
                ok = [r for r in runs if "failed" not in r]
                entry = {"runs": len(runs), "failed": len(runs) - len(ok)}
                if ok:
                    erms = np.array([[r["e_rms"]["x"] * 100, r["e_rms"]["y"] * 100, r["e_rms"]["theta"]] for r in ok])
                    ess = np.array([[r["e_ss"]["x"], r["e_ss"]["y"], r["e_ss"]["theta"]] for r in ok])
                    sig = np.array([[r["voltage_std"]["right"], r["voltage_std"]["left"]] for r in ok])
                    entry.update(
                        e_rms=erms.mean(0).tolist(),
                        e_rms_std=erms.std(0).tolist(),
                        e_ss=ess.mean(0).tolist(),
                        e_ss_std=ess.std(0).tolist(),
                        sigma_u=sig.mean(0).tolist(),
                    )
                table.setdefault(case, {}).setdefault(trial, {})[controller] = entry
    return table


def _fmt(v, digits=(2, 2, 3)):
    return "(" + ", ".join(f"{x:.{d}f}" for x, d in zip(v, digits)) + ")"


def markdown(table, elapsed, seeds) -> str:
    lines = [
        f"# Tables III and IV, reproduced in simulation ({seeds} seeds, {elapsed:.0f} s on {os.cpu_count()} cores)",
        "",
        "Library-level closed loop, particle filter in the loop, 10 Hz, +-5 V. Ours: mean over seeds (std in the JSON).",
        "e_rms in (cm, cm, rad); e_ss in % (dmr_bringup.closed_loop defines the denominators); paper's numbers in brackets.",
        "",
        "## Table III: SMC against SMC + Delta tau",
        "",
        "| case | law | trial 1 e_rms | trial 2 e_rms | trial 3 e_rms | trial 1 e_ss | trial 2 e_ss | trial 3 e_ss |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for case in PAPER_CASES:
        for controller, label in (("smc", "tau_SMC"), ("robust", "tau_SMC + Delta tau")):
            cells_rms, cells_ss = [], []
            for i, trial in enumerate(PAPER_TRIALS):
                e = table[case][trial][controller]
                paper_rms, paper_ss = PAPER_TABLE_III[case][controller][i]
                cells_rms.append(f"{_fmt(e['e_rms']) if 'e_rms' in e else 'failed'} [{paper_rms}]")
                cells_ss.append(f"{_fmt(e['e_ss'], (1, 1, 1)) if 'e_ss' in e else 'failed'} [{paper_ss}]")
            lines.append(f"| {case} | {label} | " + " | ".join(cells_rms + cells_ss) + " |")
    lines += ["", "Steady-state improvement of SMC + Delta tau over SMC (footnote 1, percentage points):", ""]
    for case in PAPER_CASES:
        ours = [table[case][t]["robust"].get("e_ss", (100, 100, 100)) for t in PAPER_TRIALS]
        theirs = [table[case][t]["smc"].get("e_ss", (100, 100, 100)) for t in PAPER_TRIALS]
        lines.append(f"- {case}: ours {improvement(ours, theirs):.1f}, paper {PAPER_IMPROVEMENT_III[case]}")
    lines += [
        "",
        "## Table IV: all controllers (trial 1 parametric uncertainty, trials 2-3 unmodeled dynamics)",
        "",
        "| controller | trial 1 e_rms | trial 2 e_rms | trial 3 e_rms | trial 1 e_ss | trial 2 e_ss | trial 3 e_ss |"
        " sigma_u trial 1 | sigma_u trial 2 | sigma_u trial 3 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for controller in COMPARED_CONTROLLERS:
        cells = []
        paper = PAPER_TABLE_IV.get(controller)
        entries = [table[c][t][controller] for c, t in zip(TABLE_IV_CASES, PAPER_TRIALS)]
        for key, digits, k in (("e_rms", (2, 2, 3), 0), ("e_ss", (1, 1, 1), 1), ("sigma_u", (2, 2), 2)):
            for i, e in enumerate(entries):
                ref = f" [{paper[i][k]}]" if paper else ""
                cells.append(f"{_fmt(e[key], digits) if key in e else 'failed'}{ref}")
        lines.append(f"| {controller} | " + " | ".join(cells) + " |")
    ours = [table[c][t]["robust"].get("e_ss", (100,) * 3) for c, t in zip(TABLE_IV_CASES, PAPER_TRIALS)]
    lines += ["", "Steady-state improvement of ours over each (footnote 1, per trial, percentage points):", ""]
    for other in ("smc", "pid", "pd", "lyapunov"):
        per = [
            average_ss(table[c][t][other].get("e_ss", (100,) * 3)) - average_ss(o)
            for (c, t), o in zip(zip(TABLE_IV_CASES, PAPER_TRIALS), ours)
        ]
        paper = f"; paper over PID {PAPER_IMPROVEMENT_IV_PID}" if other == "pid" else ""
        lines.append(f"- over {other}: " + ", ".join(f"{v:.1f}" for v in per) + paper)
    return "\n".join(lines) + "\n"


def graph_comparison(trial="trial1_sinusoid", case="measurement_noise", controller="robust", seed=1, duration=None, domain_id=None):
    """One matrix cell through the full ROS graph (--fast) against the library run of it, on
    `domain_id` (default: one of 60-89 by our pid, away from a graph launched with the default)."""
    import subprocess
    import tempfile

    import yaml

    from .analysis import bag_metrics
    from .scenario import SCENARIO_DIR

    spec = yaml.safe_load((SCENARIO_DIR / f"{trial}.yaml").read_text())
    pos, head = CASE_POSE_NOISE[case]
    spec.update(
        case=case,
        controller=controller,
        seed=seed,
        noise={"position": pos, "heading": head, "velocity": PAPER_VELOCITY_NOISE[0], "yaw_rate": PAPER_VELOCITY_NOISE[1]},
    )
    if duration:
        spec["duration"] = duration
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{trial}_{case}.yaml"
        path.write_text(yaml.safe_dump(spec))
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "dmr_bringup.cli",
                "launch",
                "sim",
                "--fast",
                "--scenario",
                str(path),
                "--record",
                tmp,
                "--domain-id",
                str(60 + os.getpid() % 30 if domain_id is None else domain_id),
            ],
            capture_output=True,
            text=True,
            timeout=900,
        )
        if result.returncode != 0:
            raise RuntimeError(f"graph run failed: {result.stderr[-1000:]}")
        bag = sorted(Path(tmp).glob("*.mcap"))[0]
        graph = bag_metrics(bag, transient=float(spec.get("transient", 10.0)))
    library = simulate(_scenario_from(spec)).metrics
    return {"trial": trial, "case": case, "controller": controller, "graph": graph["e_rms"], "library": library["e_rms"]}


def _scenario_from(spec):
    from .scenario import parse_scenario

    return parse_scenario(spec)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr bench paper", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--duration", type=float, help="override the trials' durations (s)")
    parser.add_argument("--out", default="bench", help="folder for tables.md and tables.json")
    parser.add_argument("--workers", type=int, help="local cluster: worker processes (default: one per core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:8786); default: a local cluster")
    parser.add_argument(
        "--graph",
        nargs="*",
        metavar="TRIAL:CASE:CONTROLLER",
        help="also run these cells through the full ROS graph (--fast) and report the difference "
        "(default cell: trial1_sinusoid:measurement_noise:robust)",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    if not make_out_folder(out, "dmr bench paper"):
        return 2
    results, elapsed = run(args.seeds, args.duration, args.workers, scheduler=args.scheduler)
    table = summarise(results)
    text = markdown(table, elapsed, args.seeds)
    (out / "tables.md").write_text(text)
    document = {"elapsed_s": elapsed, "seeds": args.seeds, "table": table}
    (out / "tables.json").write_text(json.dumps(json_ready(document), indent=1, allow_nan=False))
    if args.graph is not None:
        cells = args.graph or ["trial1_sinusoid:measurement_noise:robust"]
        lines = ["", "## Graph against library (--fast, seed 1; e_rms cm, cm, rad)", ""]
        for cell in cells:
            trial, case, controller = cell.split(":")
            c = graph_comparison(trial, case, controller, duration=args.duration)
            g, lib = c["graph"], c["library"]
            lines.append(
                f"- {cell}: graph {_fmt([g['x'] * 100, g['y'] * 100, g['theta']])}, library "
                f"{_fmt([lib['x'] * 100, lib['y'] * 100, lib['theta']])}, difference "
                f"{_fmt([(g['x'] - lib['x']) * 100, (g['y'] - lib['y']) * 100, g['theta'] - lib['theta']])}"
            )
        text += "\n".join(lines) + "\n"
        (out / "tables.md").write_text(text)
    print(text)
    print(f"written: {out / 'tables.md'}, {out / 'tables.json'} ({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
