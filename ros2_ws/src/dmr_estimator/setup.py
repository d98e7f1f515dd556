from setuptools import find_packages, setup

package_name = "dmr_estimator"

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
    description="Particle-filter velocity estimator (Algorithm 1) and the estimator node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "estimator = dmr_estimator.estimator_node:main",
        ],
    },
)
