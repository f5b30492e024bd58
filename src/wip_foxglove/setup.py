from setuptools import find_packages, setup

package_name = "wip_foxglove"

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
    description="Foxglove WebSocket server: the suite's topics live (ros2msg/cdr, as DDS "
                "delivered them) and the nodes' parameters, without a ROS install.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wip-foxglove = wip_foxglove.cli:main"
        ],
    },
)
