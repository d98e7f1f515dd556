"""Test-wide set-up: every test session talks ROS on its own domain, on loopback only.

Graph tests start real node processes; `spawn` starts one and kills it at teardown, `ros`
gives the test its own rclpy node on the same domain.
"""

import os
import subprocess
import sys
import time

import pytest

# Before anything imports rclpy: a domain of our own (so parallel runs and other launches on
# this machine cannot hear us) and discovery limited to this host.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")


class Spawned:
    def __init__(self, args, log_path, env):
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 (closed in stop)
        self.popen = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT, env=env)

    def output(self) -> str:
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
