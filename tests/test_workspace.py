"""The workspace builds as ROS 2 packages, the code is lint-clean, and ./dmr dispatches."""

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ["dmr_bringup", "dmr_controller", "dmr_dynamics", "dmr_estimator", "dmr_xbee_bridge"]
BIN = Path(sys.executable).parent


def test_colcon_builds_all_packages(tmp_path):
    colcon = shutil.which("colcon", path=str(BIN)) or shutil.which("colcon")
    assert colcon, "colcon is a test requirement (colcon-common-extensions)"
    result = subprocess.run(
        [
            colcon,
            "--log-base",
            str(tmp_path / "log"),
            "build",
            "--base-paths",
            str(REPO / "ros2_ws/src"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
            "--event-handlers",
            "console_direct-",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"},
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert f"{len(PACKAGES)} packages finished" in result.stdout + result.stderr
    for package in PACKAGES:
        share = tmp_path / "install" / package / "share"
        assert (share / "ament_index/resource_index/packages" / package).is_file()
        assert (share / package / "package.xml").is_file()


@pytest.mark.parametrize("package", PACKAGES)
def test_package_manifest(package):
    root = ET.parse(REPO / "ros2_ws/src" / package / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == package
    assert root.find("export/build_type").text == "ament_python"
    assert root.findall("exec_depend"), "dependencies are declared"
    assert (REPO / "ros2_ws/src" / package / "resource" / package).is_file()


def test_ruff_clean():
    result = subprocess.run([str(BIN / "ruff"), "check", "--output-format", "concise", str(REPO)], capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, result.stdout + result.stderr


def test_dmr_entry_point_dispatches():
    result = subprocess.run([str(REPO / "dmr"), "--help"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    for command in ("bench", "launch", "test"):
        assert command in result.stdout
    bad = subprocess.run([str(REPO / "dmr"), "bench", "nothing"], capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0 and "invalid choice" in bad.stderr
