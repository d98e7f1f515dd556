"""`./dmr sweep SPEC.yaml`: many runs of the library loop over scenario keys, on Dask.

```yaml
scenario: trial1_sinusoid          # a shipped name or a YAML file
controllers: [robust, smc]         # each cell runs every controller ...
seeds: 3                           # ... on seeds 1..3 (or a list: [1, 5, 9])
duration: 30                       # optional: overrides the scenario's
grid:                              # every combination of the listed values, or
  plant.coulomb_friction: [0.0, 0.004, 0.008]
  plant.actuation_delay: [0.0, 0.05]
# sample: {n: 40, seed: 7, ranges: {plant.coulomb_friction: [0.0, 0.01]}}   # a Latin hypercube
metric: e_rms_steady.xy            # what summary and figures show (default; any metric key)
```

Keys are dotted scenario keys (`plant.m1`, `noise.velocity`, `controller_params.gamma`, ...)
or whole ones, with names and true / false as values (`case: [nominal, measurement_noise]`,
`plant: [realistic, harder]`, `estimator_params.levers: [false, true]`). Each point starts from
the scenario file as written, so a swept `case` brings its own defaults (its noise); each run's
scenario is validated before anything runs, so a bad key or value stops the sweep naming it.
Each run is a pure function of its configuration (the scenario carries its seed): the same rows
whatever the number of workers, and a run lost with its worker is redone.

In OUT: `runs.jsonl` (a row per finished run, appended as runs finish: what --resume reads),
`results.csv` and `results.json` (every row, in sweep order), `summary.md`, and figures: for a
2-D grid a heatmap per controller and of each controller's ratio to the first; for 1-D, the
metric against the key with the spread over seeds.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from dmr_controller import CONTROLLERS

from .outputs import make_out_folder
from .progress import Progress
from .scenario import load_scenario, parse_scenario, scenario_data

SPEC_KEYS = {"scenario", "controllers", "seeds", "duration", "grid", "sample", "metric"}
DEFAULT_METRIC = "e_rms_steady.xy"


@dataclass(frozen=True)
class Run:
    id: str  # hash of the full configuration
    values: dict  # swept key -> value
    controller: str
    seed: int
    scenario: dict  # the complete, validated scenario mapping


@dataclass(frozen=True)
class Sweep:
    keys: list  # the swept keys, in the spec's order
    grid: dict | None  # key -> values, for a grid
    runs: list
    metric: str


def _set(data: dict, dotted: str, value):
    *path, last = dotted.split(".")
    node = data
    for part in path:
        if not isinstance(node.get(part), dict):
            node[part] = {} if node.get(part) is None else node[part]
            if not isinstance(node[part], dict):
                raise ValueError(f"sweep key '{dotted}': '{part}' is not a mapping in the scenario")
        node = node[part]
    node[last] = value


def _latin_hypercube(ranges: dict, n: int, seed: int) -> list[dict]:
    """n points, one in each of n equal strata of every key's range, strata shuffled per key."""
    rng = np.random.default_rng(seed)
    columns = {}
    for key, (low, high) in ranges.items():
        u = (rng.permutation(n) + rng.random(n)) / n
        columns[key] = [float(low + (high - low) * x) for x in u]
    return [{k: columns[k][i] for k in ranges} for i in range(n)]


def _points(spec: dict) -> tuple[list, dict | None, list[dict]]:
    if ("grid" in spec) == ("sample" in spec):
        raise ValueError("a sweep needs exactly one of 'grid' or 'sample'")
    if "grid" in spec:
        grid = spec["grid"]
        if not isinstance(grid, dict) or not grid:
            raise ValueError("'grid' must map scenario keys to lists of values")
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"grid key '{key}' needs a non-empty list of values, got {values!r}")
        keys = list(grid)
        return keys, grid, [dict(zip(keys, combo)) for combo in itertools.product(*grid.values())]
    sample = spec["sample"]
    if not isinstance(sample, dict) or set(sample) - {"n", "seed", "ranges"} or "ranges" not in sample:
        raise ValueError("'sample' takes n, seed and ranges: {key: [low, high]}")
    n = sample.get("n", 0)
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"'sample.n' must be a positive integer, got {n!r}")
    ranges = sample["ranges"]
    if not isinstance(ranges, dict) or not ranges:
        raise ValueError("'sample.ranges' must map scenario keys to [low, high]")
    for key, r in ranges.items():
        ok = isinstance(r, list) and len(r) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in r) and r[0] <= r[1]
        if not ok:
            raise ValueError(f"sample range of '{key}' must be [low, high] with low <= high, got {r!r}")
    return list(ranges), None, _latin_hypercube(ranges, n, int(sample.get("seed", 0)))


def plan(spec: dict, base_dir: Path = Path(".")) -> Sweep:
    """Every run of a spec, each scenario validated: errors name the spec key or scenario key."""
    if not isinstance(spec, dict):
        raise ValueError("a sweep spec must be a YAML mapping")
    unknown = sorted(set(spec) - SPEC_KEYS)
    if unknown:
        raise ValueError(f"unknown sweep key(s): {', '.join(unknown)}; known: {', '.join(sorted(SPEC_KEYS))}")
    if "scenario" not in spec:
        raise ValueError("'scenario' is required (a shipped name or a YAML file)")
    name = str(spec["scenario"])
    path = base_dir / name
    where = str(path) if path.suffix and path.exists() else name
    parsed = load_scenario(where)  # the scenario's own errors first, naming its file
    # each point starts from the file as written, so that a swept `case` brings its own defaults
    # (its pose noise); a named robot as its mapping, which `plant.*` keys then change
    base = {**scenario_data(where)[0], "name": parsed.name, "plant": parsed.plant}
    if "duration" in spec:
        base["duration"] = spec["duration"]
    controllers = spec.get("controllers", [parsed.controller])
    if not isinstance(controllers, list) or not controllers or set(controllers) - set(CONTROLLERS):
        raise ValueError(f"'controllers' must be a list of {', '.join(CONTROLLERS)}, got {controllers!r}")
    seeds = spec.get("seeds", [parsed.seed])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = list(range(1, seeds + 1))
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
        raise ValueError(f"'seeds' must be a positive count or a list of integers, got {seeds!r}")
    keys, grid, points = _points(spec)
    runs = []
    for values in points:
        for controller in controllers:
            for seed in seeds:
                data = json.loads(json.dumps(base))  # a deep copy of plain data
                for key, value in values.items():
                    _set(data, key, value)
                data.update(controller=controller, seed=seed)
                try:
                    scenario = parse_scenario(data, name=parsed.name).to_dict()
                    if scenario["duration"] <= scenario["transient"]:
                        raise ValueError(
                            f"duration {scenario['duration']:g} s is not longer than the scenario's transient "
                            f"{scenario['transient']:g} s: the steady-state metrics would be empty"
                        )
                except ValueError as exc:
                    raise ValueError(f"sweep point {values}: {exc}") from exc
                digest = hashlib.sha256(json.dumps(scenario, sort_keys=True).encode()).hexdigest()[:16]
                runs.append(Run(digest, values, controller, seed, scenario))
    if not runs:
        raise ValueError("the sweep has no runs")
    metric = spec.get("metric", DEFAULT_METRIC)
    return Sweep(keys, grid, runs, metric)


def run_one(scenario: dict) -> dict:
    """One library run: `./dmr simulate --json`'s metrics, or the failure. Pure in its input."""
    from .closed_loop import simulate
    from .outputs import json_ready

    start = time.perf_counter()
    try:
        data = json_ready(simulate(parse_scenario(scenario, scenario["name"])).to_json())  # no value: null, and no column
        status, error = "ok", ""
    except ValueError as exc:  # jack-knife, a diverging candidate: a row, not the end of the sweep
        data, status, error = {}, "failed", f"{type(exc).__name__}: {exc}"
    return {"status": status, "error": error, "metrics": data, "wall_time": time.perf_counter() - start}


def _flatten(metrics: dict) -> dict:
    """The metrics as columns; one without a value (null) is left out, and reads as NaN."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, dict):
            out.update({f"{key}.{k}": v for k, v in value.items() if v is not None})
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[key] = value
    if "e_rms_steady.x" in out and "e_rms_steady.y" in out:
        out["e_rms_steady.xy"] = out["e_rms_steady.x"] + out["e_rms_steady.y"]
    return out


def _row(run: Run, outcome: dict) -> dict:
    return {
        "run_id": run.id,
        **run.values,
        "controller": run.controller,
        "seed": run.seed,
        "status": outcome["status"],
        "error": outcome["error"],
        "wall_time": round(outcome["wall_time"], 4),
        **_flatten(outcome["metrics"]),
    }


def execute(sweep: Sweep, out: Path, client=None, resume: bool = False, progress: bool = True) -> list[dict]:
    """Run what is not done yet (all of it unless `resume`), appending each finished row to
    runs.jsonl; then write the results, the summary and the figures. client None: in this process."""
    out.mkdir(parents=True, exist_ok=True)
    log = out / "runs.jsonl"
    done = {}
    if resume and log.exists():
        for line in log.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:  # a line torn by the interruption: that run is redone
                continue
            done[row["run_id"]] = row
    elif log.exists():
        log.unlink()
    todo = [r for r in sweep.runs if r.id not in done]
    print(f"dmr sweep: {len(sweep.runs)} runs, {len(sweep.runs) - len(todo)} done already, {len(todo)} to run", file=sys.stderr)
    bar = Progress(len(todo)) if progress and todo else None
    with open(log, "a") as f:
        if client is None:
            results = ((i, run_one(r.scenario)) for i, r in enumerate(todo))
        else:
            from .cluster import as_completed_results

            results = as_completed_results(client, run_one, [r.scenario for r in todo])
        for n, (i, outcome) in enumerate(results, 1):
            row = _row(todo[i], outcome)
            done[row["run_id"]] = row
            f.write(json.dumps(row, allow_nan=False) + "\n")
            f.flush()
            if bar:
                bar.update(n)
    if bar:
        bar.close()
    rows = [done[r.id] for r in sweep.runs]
    write_results(sweep, rows, out)
    return rows


def write_results(sweep: Sweep, rows: list[dict], out: Path):
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    (out / "results.json").write_text(json.dumps(rows, indent=1, allow_nan=False))
    figures = _figures(sweep, rows, out)
    _summary(sweep, rows, out, figures)


def _cells(sweep: Sweep, rows: list[dict]) -> dict:
    """(values tuple, controller) -> metric values over seeds (failed runs as nan)."""
    cells = {}
    for row in rows:
        key = (tuple(row[k] for k in sweep.keys), row["controller"])
        cells.setdefault(key, []).append(row.get(sweep.metric, math.nan) if row["status"] == "ok" else math.nan)
    return cells


def _label(value) -> str:
    """A swept value as the spec wrote it: a number, true / false, a name (case, plant)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def _controllers(rows):
    return list(dict.fromkeys(r["controller"] for r in rows))


def _figures(sweep: Sweep, rows: list[dict], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells, controllers, names = _cells(sweep, rows), _controllers(rows), []
    if sweep.grid and len(sweep.keys) == 2:
        (kx, xs), (ky, ys) = sweep.grid.items()

        def grid_of(controller):
            return np.array([[np.nanmean(cells[((x, y), controller)]) for x in xs] for y in ys])

        first = grid_of(controllers[0])
        panels = [(c, grid_of(c), sweep.metric) for c in controllers]
        panels += [(f"{c} / {controllers[0]}", grid_of(c) / first, f"{sweep.metric} ratio") for c in controllers[1:]]
        for title, values, label in panels:
            fig, ax = plt.subplots(figsize=(5.5, 4.2))
            im = ax.imshow(values, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [_label(x) for x in xs])
            ax.set_yticks(range(len(ys)), [_label(y) for y in ys])
            ax.set_xlabel(kx)
            ax.set_ylabel(ky)
            ax.set_title(title)
            for (j, i), v in np.ndenumerate(values):
                ax.text(i, j, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
            fig.colorbar(im, ax=ax, label=label)
            name = "heatmap_" + title.replace(" / ", "_over_").replace(" ", "_") + ".png"
            fig.tight_layout()
            fig.savefig(out / name, dpi=110)
            plt.close(fig)
            names.append(name)
    elif len(sweep.keys) == 1:
        (key,) = sweep.keys
        fig, ax = plt.subplots(figsize=(6, 4))
        xs = list(dict.fromkeys(v[0] for v, _ in cells))  # in the spec's order
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs)
        xs = sorted(xs) if numeric else xs
        at = xs if numeric else list(range(len(xs)))  # names and true / false: one place each, labelled
        for c in controllers:
            values = [np.array(cells.get(((x,), c), [math.nan]), dtype=float) for x in xs]
            mean = [np.nanmean(v) for v in values]
            ax.plot(at, mean, marker="o", label=c)
            ax.fill_between(at, [np.nanmin(v) for v in values], [np.nanmax(v) for v in values], alpha=0.2)
        if not numeric:
            ax.set_xticks(at, [_label(x) for x in xs])
        ax.set_xlabel(key)
        ax.set_ylabel(f"{sweep.metric} (band: min-max over seeds)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "lines.png", dpi=110)
        plt.close(fig)
        names.append("lines.png")
    return names


def _summary(sweep: Sweep, rows: list[dict], out: Path, figures: list[str]):
    cells, controllers = _cells(sweep, rows), _controllers(rows)
    failed = sum(r["status"] != "ok" for r in rows)
    lines = [
        "# Sweep",
        "",
        f"{len(rows)} runs ({failed} failed) over {', '.join(sweep.keys)}; {sweep.metric}, mean over seeds.",
        "",
        "| " + " | ".join([*sweep.keys, *controllers]) + " |",
        "| " + " | ".join(["---"] * (len(sweep.keys) + len(controllers))) + " |",
    ]
    for values in dict.fromkeys(v for v, _ in cells):
        means = [np.nanmean(cells[(values, c)]) if (values, c) in cells else math.nan for c in controllers]
        lines.append("| " + " | ".join([*(_label(v) for v in values), *(f"{m:.4g}" for m in means)]) + " |")
    lines += ["", *(f"![{n}]({n})" for n in figures)]
    (out / "summary.md").write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr sweep", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", help="the sweep's YAML file")
    parser.add_argument("--out", help="folder for the results (default: sweeps/out/SPEC_NAME)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:8786); default: a local cluster")
    parser.add_argument("--workers", type=int, help="local cluster: worker processes (default: one per core)")
    parser.add_argument("--resume", action="store_true", help="skip the runs already in OUT")
    args = parser.parse_args(argv)
    spec_path = Path(args.spec)
    try:
        try:
            spec = yaml.safe_load(spec_path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, yaml.YAMLError) as exc:
            raise ValueError(f"not a YAML text file ({type(exc).__name__})") from exc
        sweep = plan(spec, spec_path.parent)
    except (OSError, ValueError) as exc:
        print(f"dmr sweep: {spec_path}: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out or Path("sweeps/out") / spec_path.stem)
    if not make_out_folder(out, "dmr sweep"):  # before the cluster and the runs
        return 2
    from .cluster import dask_client

    try:
        with dask_client(args.scheduler, args.workers) as client:
            rows = execute(sweep, out, client, resume=args.resume)
    except KeyboardInterrupt:
        print(f"dmr sweep: interrupted; the finished runs are in {out / 'runs.jsonl'} (--resume goes on)", file=sys.stderr)
        return 130
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"dmr sweep: {len(rows)} runs ({failed} failed) -> {out / 'summary.md'}")
    return 0
