from setuptools import find_packages, setup

package_name = "dmr_dynamics"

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
    description=("DMR dynamics model (M, V, B, A, J, reduced dynamics (9)), plant integrator and mocap measurement model: pure math."),
    license="Apache-2.0",
)
