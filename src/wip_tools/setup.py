from setuptools import find_packages, setup

package_name = "wip_tools"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "matplotlib", "pillow", "numba",
                      "rosbags"],
    zip_safe=True,
    maintainer="WIP maintainers",
    maintainer_email="wip@example.com",
    description="Recording, replay, dwell analysis, animation and Monte Carlo of WIP runs",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wip-record = wip_tools.record:main",
            "wip-play = wip_tools.play:main",
            "wip-bag-recover = wip_tools.recover:main",
            "wip-bag-info = wip_tools.baginfo:main",
            "wip-analyze = wip_tools.analyze:main",
            "wip-plot = wip_tools.plot:main",
            "wip-animate = wip_tools.animate:main",
            "wip-montecarlo = wip_tools.montecarlo_cli:main",
            "wip-compile = wip_tools.compile:main",
        ],
    },
)
