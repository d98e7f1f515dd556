from setuptools import find_packages, setup

package_name = "dmr_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="DMR maintainers",
    maintainer_email="maintainers@dmr.invalid",
    description=(
        "Reference trajectories, the SMC + robust saturation controller, baseline "
        "controllers, and the trajectory_planner and controller nodes."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "trajectory_planner = dmr_controller.planner_node:main",
            "controller = dmr_controller.controller_node:main",
        ],
    },
)
