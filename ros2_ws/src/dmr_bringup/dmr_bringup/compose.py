"""`python -m dmr_bringup.compose NODE... --ros-args --params-file FILE`: several nodes of the
graph in one process, on one executor (what a ROS 2 component container does for C++ nodes).
Each keeps its name, its parameters (its own section of the parameter file) and its topics; only
the process is shared. `./dmr launch sim --compose` runs it.

Why: fewer processes to start and to wake per message. Measured (`./dmr bench graph`): on
rclpy's SingleThreadedExecutor composing was slower (one wait set of every node's entities,
rebuilt on each wake, on one core); on the EventsExecutor, the default, a `--fast` run takes
about the time it takes with one process per node. What it costs: a node that dies takes the
others with it (no kill faults, no respawn of a composed node), and the nodes share one core.
"""

from __future__ import annotations

import importlib
import sys

from dmr_common.node import spin_nodes

from .graph import BY_NAME


def node_class(name: str):
    """The Node subclass of the graph's node `name` (its module's `main` is `Class.main`)."""
    return importlib.import_module(BY_NAME[name].module).main.__self__


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    names, ros_args = argv[:split], argv[split:]
    unknown = [n for n in names if n not in BY_NAME]
    if not names or unknown:
        print(f"dmr_bringup.compose: give nodes of the graph ({', '.join(BY_NAME)}); unknown: {', '.join(unknown)}", file=sys.stderr)
        return 2
    return spin_nodes([node_class(n) for n in names], [sys.argv[0], *ros_args])


if __name__ == "__main__":
    raise SystemExit(main())
