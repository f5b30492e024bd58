import os

import pytest

from wip_core import params as P

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "wip.yaml")


@pytest.fixture
def paper():
    """Return the paper's parameters, from the project's parameter file."""
    return P.load(CONFIG)
