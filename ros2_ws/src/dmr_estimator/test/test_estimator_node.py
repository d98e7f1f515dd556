"""The estimator node's start: what it does before it reports ready."""

import subprocess
import sys

CHECK = """
import rclpy
from dmr_estimator.estimator_node import EstimatorNode
from dmr_estimator.particle_filter import _kernels
rclpy.init()
node = EstimatorNode()
kernels = _kernels()
print(sorted(name for name, kernel in vars(kernels).items() if not kernel.signatures), node.filter.stats["steps"])
node.destroy_node()
rclpy.shutdown()
"""


def test_the_node_loads_every_kernel_of_the_filter_before_its_first_step():
    """A fresh process: once the node is constructed (before it has a pose, so before any step),
    each of the filter's kernels is compiled or loaded from numba's cache. Loaded in the first
    step instead, a replay at 4x lost 16 periods."""
    result = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().splitlines()[-1] == "[] 0", result.stdout


def test_a_negative_seed_stops_the_node_naming_it():
    """numpy's generators take no negative seed: the node refuses it at start-up, by name and
    without a traceback (it had raised numpy's 'expected non-negative integer' from the filter)."""
    cmd = [sys.executable, "-m", "dmr_estimator.estimator_node", "--ros-args", "-p", "seed:=-1"]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr[-3000:]
    assert "'seed'" in result.stderr and ">= 0" in result.stderr and "Traceback" not in result.stderr, result.stderr
