import os

import pytest

from wip_core import params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "wip.yaml")


@pytest.fixture
def paper():
    """Return the paper's parameters, from the project's parameter file."""
    return params.load(CONFIG)


# Modules whose tests all run realtime loops or time wall-clock behaviour: run alone, so that
# the other tests' load cannot change what they measure (the others run three at a time). In
# modules that mix, such a test carries @pytest.mark.serial itself.
SERIAL = {"test_lifecycle.py", "test_real_sensors.py", "test_ros_faults.py",
          "test_ros_spin.py", "test_scheduling.py", "test_foxglove_live.py"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in SERIAL:
            item.add_marker(pytest.mark.serial)
    # The longest tests first: a worker that drew one last would hold the parallel part up.
    items.sort(key=lambda item: item.get_closest_marker("long") is None)


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "serial: the test's assertions depend on wall-clock timing (realtime "
        "deadlines, watchdogs, rates): ./run-tests.sh runs it alone, after the others")
    config.addinivalue_line(
        "markers", "long: a test of a minute or more (a cold compile): started first")
    if os.environ.get("PYTEST_XDIST_WORKER") and os.environ.get("WIP_IN_NETNS") == "1":
        private_network()


def private_network() -> None:
    """Move this xdist worker into a network namespace of its own, only loopback up.

    Each worker's DDS participants (its own and its subprocesses') then cannot meet the other
    worker's, whatever ROS_DOMAIN_ID the tests pick. unshare(2) moves the calling thread:
    the main thread, which makes every later thread and subprocess.
    """
    import ctypes
    import subprocess
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(0x40000000) != 0:       # CLONE_NEWNET
        raise pytest.UsageError("conftest: a worker's private network namespace failed: "
                                + os.strerror(ctypes.get_errno()))
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
