"""Graph runs that several test files compare against, run once per session."""

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # --import-mode=importlib: the tests' own helpers by name
from graph_run import CLEAN_LOCKSTEP, launch  # noqa: E402


@pytest.fixture(scope="session")
def fast_runs(tmp_path_factory):
    """Two lockstep runs of the same scenario and seed: one process per node, then every node
    composed in one process (`--compose`). Both workers may run them at once (the viewer's and
    the paced replay's tests on the real-time one, test_graph's lockstep tests on the other), each
    in domains of its own: offsets 0 and 1 on the first worker, from 20 on the others."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:])
    first = 0 if worker == 0 else 18 + 2 * worker
    out = []
    for i, layout in enumerate(((), ("--compose",))):
        d = tmp_path_factory.mktemp(f"fast{i}")
        result, bags = launch(d, *CLEAN_LOCKSTEP, *layout, domain_offset=first + i)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        out.append((result, bags[0]))
    return out
