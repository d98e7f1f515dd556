"""What a fault did to a run, against the same run (scenario, seed) without it: the figures of
`./dmr bench faults`. Plain numpy on per-period series (closed_loop's, or analysis.series of a
bag), so the library loop and the graph are measured alike.

For a fault from `at` to `end` (at + duration; an outlier: its frames):

* time_to_0v: from `at` to the first period with both wheel voltages at 0 (NaN: none);
* max_step: the largest command step |du_R| + |du_L| from `at` to `end` + 2 s, and the clean
  run's largest step over its steady state (after the transient), the "ordinary" step;
* e_rms_during / e_rms_after: position error RMS over [at, end) and [end, end + 5 s), and the
  clean run's over the same windows;
* recovered: e_rms_after within twice the clean run's (+ 5 mm).
"""

from __future__ import annotations

import math

import numpy as np

AFTER = 5.0  # s after the fault over which recovery is judged


def fault_window(fault: dict, period: float) -> tuple[float, float]:
    at = float(fault["at"])
    if fault["type"] == "outlier":
        return at, at + fault.get("frames", 1) * period
    return at, at + max(float(fault.get("duration", 0.0)), period)


def _rms_error(s, mask) -> float:
    e2 = (s["x"] - s["x_d"]) ** 2 + (s["y"] - s["y_d"]) ** 2
    return float(np.sqrt(np.mean(e2[mask]))) if mask.any() else math.nan


def _steps(s):
    u = np.stack([s["u_r"], s["u_l"]])
    return s["t"][1:], np.abs(np.diff(u, axis=1)).sum(axis=0)


def fault_metrics(faulty: dict, clean: dict, fault: dict, period: float, transient: float) -> dict:
    at, end = fault_window(fault, period)
    t = faulty["t"]
    zero = (faulty["u_r"] == 0) & (faulty["u_l"] == 0) & (t >= at - 1e-6)
    time_to_0v = float(t[zero][0] - at) if zero.any() else math.nan
    st, steps = _steps(faulty)
    ct, clean_steps = _steps(clean)
    near = (st >= at - 1e-6) & (st < end + 2.0)
    during = (t >= at - 1e-6) & (t < end - 1e-6)
    after = (t >= end - 1e-6) & (t < end + AFTER - 1e-6)
    clean_during = (clean["t"] >= at - 1e-6) & (clean["t"] < end - 1e-6)
    clean_after = (clean["t"] >= end - 1e-6) & (clean["t"] < end + AFTER - 1e-6)
    e_after, e_after_clean = _rms_error(faulty, after), _rms_error(clean, clean_after)
    return {
        "fault": fault["type"],
        "time_to_0v": time_to_0v,
        "max_step": float(steps[near].max()) if near.any() else math.nan,
        "ordinary_step": float(clean_steps[ct >= transient].max()) if (ct >= transient).any() else math.nan,
        "e_rms_during": _rms_error(faulty, during),
        "e_rms_during_clean": _rms_error(clean, clean_during),
        "e_rms_after": e_after,
        "e_rms_after_clean": e_after_clean,
        "recovered": bool(e_after <= 2.0 * e_after_clean + 0.005),
    }


def library_case(job) -> dict:
    """One (scenario mapping, fault, seed) on the library loop, with its clean twin: the figures,
    and the series around the fault for the figure. A pure function of its job (Dask reruns it)."""
    from dmr_dynamics.model import JackknifeError

    from .closed_loop import simulate
    from .scenario import parse_scenario

    data, fault, seed = job
    base = parse_scenario({**data, "seed": seed, "faults": []})
    clean = simulate(base).series
    try:
        faulty = simulate(base.with_(faults=parse_scenario({**data, "faults": [fault]}).faults)).series
    except JackknifeError as exc:  # the robots folded up: an outcome, not a crash of the benchmark
        keys = ("time_to_0v", "max_step", "ordinary_step", "e_rms_during", "e_rms_during_clean", "e_rms_after", "e_rms_after_clean")
        empty = {k: [] for k in ("t", "x", "x_d", "y", "y_d", "u_r", "u_l")}
        return {"fault": fault["type"], **dict.fromkeys(keys, math.nan), "recovered": False, "jackknifed": str(exc),
                "lost": 0, "seed": seed, "trace": empty, "trace_clean": empty}  # fmt: skip
    out = fault_metrics(faulty, clean, fault, 1.0 / base.rate_hz, base.transient)
    out["jackknifed"] = ""
    out["lost"] = int(np.sum(faulty["unseen"]))
    out["seed"] = seed
    around = (faulty["t"] >= fault["at"] - 2.0) & (faulty["t"] < fault["at"] + 8.0)
    out["trace"] = {k: faulty[k][around].tolist() for k in ("t", "x", "x_d", "y", "y_d", "u_r", "u_l")}
    out["trace_clean"] = {k: clean[k][around].tolist() for k in ("t", "x", "x_d", "y", "y_d", "u_r", "u_l")}
    return out
