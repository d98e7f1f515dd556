"""`./dmr` subcommands (the bash wrapper sets up .venv, then runs this module)."""

from __future__ import annotations

import argparse
import importlib
import runpy
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[4]
BENCHMARKS = {
    "dynamics": REPO / "ros2_ws/src/dmr_dynamics/benchmarks/bench_dynamics.py",
    "controller": REPO / "ros2_ws/src/dmr_controller/benchmarks/bench_controller.py",
    "estimator": REPO / "ros2_ws/src/dmr_estimator/benchmarks/bench_estimator.py",
    "faults": REPO / "ros2_ws/src/dmr_bringup/benchmarks/bench_faults.py",
    "graph": REPO / "ros2_ws/src/dmr_bringup/benchmarks/bench_graph.py",
    "sweep": REPO / "ros2_ws/src/dmr_bringup/benchmarks/bench_sweep.py",
}


def _bench(args) -> int:
    if args.which == "paper":
        from .benchmark import main as paper

        return paper(args.rest)
    script = BENCHMARKS[args.which]
    sys.argv = [str(script), *args.rest]
    sys.path.insert(0, str(script.parent))  # as `python SCRIPT` has it: a benchmark's modules beside it
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def _simulate(args) -> int:
    import json

    from .closed_loop import simulate
    from .scenario import load_scenario

    try:
        for option, path in (("--json", args.json), ("--bag", args.bag)):
            # before the run: a folder that is not there would fail after it, with the run lost
            if path and not Path(path).resolve().parent.is_dir():
                raise ValueError(f"{option} {path}: no folder {Path(path).resolve().parent} to write it in")
        scenario = load_scenario(args.scenario)
        changes = {
            k: v
            for k, v in (("controller", args.controller), ("seed", args.seed), ("estimator", args.estimator), ("duration", args.duration))
            if v is not None
        }
        scenario = scenario.with_(**changes)
        result = simulate(scenario)
    except (FileNotFoundError, ValueError) as exc:
        print(f"dmr simulate: {exc}", file=sys.stderr)
        return 2
    data = result.to_json()
    e, es = data["e_rms"], data["e_rms_steady"]
    print(
        f"{scenario.name}: controller {scenario.controller}, estimator {scenario.estimator}, case {scenario.case}, "
        f"seed {scenario.seed}, {scenario.duration:g} s"
    )
    print(f"  e_rms        x {e['x'] * 100:6.2f} cm  y {e['y'] * 100:6.2f} cm  theta {e['theta']:.3f} rad")
    steady = scenario.duration > scenario.transient  # else nothing after the transient: no figures rather than NaN
    if steady:
        print(f"  e_rms steady x {es['x'] * 100:6.2f} cm  y {es['y'] * 100:6.2f} cm  theta {es['theta']:.3f} rad")
        print(f"  e_ss (%)     x {data['e_ss']['x']:.2f}  y {data['e_ss']['y']:.2f}  theta {data['e_ss']['theta']:.2f}")
    else:
        print(f"  (no steady-state figures: the run is not longer than the transient, {scenario.transient:g} s)")
    print(
        f"  voltage std  right {data['voltage_std']['right']:.2f} V  left {data['voltage_std']['left']:.2f} V;"
        f" saturated {100 * data['saturation_fraction']:.1f} % of periods"
    )
    if "estimation_rmse" in data and steady:
        est, mea = data["estimation_rmse"], data["measurement_rmse"]
        print(
            f"  velocity RMSE estimate v {est['v']:.4f} m/s w {est['w']:.4f} rad/s; measurement v {mea['v']:.4f} m/s w {mea['w']:.4f} rad/s"
        )
        if "estimate_consistency" in data:
            c = data["estimate_consistency"]
            print(f"  estimate     95 % ellipse holds the truth {100 * c['coverage_95']:.1f} %; NEES {c['nees']:.2f} (2 when honest)")
    if args.json:
        from .outputs import json_ready

        with open(args.json, "w") as f:
            json.dump(json_ready(data), f, indent=2, allow_nan=False)
    if args.bag:
        from .analysis import write_bag

        _, nominal = scenario.params()
        print(f"  bag {write_bag(result, args.bag, nominal.h1, nominal.h2)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dmr", description="DMR: docked mobile robots on ROS 2 Jazzy.")
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser("bench", help="run a benchmark and print its figures")
    bench.add_argument("which", choices=sorted([*BENCHMARKS, "paper"]))
    bench.add_argument("rest", nargs=argparse.REMAINDER)
    bench.set_defaults(func=_bench)

    bag = sub.add_parser("bag", help="bag tools")
    bag.add_argument("action", choices=["recover", "info"])
    bag.add_argument("file")
    bag.add_argument("--output", help="recover: where to write (default FILE.recovered.mcap)")
    bag.set_defaults(func=_bag)

    simulate = sub.add_parser("simulate", help="run one scenario on the library-level closed loop (no ROS)")
    simulate.add_argument("scenario", help="a shipped scenario name or a YAML file")
    simulate.add_argument("--controller", help="override the scenario's controller")
    simulate.add_argument("--estimator", choices=["particle_filter", "measured", "ideal"])
    simulate.add_argument("--seed", type=int)
    simulate.add_argument("--duration", type=float)
    simulate.add_argument("--json", metavar="OUT", help="write the metrics as JSON")
    simulate.add_argument("--bag", metavar="OUT", help="write the run as an MCAP bag (for ./dmr report, replay, Foxglove)")
    simulate.set_defaults(func=_simulate)

    for name, (_, help_text) in OWN_PARSERS.items():  # listed here, parsed by their own modules
        sub.add_parser(name, help=help_text, add_help=False)

    sub.add_parser("test", help="run the whole test suite (handled by ./dmr itself)")
    return parser


def _bag(args) -> int:
    from .bag import read_messages, recover

    try:
        if args.action == "recover":
            result = recover(args.file, args.output)
            print(
                f"dmr bag recover: {result['messages']} messages on {result['topics']} topics -> {result['output']}"
                + (f" (the original ended in: {result['stopped_at']})" if result["stopped_at"] else "")
            )
        else:
            counts = {}
            for topic, type_name, _, _ in read_messages(args.file):
                counts[(topic, type_name)] = counts.get((topic, type_name), 0) + 1
            for (topic, type_name), n in sorted(counts.items()):
                print(f"{topic:32s} {type_name:45s} {n:7d}")
    except (OSError, ValueError) as exc:
        print(f"dmr bag: {exc}", file=sys.stderr)
        return 2
    return 0


# subcommands with a parser of their own (module, help): their options may come in any order
# around their positionals, which an argparse subparser cannot offer
OWN_PARSERS = {
    "launch": ("launcher", "start the DMR graph (sim, hardware, or replay of recorded inputs)"),
    "tune": ("tune", "search SMC gains by differential evolution (the defaults' procedure)"),
    "report": ("report", "metrics, figures and a Markdown summary of a bag"),
    "replay": ("replay", "republish a bag with its original timing (ros2 bag play)"),
    "sweep": ("sweep", "many library runs over scenario keys, on a local or a real Dask cluster"),
}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] and argv[0] in OWN_PARSERS:
        module = importlib.import_module(f".{OWN_PARSERS[argv[0]][0]}", __package__)
        return module.main(argv[1:])
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
