from setuptools import find_packages, setup

package_name = "wip_core"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "pyyaml", "numba"],
    zip_safe=True,
    maintainer="WIP maintainers",
    maintainer_email="wip@example.com",
    description="ROS-free core of the wheeled-inverted-pendulum suite",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wip-simulate = wip_core.harness.simulate:main",
        ],
    },
)
