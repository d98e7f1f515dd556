"""The environment the supervisor gives every DMR process: Fast DDS reads the shipped profile."""

import subprocess
import sys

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
