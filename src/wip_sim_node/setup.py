from setuptools import find_packages, setup

package_name = "wip_sim_node"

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
    description="Plant node: the soft-surface WIP simulated by wip_core, publishing IMU, wheel "
                "encoder, true state and /clock, applying the effort command.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wip-plant = wip_sim_node.cli:main"
        ],
    },
)
