"""Running the whole graph from a test: `./dmr launch sim` as a child process on a domain of the
test session's own, and finding its node processes."""

import os
import subprocess
import sys
from pathlib import Path

DOMAIN = int(os.environ["DMR_TEST_GRAPH_DOMAIN"])  # the graph tests' first domain (conftest.py); each launch adds to it
CLEAN_LOCKSTEP = ("--fast", "--duration", "20")  # the clean lockstep run that graph tests compare against


def launch_cmd(tmp_path, domain_offset, *args, view=False):
    """The launch command; without the viewer unless `view` (one process less on 2 cores; the
    viewer's own tests and the graph-description test run it)."""
    return [sys.executable, "-m", "dmr_bringup.cli", "launch", "sim", "--record", str(tmp_path), "--domain-id",
            str(DOMAIN + domain_offset), *(("--view-port", "0") if view else ("--no-view",)), *args]  # fmt: skip


def launch(tmp_path, *args, domain_offset=0, timeout=240):
    result = subprocess.run(launch_cmd(tmp_path, domain_offset, *args), capture_output=True, text=True, timeout=timeout)
    return result, sorted(Path(tmp_path).glob("*.mcap"))


def _processes(root: int) -> dict:
    """{pid: (command line parts, scheduling policies of its threads)} of `root` (our own launch)
    and every process below it; never a process of another run on the same machine."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):  # gone meanwhile
                continue

    def below(pid):
        while pid in parents:
            pid = parents[pid]
            if pid == root:
                return True
        return False

    found = {}
    for pid in [p for p in parents if p == root or below(p)]:  # only ours: their threads and command lines
        entry = Path(f"/proc/{pid}")
        try:
            # policy: field 41 of stat, the 39th after the command's closing parenthesis
            policies = {int((t / "stat").read_text().rsplit(")", 1)[1].split()[38]) for t in (entry / "task").iterdir()}
            found[pid] = ((entry / "cmdline").read_bytes().split(b"\0"), policies)
        except (OSError, IndexError, ValueError):  # gone meanwhile
            continue
    return found


def descendant(root: int, module: str) -> int:
    """The pid of the process below `root` running `python -m module`."""
    found = [p for p, (cmd, _) in _processes(root).items() if module.encode() in cmd]
    assert len(found) == 1, (module, found)
    return found[0]


def thread_policies(root: int) -> dict:
    """{pid: the scheduling policies of its threads} of `root` and its processes below it."""
    return {p: policies for p, (_, policies) in _processes(root).items()}
