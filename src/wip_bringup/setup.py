import os
from glob import glob

from setuptools import find_packages, setup

package_name = "wip_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        # The suite's parameter file (a link to the repository's config/wip.yaml), for the
        # launch file of an installed workspace; left out when the package is built alone.
        ("share/" + package_name + "/config",
         [f for f in glob("config/*.yaml") if os.path.exists(f)]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="WIP maintainers",
    maintainer_email="wip@example.com",
    description="Bring-up of the WIP closed loop over DDS: wip-bringup console script and a "
                "launch file.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wip-bringup = wip_bringup.bringup:main"
        ],
    },
)
