"""Graph runs that several test files compare against, run once per session."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # --import-mode=importlib: the tests' own helpers by name
from graph_run import CLEAN_LOCKSTEP, launch  # noqa: E402


@pytest.fixture(scope="session")
def fast_runs(tmp_path_factory):
    """Two lockstep runs of the same scenario and seed: one process per node, then every node
    composed in one process (`--compose`)."""
    out = []
    for i, layout in enumerate(((), ("--compose",))):
        d = tmp_path_factory.mktemp(f"fast{i}")
        result, bags = launch(d, *CLEAN_LOCKSTEP, *layout, domain_offset=i)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        out.append((result, bags[0]))
    return out
