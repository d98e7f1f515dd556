"""What the launch gives every DMR process: Fast DDS reads the shipped profile; the estimator's kernel as the scenario asks."""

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


def test_a_launched_estimator_uses_numbas_kernel_only_when_its_scenario_asks():
    from dmr_bringup.run_config import node_parameters
    from dmr_bringup.scenario import load_scenario
    from dmr_estimator.particle_filter import PFConfig

    scenario = load_scenario("trial1_sinusoid")
    assert PFConfig().compiled  # the library's default is the kernel; the graph's is not (run_config)
    for asked, expected in (({}, False), ({"compiled": True}, True), ({"compiled": False}, False)):
        params = node_parameters(scenario.with_(estimator_params=asked), fast=False, port="/tmp/unused", bag=None)
        assert params["estimator"]["pf.compiled"] is expected, asked
