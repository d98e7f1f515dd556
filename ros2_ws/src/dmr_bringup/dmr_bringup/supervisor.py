"""Runs the graph's nodes as child processes: one parameter file each, output prefixed with the
node's name, started in the graph's order (waiting for a node's ready line where it has one),
watched for deaths, stopped in reverse order with SIGINT (the bridge first, so that it sends
0 V; the recorder last), and the run's working files removed after a clean run. Sim, hardware
and replay runs share it.

A node marked for respawn (ros2 launch's `respawn` / `respawn_delay`) that dies is started
again, with the same parameters, `respawn_delay` s later (`respawn_params` may change them: the
recorder writes a new file); every death and respawn is told to `on_event`. A death of any
other node ends the run (LaunchError).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import yaml
from dmr_common.topics import DIAGNOSTICS

from .graph import BY_NAME, NodeSpec


class LaunchError(RuntimeError):
    pass


COMPOSED = "composed"  # the process that holds the composed nodes (dmr_bringup.compose)
_OUTPUT = threading.Lock()


def say(line: str, file=None):
    """Write one line of the launcher's output whole. The children's output pumps and the
    launcher's own lines come from several threads, and print() writes a line and its newline
    apart: "dmr: started" once ran onto the end of a node's line, and a test waiting for it read
    on to the end of the run."""
    stream = file or sys.stdout
    with _OUTPUT:
        stream.write(line + "\n")
        stream.flush()


def share_niceness(pid: int):
    """Give the autogroup of a child started in a session of its own this process's niceness.
    Where the kernel groups processes by session (sched(7): sched_autogroup_enabled), it shares
    the CPU between groups first and by niceness only within a group, so a niced launcher's
    nodes, each a session, competed with every other session's processes as if not niced at all:
    under `nice`, or the test suite's niced worker (conftest.py), a lockstep graph took the CPU
    from a real-time one, and the simulated AVR beside it fell seconds behind the wall clock.
    Nothing to do at niceness 0 or without autogroups; a child gone already has none."""
    niceness = os.getpriority(os.PRIO_PROCESS, 0)
    if niceness == 0:
        return
    try:
        Path(f"/proc/{pid}/autogroup").write_text(str(niceness))
    except OSError:  # no autogroups in this kernel, or the child has exited
        pass


class Child:
    """One process: a node of the graph, or several composed in one (`specs`)."""

    def __init__(self, name: str, specs: list[NodeSpec], params_file: Path, env: dict):
        self.name, self.specs = name, specs
        self.lines = []
        if len(specs) == 1:
            cmd = [sys.executable, "-u", "-m", specs[0].module]
        else:
            cmd = [sys.executable, "-u", "-m", "dmr_bringup.compose", *[s.name for s in specs]]
        cmd += ["--ros-args", "--params-file", str(params_file)]
        if name in os.environ.get("DMR_PROFILE", "").split(","):  # a developer's look inside: cProfile to ./dmr_profile_NAME.prof
            cmd[2:2] = ["-m", "cProfile", "-o", f"dmr_profile_{name}.prof"]
        self.popen = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True
        )  # our Ctrl-C reaches the children through us, in order
        share_niceness(self.popen.pid)
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self):
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            say(f"[{self.name}] {line}")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def wait_line(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.lines:
                if line.startswith(prefix):
                    return line
            if not self.alive():
                raise LaunchError(f"node {self.name} died during start-up (exit code {self.popen.returncode})")
            time.sleep(0.05)
        raise LaunchError(f"node {self.name} did not start within {timeout:.0f} s")

    def interrupt(self):
        if self.alive():
            self.popen.send_signal(signal.SIGINT)

    def announce_view(self, prog: str, timeout: float = 30.0) -> str:
        """The viewer's address, from its ready line, printed with how to open it in Foxglove."""
        address = self.wait_line(BY_NAME["viewer"].ready_line, timeout).split()[-1]
        say(f"{prog}: live view on {address} (Foxglove: Open connection > Foxglove WebSocket > {address})")
        return address

    def stop(self, timeout=8.0):
        self.interrupt()
        self.wait(timeout)

    def wait(self, timeout=8.0):
        """Until it has exited (SIGKILL after `timeout`) and its output is read."""
        try:
            self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        self._thread.join(timeout=2.0)


FASTDDS_PROFILE = Path(__file__).resolve().parent / "fastdds_profile.xml"  # why: in the file


def ros_environment(domain_id: int | None) -> dict:
    """The children's environment (and ours, for the launcher's own node): the domain, DMR's Fast
    DDS profile (FASTDDS_PROFILE: UDP on the loopback interface only, discovery on this host,
    DMR's discovery timing; why in the file) unless the caller's environment names a profile,
    unbuffered output.

    With DMR's profile the discovery range is SYSTEM_DEFAULT, whatever the caller's: under
    LOCALHOST, rmw_fastrtps puts its own transports (shared memory and UDP) in place of the
    profile's, and of FASTDDS_BUILTIN_TRANSPORTS (which this set alone up to session 14: the
    graph ran on shared memory all along). A caller's own profile keeps the caller's range
    (LOCALHOST if none)."""
    if domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))  # the name Fast DDS 2.14 reads
    if os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(FASTDDS_PROFILE):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    else:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return {**os.environ, "PYTHONUNBUFFERED": "1"}


class Supervisor:
    def __init__(self, work: Path, env: dict, respawn=(), respawn_delay: float = 1.0, respawn_params=None, on_event=None):
        self.work, self.env = work, env
        self.work.mkdir(parents=True, exist_ok=True)
        self.children: dict[str, Child] = {}
        self.respawn, self.respawn_delay = set(respawn), respawn_delay
        self.respawn_params = respawn_params or (lambda name, params, count: params)
        self.on_event = on_event or (lambda level, text: None)
        self.respawns: Counter = Counter()
        self.process_of: dict[str, str] = {}  # node name -> the name of the process it runs in
        self._specs, self._params, self._died = {}, {}, {}
        self._killed: set[str] = set()  # by kill(), their deaths not yet seen
        self._unplanned: list[str] = []  # respawned nodes that died unkilled, for take_unplanned_deaths()

    def start(self, spec: NodeSpec, params: dict, ready_timeout: float = 30.0) -> Child:
        """The node `spec` in a process of its own."""
        self._specs[spec.name], self._params[spec.name] = spec, params
        return self._start(spec.name, [spec], ready_timeout)

    def start_composed(self, specs: list[NodeSpec], params: dict, ready_timeout: float = 30.0) -> Child:
        """The nodes `specs` in one process (COMPOSED), `params` {node: parameters}."""
        for spec in specs:
            self._specs[spec.name], self._params[spec.name] = spec, params[spec.name]
        return self._start(COMPOSED, specs, ready_timeout)

    def _start(self, name: str, specs: list[NodeSpec], ready_timeout: float) -> Child:
        inside = {s.name for s in specs}
        for needed in {n for s in specs for n in s.needs} - inside:
            if needed in self.process_of:
                self.children[self.process_of[needed]].wait_line(self._specs[needed].ready_line, ready_timeout)
        file = self.work / f"{name}.yaml"
        file.write_text(yaml.safe_dump({s.name: {"ros__parameters": self._params[s.name]} for s in specs}))
        child = self.children[name] = Child(name, specs, file, self.env)
        self.process_of.update({s.name: name for s in specs})
        return child

    def nodes(self) -> list[str]:
        """The graph's nodes running (or started) under this supervisor."""
        return list(self.process_of)

    def kill(self, name: str, wait: float = 0.0):
        """SIGKILL a node (a fault: the process dies with no chance to clean up); with `wait`, up to
        that many seconds until it is gone."""
        child = self.children[name]
        if child.alive():
            self._killed.add(name)
            child.popen.kill()
            if wait:
                try:
                    child.popen.wait(timeout=wait)
                except subprocess.TimeoutExpired:
                    pass  # check_alive reports it as it is
            self.on_event("warn", f"fault: node {name} killed (SIGKILL)")

    def check_alive(self, during: str = ""):
        now = time.monotonic()
        for name, child in list(self.children.items()):
            if child.alive():
                continue
            if name not in self.respawn:
                what = f"node {name}" if len(child.specs) == 1 else f"the composed process (nodes {', '.join(s.name for s in child.specs)})"
                raise LaunchError(f"{what} died{during} (exit code {child.popen.returncode})")
            if name not in self._died:
                self._died[name] = now
                if name not in self._killed:
                    self._unplanned.append(name)
                self._killed.discard(name)
                self.on_event("error", f"node {name} died (exit code {child.popen.returncode}); respawning in {self.respawn_delay:g} s")
            elif now - self._died.get(name, now) >= self.respawn_delay:
                del self._died[name]
                self.respawns[name] += 1
                params = self.respawn_params(name, self._params[name], self.respawns[name])
                child = self.start(self._specs[name], params)
                self.on_event("warn", f"node {name} respawned (pid {child.popen.pid}, respawn {self.respawns[name]})")

    def take_unplanned_deaths(self) -> list[str]:
        """The respawned nodes that check_alive() saw die since the last call, kill() aside."""
        out, self._unplanned = self._unplanned, []
        return out

    def stop_all(self):
        """The last started first (the bridge: its 0 V frames), and with it the nodes that read
        what it publishes (the controller, to which a bridge gone quiet is a link down: it said
        so at the end of every real-time run); the first started last (the recorder: it records
        the stop); the rest at once between them."""
        children = list(reversed(self.children.values()))
        if not children:
            return
        middle = children[1:-1]
        outputs = {t.name for s in children[0].specs for t in s.publishes if t is not DIAGNOSTICS}
        readers = [c for c in middle if any(t.name in outputs for s in c.specs for t in s.subscribes)]
        for group in ([children[0], *readers], [c for c in middle if c not in readers]):
            for child in group:
                child.interrupt()
            for child in group:
                child.wait()
        if len(children) > 1:
            children[-1].stop()

    def tidy(self, code: int):
        """The run's working files (pty link, parameter files) go when the run ended cleanly; after a
        failure they stay, for whoever looks into it."""
        if code == 0:
            shutil.rmtree(self.work, ignore_errors=True)
        else:
            say(f"dmr: the run's parameter files are kept in {self.work}", file=sys.stderr)
