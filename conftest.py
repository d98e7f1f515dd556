"""Test-wide set-up: every test session talks ROS on its own domain, on loopback only.

Graph tests start real node processes; `spawn` starts one and kills it at teardown, `ros`
gives the test its own rclpy node on the same domain.
"""

import fcntl
import os
import subprocess
import sys
import time

import pytest
from hypothesis import settings

from dmr_bringup.supervisor import ros_environment

# No timing in tests (speed is the benchmarks'): Hypothesis's 200 ms deadline per example failed a
# closed-form test whose first example took 0.5 s under the other worker's load
settings.register_profile("dmr", deadline=None)
settings.load_profile("dmr")


def _test_domains():
    """(this process's own domain, the first of the graph tests' domains). Under pytest-xdist
    every worker has a domain of its own; the graph tests (REAL_TIME_TESTS, one worker at a time)
    count up from the second figure, by at most 60. A run, workers included, keeps to a third of
    the 0-232 range Fast DDS allows, chosen by the pid of its main process, so that two test runs
    on this machine rarely meet."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")  # gw0, gw1, ...
    main_pid = os.getppid() if worker else os.getpid()
    base = 75 * (main_pid % 3)
    return base + 1 + (int(worker[2:]) if worker else 0), base + 10


# Before any DDS participant exists: a domain of our own (so parallel runs and other launches on
# this machine cannot hear us), discovery limited to this host, the graph's transports. A worker
# inherits the main process's environment: its own domain replaces the one inherited.
_own, _graphs = _test_domains()
if os.environ.get("PYTEST_XDIST_WORKER") or "ROS_DOMAIN_ID" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(_own)
os.environ.setdefault("DMR_TEST_GRAPH_DOMAIN", str(_graphs))
os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # the graph's own profile, whatever the shell says
ros_environment(None)
os.environ.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")


# Tests that run graphs or nodes against the wall clock (graph runs, replay, the bridge on a pty):
# files or single tests that pytest-xdist runs one at a time, on one worker, while the other
# workers take the rest (two graphs at once on two cores would each miss their deadlines).
REAL_TIME_TESTS = (
    "ros2_ws/src/dmr_bringup/test/test_replay.py",
    "ros2_ws/src/dmr_xbee_bridge/test/test_bridge_over_pty.py",
    # the real-time run's (its lockstep runs go beside the others)
    "tests/test_faults.py::test_unplug_stops_the_robot_and_the_bridge_reconnects",
    "tests/test_faults.py::test_a_killed_estimator_stops_the_robot_and_comes_back",
    "tests/test_faults.py::test_a_killed_recorder_goes_on_in_a_new_file_and_the_old_one_recovers",
    "tests/test_faults.py::test_a_killed_bridge_stops_the_robot_and_comes_back",
    "tests/test_firmware.py",
    # the real-time runs and the paced replay (the lockstep runs, the refusals and the graph
    # description, which reads endpoints and no clock, go beside the others)
    "tests/test_graph.py::test_real_time_mode_runs_at_10_hz_on_the_link",
    "tests/test_graph.py::test_a_composed_real_time_run_starts_on_the_wall_clock_of_its_start",
    "tests/test_graph.py::test_killing_the_estimator_stops_the_robot_and_fails_the_launch",
    "tests/test_graph.py::test_sigkill_of_the_recorder_leaves_a_recoverable_bag",
    "tests/test_graph.py::test_replay_into_a_fresh_estimator_reproduces_the_estimates",
    # lockstep, but it keeps both cores busy: not while a real-time test runs (beside them, it
    # once made the replayer's sends 7 ms late and test_replay's timing failed)
    "tests/test_graph.py::test_lockstep_is_the_same_run_while_both_cores_are_busy",
    "tests/test_hardware_mode.py",
    "tests/test_viewer.py",
)


def _real_time(nodeid: str) -> bool:
    return any(nodeid == entry or nodeid.startswith(entry + "::") for entry in REAL_TIME_TESTS)


def pytest_configure(config):
    """An entry of REAL_TIME_TESTS that names no test (one renamed) would send that test to the
    niced worker without a word."""
    here = os.path.dirname(os.path.abspath(__file__))
    stale = []
    for entry in REAL_TIME_TESTS:
        path, _, test = entry.partition("::")
        if not os.path.exists(os.path.join(here, path)) or (test and f"def {test}(" not in open(os.path.join(here, path)).read()):
            stale.append(entry)
    if stale:
        raise pytest.UsageError(f"conftest.py REAL_TIME_TESTS names no test: {', '.join(stale)}")


# The CPU goes to the real-time tests first, as a robot's computer gives it to its control loop:
# the other worker's tests (library, lockstep runs: timing changes nothing in their results) run
# at this niceness, the real-time ones at 0 (a graph's nodes, each a session of its own, get it on
# their autogroups too: supervisor.share_niceness). A stall of 0.33 s under the other worker's load once
# folded the robots of a real-time fault run (catching up at 0.5 m/s after a bridge kill). Only
# as root, who may lower a niceness again; elsewhere every test runs alike.
OTHER_TESTS_NICENESS = 10


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    if os.geteuid() == 0:  # before the test's fixtures: the processes they start inherit it
        os.setpriority(os.PRIO_PROCESS, 0, 0 if _real_time(item.nodeid) else OTHER_TESTS_NICENESS)


def pytest_xdist_make_scheduler(config, log):
    """Load scheduling with REAL_TIME_TESTS as one work unit (xdist's own loadgroup marks do not
    reach its scheduler under pytest 9: it rewrites a node id attribute pytest no longer reads),
    and the rest of a whole-graph test file as another (its graph runs are module fixtures: split
    over both workers, each would run them)."""
    if config.getvalue("dist") != "load":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class RealTimeTogether(LoadScopeScheduling):
        def _split_scope(self, nodeid):
            if _real_time(nodeid):
                return "real time"
            return nodeid.split("::")[0] if nodeid.startswith("tests/") else nodeid

    return RealTimeTogether(config, log)


class Spawned:
    def __init__(self, args, log_path, env):
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 (closed in stop)
        self.popen = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT, env=env)

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        with open(self.log_path) as f:
            return f.read()

    def wait(self, timeout):
        return self.popen.wait(timeout=timeout)

    def stop(self, sig=None):
        if self.popen.poll() is None:
            if sig is None:
                self.popen.terminate()
            else:
                self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        self._log.close()


@pytest.fixture
def spawn(tmp_path):
    """spawn("pkg.module", *args) runs `python -m pkg.module args` as its own process."""
    started = []

    def _spawn(module, *args, name=None):
        name = name or module.rsplit(".", 1)[-1]
        log = tmp_path / f"{name}.{len(started)}.log"
        proc = Spawned([sys.executable, "-u", "-m", module, *map(str, args)], log, os.environ.copy())
        started.append(proc)
        return proc

    yield _spawn
    for proc in reversed(started):
        proc.stop()


@pytest.fixture(scope="module")
def ros():
    """An rclpy node of the test's own, on the test domain."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node(f"test_{os.getpid()}")
    yield node
    node.destroy_node()
    rclpy.shutdown()


def _wait_for(predicate, timeout, interval=0.05, spin=None):
    import rclpy

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if spin is not None:
            rclpy.spin_once(spin, timeout_sec=interval)
        else:
            time.sleep(interval)
    return predicate()


@pytest.fixture
def wait_for():
    """wait_for(predicate, timeout, spin=node): poll until true (spinning the node meanwhile)."""
    return _wait_for


FOXGLOVE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "tests", "foxglove")


def _as_plain(value):
    """An rclpy message as the plain data Foxglove's reader returns (dicts, lists, numbers)."""
    if hasattr(value, "get_fields_and_field_types"):
        return {
            name: getattr(value, name)[0] if kind == "octet" else _as_plain(getattr(value, name))  # a `byte` is one number
            for name, kind in value.get_fields_and_field_types().items()
        }
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return [_as_plain(v) for v in (value.tolist() if hasattr(value, "tolist") else value)]
    if isinstance(value, bytes):
        return list(value)
    return value


@pytest.fixture(scope="session")
def foxglove_decode():
    """foxglove_decode(bag) decodes every message of an MCAP bag with Foxglove's own npm parsers
    (tests/foxglove, pinned in its package-lock.json, installed here on first use) and checks it
    against our reader: every topic decodes without error, as many messages as we wrote, and the
    first message of each topic equal, field by field, to what rclpy deserialises. Returns the
    per-topic summary."""
    import json
    import shutil

    from dmr_common.topics import message_class
    from rclpy.serialization import deserialize_message

    from dmr_bringup.bag import read_messages

    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("the Foxglove oracle needs Node.js 18+ and npm (Debian: apt install nodejs npm)")
    lock, installed = os.path.join(FOXGLOVE, "package-lock.json"), os.path.join(FOXGLOVE, "node_modules", ".package-lock.json")
    with open(os.path.join(FOXGLOVE, ".install.lock"), "w") as guard:  # xdist workers: one npm ci at a time
        fcntl.flock(guard, fcntl.LOCK_EX)
        if not os.path.exists(installed) or os.path.getmtime(installed) < os.path.getmtime(lock):
            subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=FOXGLOVE, check=True, timeout=600)

    def decode(bag):
        result = subprocess.run(["node", os.path.join(FOXGLOVE, "decode_bag.mjs"), str(bag)], capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stdout + result.stderr
        topics = json.loads(result.stdout)["topics"]
        ours, first = {}, {}
        for topic, type_name, data, _ in read_messages(bag):
            ours[topic] = ours.get(topic, 0) + 1
            first.setdefault(topic, (type_name, data))
        assert ours, f"{bag} holds no messages"
        for topic, n in ours.items():
            entry = topics[topic]
            assert entry["errors"] == 0, (topic, entry["error"])
            assert entry["count"] == n, (topic, entry["count"], n)
            type_name, data = first[topic]
            assert entry["first"] == _as_plain(deserialize_message(data, message_class(type_name))), topic
        return topics

    return decode
