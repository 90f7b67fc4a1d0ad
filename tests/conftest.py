"""Figures the parts build in a test are closed after it (a run's results hold them); the
longest files are collected first."""

import pytest


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import sys
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")


# The files of the longest end-to-end runs, collected first: under pytest-xdist (one worker
# per core, a file per worker) they start at once, so the workers end together, not with
# one of them alone on the last long file (make test: about a minute less on two cores).
FIRST = ("test_robotarium210.py", "test_benchmarks.py", "test_reliability.py")


def pytest_collection_modifyitems(items):
    def rank(item):
        name = item.path.name
        return FIRST.index(name) if name in FIRST else len(FIRST)
    items.sort(key=rank)               # stable: the order within each file is kept
