"""`./dmr bench faults`: every fault type, on several seeds, against the same run without it.

The mocap and robot faults on the library loop (in parallel on a local Dask cluster); the link
and process faults on the graph (`./dmr launch sim --fast`, one seed each unless
--graph-seeds). Per fault: time to 0 V, the largest command step against the clean run's
largest, e_rms during and 5 s after against the clean run's, recovered, messages lost
(dmr_bringup.fault_metrics). Writes faults.md, faults.json and faults.png (error and voltage
around each fault) to --out, and prints the table.

    ./dmr bench faults [--seeds 3] [--graph-seeds 1] [--no-graph] [--out bench_out/faults]
"""

import argparse
import json
import math
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from dmr_common.topics import DIAGNOSTICS

from dmr_bringup.analysis import load, series
from dmr_bringup.cluster import as_completed_results, dask_client
from dmr_bringup.fault_metrics import fault_metrics, library_case
from dmr_bringup.outputs import json_ready, make_out_folder
from dmr_bringup.scenario import load_scenario

AT = 20.0
LIBRARY = {
    "outlier (0.3 m, flipped)": {"type": "outlier", "at": AT, "offset": 0.3, "flip_heading": True},
    "occlusion leader 0.3 s": {"type": "occlusion", "at": AT, "duration": 0.3},
    "occlusion leader 1 s": {"type": "occlusion", "at": AT, "duration": 1.0},
    "occlusion follower 1 s": {"type": "occlusion", "at": AT, "duration": 1.0, "body": "follower"},
    "freeze leader 1 s": {"type": "freeze", "at": AT, "duration": 1.0},
    "latency 0.1 s +- 0.03": {"type": "latency", "at": AT, "duration": 5.0, "delay": 0.1, "jitter": 0.03},
    "rate_drop 1 in 3": {"type": "rate_drop", "at": AT, "duration": 5.0, "keep_every": 3},
    "wheel_slip right 50 %": {"type": "wheel_slip", "at": AT, "duration": 3.0, "slip": 0.5},
    "stall right 1 s": {"type": "stall", "at": AT, "duration": 1.0},
    "battery_sag to 60 %": {"type": "battery_sag", "at": AT, "duration": 10.0, "to": 0.6},
    "push 0.2 m/s, 0.5 rad/s": {"type": "push", "at": AT, "dv": 0.2, "dw": 0.5},
}
GRAPH = {
    "packet_loss 30 %": ({"type": "packet_loss", "at": AT, "duration": 10.0, "probability": 0.3}, ()),
    "packet_loss bursts of 5": ({"type": "packet_loss", "at": AT, "duration": 10.0, "probability": 0.06, "burst": 5}, ()),
    "corruption 30 %": ({"type": "corruption", "at": AT, "duration": 10.0, "probability": 0.3}, ()),
    "link_latency 0.1 s": ({"type": "link_latency", "at": AT, "duration": 5.0, "delay": 0.1}, ()),
    "unplug 1 s": ({"type": "unplug", "at": AT, "duration": 1.0}, ()),
    "kill estimator (respawned)": ({"type": "kill", "at": AT, "node": "estimator"}, ("--respawn", "estimator")),
    "kill controller (respawned)": ({"type": "kill", "at": AT, "node": "controller"}, ("--respawn", "controller")),
    "kill xbee_bridge (respawned)": ({"type": "kill", "at": AT, "node": "xbee_bridge"}, ("--respawn", "xbee_bridge")),
}


def base_scenario(duration):
    return {**load_scenario("trial1_sinusoid").to_dict(), "duration": duration, "faults": []}


def graph_run(tmp, data, extra, domain):
    path = Path(tmp) / f"s{domain}.yaml"
    path.write_text(yaml.safe_dump(data))
    out = Path(tmp) / f"run{domain}"
    cmd = [
        sys.executable,
        "-m",
        "dmr_bringup.cli",
        "launch",
        "sim",
        str(path),
        "--fast",
        "--record",
        str(out),
        "--domain-id",
        str(domain),
        *extra,
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if result.returncode != 0:
        raise SystemExit(f"launch failed:\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}")
    bag = sorted(out.glob("*.mcap"))[0]
    msgs = load(bag)
    lost = 0
    for _, array in msgs.get(DIAGNOSTICS.name, []):
        for s in array.status:
            if s.name.startswith("dmr_sim"):
                values = {kv.key: kv.value for kv in s.values}
                lost = int(values.get("frames_lost", 0)) + int(values.get("frames_corrupted", 0))
    wall = float(re.search(r"done after ([0-9.]+) s wall", result.stdout).group(1))
    return series(bag, msgs), lost, wall


def _fmt(v, digits=3):
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def table(rows):
    head = (
        "| fault | where | seeds | time to 0 V (s) | max step (V) | ordinary step (V) "
        "| e_rms during (cm) | clean | e_rms 5 s after (cm) | clean | recovered | lost |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['where']} | {r['seeds']} | {_fmt(r['time_to_0v'], 1)} | {_fmt(r['max_step'], 2)} "
            f"| {_fmt(r['ordinary_step'], 2)} "
            f"| {_fmt(100 * r['e_rms_during'], 2)} | {_fmt(100 * r['e_rms_during_clean'], 2)} | {_fmt(100 * r['e_rms_after'], 2)} "
            f"| {_fmt(100 * r['e_rms_after_clean'], 2)} | {r['recovered_seeds']}/{r['seeds']}{jack(r)} | {r['lost']} |"
        )
    return "\n".join(lines)


def jack(row):
    return f" ({row['jackknifed_seeds']} jack-knifed)" if row.get("jackknifed_seeds") else ""


def aggregate(label, where, results):
    """Worst case over seeds where worse is larger; recovered counted."""
    keys = ("time_to_0v", "max_step", "ordinary_step", "e_rms_during", "e_rms_during_clean", "e_rms_after", "e_rms_after_clean")
    row = {"label": label, "where": where, "seeds": len(results)}
    for k in keys:
        values = [r[k] for r in results if not math.isnan(r[k])]
        row[k] = float(np.max(values)) if values else math.nan
    row["recovered_seeds"] = sum(r["recovered"] for r in results)
    row["jackknifed_seeds"] = sum(bool(r.get("jackknifed")) for r in results)
    row["lost"] = int(np.mean([r["lost"] for r in results]))
    return row


def figure(traces, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(traces)
    fig, axes = plt.subplots(n, 2, figsize=(11, 1.9 * n), squeeze=False)
    for i, (label, (trace, clean)) in enumerate(traces.items()):
        for tr, style, name in ((clean, "--", "clean"), (trace, "-", "fault")):
            t = np.array(tr["t"])
            e = np.hypot(np.array(tr["x"]) - tr["x_d"], np.array(tr["y"]) - tr["y_d"])
            axes[i, 0].plot(t, 100 * e, style, label=name)
            axes[i, 1].plot(t, tr["u_r"], style, label=f"u_R {name}")
        for ax in axes[i]:
            ax.axvline(AT, color="grey", lw=0.8)
        axes[i, 0].set_ylabel(label, fontsize=7)
    axes[0, 0].set_title("position error (cm)")
    axes[0, 1].set_title("right wheel voltage (V)")
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="dmr bench faults", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3, help="library-loop seeds per fault")
    parser.add_argument("--graph-seeds", type=int, default=1, help="graph runs per link or process fault")
    parser.add_argument("--duration", type=float, default=40.0, help="seconds per run (the fault is at 20 s)")
    parser.add_argument("--no-graph", action="store_true", help="library-loop faults only")
    parser.add_argument("--out", default="bench_out/faults")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if not make_out_folder(out, "dmr bench faults"):
        return 2
    data = base_scenario(args.duration)
    rows, traces = [], {}
    started = time.monotonic()
    jobs = [(data, fault, seed) for fault in LIBRARY.values() for seed in range(1, args.seeds + 1)]
    labels = [label for label in LIBRARY for _ in range(args.seeds)]
    results = {}
    with dask_client() as client:
        for i, result in as_completed_results(client, library_case, jobs):
            results.setdefault(labels[i], []).append(result)
    for label in LIBRARY:
        rows.append(aggregate(label, "library", results[label]))
        first = min((r for r in results[label] if r["trace"]["t"]), key=lambda r: r["seed"], default=results[label][0])
        traces[label] = (first["trace"], first["trace_clean"])
    print(f"library loop: {len(jobs)} faulty runs and their clean twins in {time.monotonic() - started:.0f} s", flush=True)
    if not args.no_graph:
        with tempfile.TemporaryDirectory() as tmp:
            domain = 150
            clean = {}
            for seed in range(1, args.graph_seeds + 1):
                clean[seed] = graph_run(tmp, {**data, "seed": seed}, (), domain)[0]
                domain += 1
            for label, (fault, extra) in GRAPH.items():
                found = []
                for seed in range(1, args.graph_seeds + 1):
                    s, lost, wall = graph_run(tmp, {**data, "seed": seed, "faults": [fault]}, extra, domain)
                    domain += 1
                    m = fault_metrics(s, clean[seed], fault, 1.0 / data["rate_hz"], data["transient"])
                    found.append({**m, "lost": lost, "seed": seed})
                    if seed == 1:
                        keys = ("t", "x", "x_d", "y", "y_d", "u_r", "u_l")
                        near = lambda q: (q["t"] >= AT - 2) & (q["t"] < AT + 8)  # noqa: E731
                        traces[label] = ({k: s[k][near(s)].tolist() for k in keys}, {k: clean[1][k][near(clean[1])].tolist() for k in keys})
                    print(f"graph: {label}, seed {seed}: {wall:.1f} s wall", flush=True)
                rows.append(aggregate(label, "graph --fast", found))
    md = table(rows)
    (out / "faults.md").write_text(
        f"# ./dmr bench faults\n\ntrial1_sinusoid, {args.duration:g} s, faults at {AT:g} s; worst seed per column.\n\n{md}\n"
    )
    (out / "faults.json").write_text(json.dumps(json_ready(rows), indent=1, allow_nan=False))
    figure(traces, out / "faults.png")
    print(md)
    print(f"written: {out / 'faults.md'}, {out / 'faults.json'}, {out / 'faults.png'} ({time.monotonic() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
