"""pytest plugin of the golden-image harness: the ``--update-golden`` option, and each test's
temporary folder for the actual and diff images of failed comparisons.

Register it in ``conftest.py``: ``pytest_plugins = ["viewer.pytest_plugin"]``.
"""

import re

import pytest

from . import testing


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true", default=False,
                     help="write the golden images of viewer.testing.assert_matches_golden instead of comparing")


def pytest_configure(config):
    testing._update_goldens = bool(config.getoption("--update-golden"))


def pytest_unconfigure(config):
    testing._update_goldens = False


@pytest.fixture(autouse=True)
def _golden_output_dir(request, tmp_path_factory):
    """Point failed comparisons at a folder of this test's own, made only when needed."""
    name = re.sub(r"[^A-Za-z0-9_-]", "_", request.node.name)[:40]
    made = []

    def factory():
        if not made:
            made.append(tmp_path_factory.mktemp(f"golden-{name}"))
        return made[0]

    testing._output_dir_factory = factory
    yield
    testing._output_dir_factory = None
