"""`./dmr report BAG [--out DIR]`: the paper's metrics and figures (Figs. 4-6) for a recorded run.

Writes metrics.json, report.md (linking the figures) and PNGs: (a) leader and follower paths
against the desired ones, (b) tracking errors, (c) estimated, measured and true velocities,
(d) estimation errors, (e) the estimate's standard deviations over time, and the wheel voltages.
Panels that need ground truth or an estimate are left out when the bag has none (hardware).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import bag_metrics, load, series  # noqa: E402
from .bag import check_bag
from .outputs import json_ready


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def figures(rec, out: Path) -> list[str]:
    t = rec["t"]
    names = []
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(rec["x_d"], rec["y_d"], "k--", label="leader desired")
    ax.plot(rec["x"], rec["y"], "r", label="leader")
    if np.isfinite(rec["x2"]).any():
        ax.plot(rec["x2_d"], rec["y2_d"], "b:", label="follower desired")
        ax.plot(rec["x2"], rec["y2"], "b", label="follower")
    ax.plot(rec["x_d"][:1], rec["y_d"][:1], "ks", label="start")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="(a) trajectories", aspect="equal")
    ax.legend(fontsize=8)
    names.append(_save(fig, out / "a_trajectories.png"))

    fig, axes = plt.subplots(3, 1, figsize=(7, 5), sharex=True)
    eth = (rec["th1"] - rec["th1_d"] + np.pi) % (2 * np.pi) - np.pi
    for ax, e, label in zip(axes, (rec["x"] - rec["x_d"], rec["y"] - rec["y_d"], eth), ("e_x [m]", "e_y [m]", "e_th [rad]")):
        ax.plot(t, e)
        ax.set_ylabel(label)
    axes[0].set_title("(b) tracking errors")
    axes[-1].set_xlabel("t [s]")
    names.append(_save(fig, out / "b_tracking_errors.png"))

    if np.isfinite(rec["v_est"]).any():
        fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for ax, k, unit in zip(axes, ("v", "w"), ("m/s", "rad/s")):
            ax.plot(t, rec[f"{k}_meas"], "b", lw=0.6, label="measured")
            ax.plot(t, rec[f"{k}_est"], "g", label="estimated")
            if np.isfinite(rec["v1"]).any():
                ax.plot(t, rec["v1" if k == "v" else "w1"], "r", label="true")
            ax.set_ylabel(f"{k}1 [{unit}]")
        axes[0].legend(fontsize=8)
        axes[0].set_title("(c) velocities")
        axes[-1].set_xlabel("t [s]")
        names.append(_save(fig, out / "c_velocities.png"))
        if np.isfinite(rec["v1"]).any():
            fig, axes = plt.subplots(2, 1, figsize=(7, 4), sharex=True)
            axes[0].plot(t, rec["v_est"] - rec["v1"])
            axes[1].plot(t, rec["w_est"] - rec["w1"])
            axes[0].set(ylabel="v error [m/s]", title="(d) estimation errors")
            axes[1].set(ylabel="w error [rad/s]", xlabel="t [s]")
            names.append(_save(fig, out / "d_estimation_errors.png"))
        fig, ax = plt.subplots(figsize=(7, 3))
        ax.semilogy(t, np.sqrt(np.maximum(rec["cov_vv"], 1e-12)), label="std v1 [m/s]")
        ax.semilogy(t, np.sqrt(np.maximum(rec["cov_ww"], 1e-12)), label="std w1 [rad/s]")
        ax.set(xlabel="t [s]", title="(e) velocity error covariance")
        ax.legend(fontsize=8)
        names.append(_save(fig, out / "e_covariance.png"))

    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t, rec["u_r"], label="u_R")
    ax.plot(t, rec["u_l"], label="u_L")
    ax.set(xlabel="t [s]", ylabel="[V]", ylim=(-5.5, 5.5), title="wheel voltages")
    ax.legend(fontsize=8)
    names.append(_save(fig, out / "voltages.png"))
    return names


def report(bag, out, transient=10.0) -> dict:
    check_bag(bag)  # before any folder is made for it
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    msgs = load(bag)  # decoded once for the series, the metrics and the link statistics
    rec = series(bag, msgs)
    metrics = bag_metrics(bag, transient, rec=rec, msgs=msgs)
    names = figures(rec, out)
    (out / "metrics.json").write_text(json.dumps(json_ready(metrics), indent=2, allow_nan=False))
    e, es = metrics["e_rms"], metrics["e_rms_steady"]
    steady = all(math.isfinite(v) for v in es.values())  # else the bag is no longer than the transient
    lines = [
        f"# Report: {Path(bag).name}",
        "",
        f"{metrics['samples']} control periods; transient {transient:g} s.",
        "",
        "| metric | x | y | theta |",
        "| --- | --- | --- | --- |",
        f"| e_rms | {e['x'] * 100:.2f} cm | {e['y'] * 100:.2f} cm | {e['theta']:.3f} rad |",
    ]
    if steady:
        lines += [
            f"| e_rms after the transient | {es['x'] * 100:.2f} cm | {es['y'] * 100:.2f} cm | {es['theta']:.3f} rad |",
            f"| e_ss | {metrics['e_ss']['x']:.2f} % | {metrics['e_ss']['y']:.2f} % | {metrics['e_ss']['theta']:.2f} % |",
        ]
    else:
        lines += ["", f"No steady-state figures: the bag is not longer than the transient ({transient:g} s)."]
    lines += [
        "",
        f"Control effort: std of u_R {metrics['voltage_std']['right']:.2f} V, u_L {metrics['voltage_std']['left']:.2f} V; "
        f"saturated {100 * metrics['saturation_fraction']:.1f} % of periods.",
    ]
    if "estimation_rmse" in metrics and steady:
        est, mea = metrics["estimation_rmse"], metrics["measurement_rmse"]
        lines.append(
            f"Velocity RMSE: estimate v {est['v']:.4f} m/s, w {est['w']:.4f} rad/s; "
            f"measurement v {mea['v']:.4f} m/s, w {mea['w']:.4f} rad/s."
        )
    if "estimate_consistency" in metrics and steady:
        c = metrics["estimate_consistency"]
        lines.append(
            f"The estimate's 95 % ellipse holds the truth {100 * c['coverage_95']:.1f} % of the time; NEES {c['nees']:.2f} (2 when honest)."
        )
    if "link" in metrics:
        link = metrics["link"]
        lines.append(
            f"Link: {link.get('frames_sent', 0):.0f} frames sent, {link.get('zero_frames', 0):.0f} at 0 V, "
            f"{link.get('tx_status_failures', 0):.0f} transmit-status failures, {link.get('parse_errors', 0):.0f} "
            f"parse errors, {link.get('reconnects', 0):.0f} reconnects."
        )
    lines += [""] + [f"![{n}]({n})" for n in names]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return {"metrics": metrics, "figures": names}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr report", description=__doc__)
    parser.add_argument("bag")
    parser.add_argument("--out", help="folder for the report (default: BAG without .mcap, + _report)")
    parser.add_argument("--transient", type=float, default=10.0)
    args = parser.parse_args(argv)
    if not args.transient >= 0:  # as a scenario's `transient`
        print(f"dmr report: --transient must be >= 0 s, got {args.transient:g}", file=sys.stderr)
        return 2
    out = args.out or str(Path(args.bag).with_suffix("")) + "_report"
    try:
        result = report(args.bag, out, args.transient)
    except (OSError, ValueError) as exc:
        print(f"dmr report: {exc}", file=sys.stderr)
        return 2
    print(f"dmr report: {out}/report.md ({len(result['figures'])} figures)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
