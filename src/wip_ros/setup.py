from setuptools import find_packages, setup

package_name = "wip_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["fastdds_discovery.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="WIP maintainers",
    maintainer_email="wip@example.com",
    description="Shared ROS 2 helpers of the WIP suite: topic contract, message conversions, "
                "parameter descriptors from wip_core.params.SPECS, diagnostics.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [

        ],
    },
)
