from setuptools import find_packages, setup

package_name = "wip_observer_node"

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
    maintainer="WIP maintainers",
    maintainer_email="wip@example.com",
    description="Observer node: pairs IMU and encoder readings, rejects bad ones, runs the "
                "wip_core observer and publishes the estimate.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wip-observer = wip_observer_node.cli:main"
        ],
    },
)
