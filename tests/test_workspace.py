"""The workspace builds as ROS 2 packages, the code is lint-clean, and ./dmr dispatches."""

import ast
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.name for p in (REPO / "ros2_ws/src").iterdir() if (p / "package.xml").is_file())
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
    assert (REPO / "ros2_ws/src" / package / "resource" / package).is_file()


ROS_PACKAGES = {"rclpy", "builtin_interfaces", "rcl_interfaces", "launch", "launch_ros", "ament_index_python"}
PYTHON_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml", "serial": "python3-serial"}


def imported_packages(package: str) -> set[str]:
    """Top-level names a package's own code imports (not its tests or benchmarks), anywhere in a file."""
    names = set()
    root = REPO / "ros2_ws/src" / package
    for path in [*(root / package).rglob("*.py"), *(root / "launch").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split(".")[0])
    return names - {package}


def named_message_packages(package: str) -> set[str]:
    """Message packages a package loads by a type's name: every topic's in dmr_common.topics (its
    message_class and dmr_common.cdr import them; the nodes reach them through these)."""
    if package != "dmr_common":
        return set()
    from dmr_common import topics

    return {t.type.split("/")[0] for t in vars(topics).values() if isinstance(t, topics.Topic)}


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_what_the_code_imports(package):
    root = ET.parse(REPO / "ros2_ws/src" / package / "package.xml").getroot()
    declared = {e.text for e in root.findall("exec_depend")}
    used = {
        PYTHON_KEYS.get(n, n)
        for n in imported_packages(package) | named_message_packages(package)
        if n in PACKAGES or n in ROS_PACKAGES or n.endswith("_msgs") or n in PYTHON_KEYS
    }
    assert declared == used, f"missing from package.xml: {sorted(used - declared)}; declared, not imported: {sorted(declared - used)}"


def test_workspace_dependencies_point_one_way():
    """No cycle among the workspace packages: the common helpers and the model at the bottom."""
    deps = {p: imported_packages(p) & set(PACKAGES) for p in PACKAGES}
    order = []
    while deps:
        ready = sorted(p for p, d in deps.items() if d <= set(order))
        assert ready, f"import cycle among {sorted(deps)}: {deps}"
        order += ready
        for p in ready:
            del deps[p]
    assert order[:2] == ["dmr_common", "dmr_dynamics"] and order[-1] == "dmr_bringup", order
    assert not imported_packages("dmr_dynamics") & {"rclpy", *PACKAGES}, "the model is pure math"


def test_console_scripts_are_the_graph_nodes():
    from dmr_bringup.graph import NODES

    for spec in NODES:
        setup_py = (REPO / "ros2_ws/src" / spec.package / "setup.py").read_text()
        assert f'"{spec.executable} = {spec.module}:main"' in setup_py, spec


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


@pytest.mark.skipif(os.geteuid() != 0, reason="only root may give a real-time test its niceness back")
def test_tests_that_are_not_real_time_run_niced_and_their_children_too():
    """conftest.py gives the CPU to the real-time tests first; this file is not one of them."""
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpriority(os.PRIO_PROCESS, 0))"], capture_output=True, text=True)
    assert int(child.stdout) == os.getpriority(os.PRIO_PROCESS, 0) > 0
