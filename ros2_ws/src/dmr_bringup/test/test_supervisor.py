"""The environment the supervisor gives every DMR process: Fast DDS reads the shipped profile;
its lines come out whole; a niced launcher's nodes stay niced."""

import subprocess
import sys
from pathlib import Path

import pytest

from dmr_bringup.supervisor import FASTDDS_PROFILE, ros_environment

_PARTICIPANT = "import rclpy; rclpy.init(); rclpy.create_node('dmr_profile_check').destroy_node(); rclpy.shutdown()"


def _participant_errors(profile) -> str:
    """What Fast DDS prints (on stdout, as its log does) while a process creates a node with
    `profile` as its defaults."""
    env = {**ros_environment(None), "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)}
    done = subprocess.run([sys.executable, "-c", _PARTICIPANT], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout + done.stderr


def test_fast_dds_loads_the_shipped_profile_and_would_say_so_if_it_could_not(tmp_path):
    assert "XMLPARSER" not in _participant_errors(FASTDDS_PROFILE)
    broken = tmp_path / "broken.xml"
    broken.write_text(FASTDDS_PROFILE.read_text().replace("</profiles>", ""))
    assert "XMLPARSER" in _participant_errors(broken)  # the check above can fail: Fast DDS reads that file


def test_the_callers_own_profile_wins(monkeypatch, tmp_path):
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(tmp_path / "lab.xml"))
    assert ros_environment(None)["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(tmp_path / "lab.xml")
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE")
    assert ros_environment(None)["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(FASTDDS_PROFILE)


_TALKER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init(); node = rclpy.create_node("dmr_transport_" + sys.argv[1])
heard = []
if sys.argv[1] == "talker":
    pub = node.create_publisher(String, "/dmr_transport_check", 10)
else:
    node.create_subscription(String, "/dmr_transport_check", heard.append, 10)
end = time.monotonic() + 20.0
while time.monotonic() < end and not heard:
    if sys.argv[1] == "talker":
        pub.publish(String(data="hello"))
    rclpy.spin_once(node, timeout_sec=0.05)
shm = sorted({line.split()[-1] for line in open("/proc/self/maps") if "/dev/shm/fastrtps" in line})
print("heard" if heard else "deaf", *shm)
"""


def _talk(env) -> tuple[str, list[str]]:
    """A talker and a listener process on `env`: whether the listener heard it, and the Fast DDS
    shared-memory segments the listener had mapped by then."""
    talker = subprocess.Popen([sys.executable, "-c", _TALKER, "talker"], env=env, stdout=subprocess.DEVNULL)
    try:
        done = subprocess.run([sys.executable, "-c", _TALKER, "listener"], env=env, capture_output=True, text=True, timeout=60)
    finally:
        talker.kill()
        talker.wait()
    assert done.returncode == 0, done.stderr
    word, *segments = done.stdout.split()
    return word, segments


def test_the_graph_talks_over_udp_and_maps_no_shared_memory(tmp_path):
    """A killed process that holds a lock of its shared-memory port stalls every writer to it:
    the graph's processes must not use Fast DDS's shared memory, and still hear each other."""
    heard, segments = _talk(ros_environment(None))
    assert heard == "heard" and segments == []
    # the check sees shared memory where it is used: rmw_fastrtps' LOCALHOST range over a profile
    # (a copy of DMR's: under another name it is the caller's own, and keeps the caller's range)
    lab = tmp_path / "lab.xml"
    lab.write_text(FASTDDS_PROFILE.read_text())
    env = {**ros_environment(None), "FASTRTPS_DEFAULT_PROFILES_FILE": str(lab), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    heard, segments = _talk(env)
    assert heard == "heard" and any("fastrtps_port" in s for s in segments)


_WRITERS = """
import sys, threading
from dmr_bringup.supervisor import say
def printed(line):
    print(line, flush=True)
def writer(k):
    for i in range(5000):
        {write}(f"[{{k}}] line {{i}} " + "x" * 40)
threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
[t.start() for t in threads]
[t.join() for t in threads]
"""


def _broken_lines(write: str) -> list:
    """Lines of four threads writing at once into a pipe, as the launcher's output pumps and its
    own lines do, that are not one writer's whole line."""
    done = subprocess.run([sys.executable, "-c", _WRITERS.format(write=write)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) >= 20000
    return [line for line in lines if line.count("[") != 1 or not line.endswith("x" * 40)]


def test_the_launchers_lines_come_out_whole_from_many_threads():
    assert not _broken_lines("say")
    assert _broken_lines("printed")  # what it replaced: print() writes a line and its newline apart


_NICED_CHILD = """
import os, subprocess, sys
from dmr_bringup.supervisor import share_niceness
os.nice(3)  # a niced launcher (the test worker may be niced already)
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"], start_new_session=True)
try:
    if {share}:
        share_niceness(child.pid)
    print(os.getpriority(os.PRIO_PROCESS, 0), open(f"/proc/{{child.pid}}/autogroup").read().split()[-1])
finally:
    child.kill()
"""


AUTOGROUP = Path("/proc/sys/kernel/sched_autogroup_enabled")


@pytest.mark.skipif(
    not AUTOGROUP.exists() or AUTOGROUP.read_text().strip() != "1",
    reason="the kernel groups no processes by session here",
)
def test_a_niced_launchers_node_in_a_session_of_its_own_stays_niced():
    """A node starts in a session of its own, so an autogroup of its own, whose niceness is 0
    whatever the process's: the CPU goes to groups first. share_niceness gives the group the
    launcher's; without it, the group's is 0."""
    seen = {}
    for share in (True, False):
        done = subprocess.run([sys.executable, "-c", _NICED_CHILD.format(share=share)], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        seen[share] = done.stdout.split()
    (launcher, shared), (_, alone) = seen[True], seen[False]
    assert int(launcher) >= 3 and shared == launcher and alone == "0", seen
