from glob import glob

from setuptools import find_packages, setup

package_name = "dmr_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "dmr_bringup/fastdds_profile.xml"]),
        ("share/" + package_name + "/scenarios", glob("dmr_bringup/scenarios/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/layouts", glob("dmr_bringup/layouts/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="DMR maintainers",
    maintainer_email="maintainers@dmr.invalid",
    description=(
        "The DMR graph: its description, launcher and CLI, scenarios, the simulation nodes dmr_sim and vicon_sim, "
        "MCAP recorder, replay, reports and benchmarks."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder = dmr_bringup.recorder:main",
            "dmr_sim = dmr_bringup.sim_node:main",
            "vicon_sim = dmr_bringup.vicon_sim_node:main",
            "viewer = dmr_bringup.viewer_node:main",
            "dmr = dmr_bringup.cli:main",
        ],
    },
)
