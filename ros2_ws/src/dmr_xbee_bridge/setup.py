from setuptools import find_packages, setup

package_name = "dmr_xbee_bridge"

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
    description=("XBee API-frame serial protocol, torque-to-voltage motor map, the xbee_bridge node and the robot-side link emulator."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "xbee_bridge = dmr_xbee_bridge.bridge_node:main",
            "dmr_robot_emulator = dmr_xbee_bridge.robot_emulator:main",
        ],
    },
)
