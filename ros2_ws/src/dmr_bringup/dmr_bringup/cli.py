"""`./dmr` subcommands (the bash wrapper sets up .venv, then runs this module)."""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[4]
BENCHMARKS = {
    "dynamics": REPO / "ros2_ws/src/dmr_dynamics/benchmarks/bench_dynamics.py",
}


def _bench(args) -> int:
    script = BENCHMARKS[args.which]
    sys.argv = [str(script), *args.rest]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dmr", description="DMR: docked mobile robots on ROS 2 Jazzy.")
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser("bench", help="run a benchmark and print its figures")
    bench.add_argument("which", choices=sorted(BENCHMARKS))
    bench.add_argument("rest", nargs=argparse.REMAINDER)
    bench.set_defaults(func=_bench)

    launch = sub.add_parser("launch", help="start the DMR graph (sim or hardware)")
    launch.add_argument("mode", choices=["sim", "hardware"])
    launch.add_argument("rest", nargs=argparse.REMAINDER)
    launch.set_defaults(func=_launch)

    sub.add_parser("test", help="run the whole test suite (handled by ./dmr itself)")
    return parser


def _launch(args) -> int:
    from dmr_bringup import demo

    print(
        "dmr: the ROS graph launcher is not built yet (issue: the node graph); running the library-level plant demo instead.",
        file=sys.stderr,
    )
    return demo.main(args.rest)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
