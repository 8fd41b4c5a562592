"""Fixtures shared by the end-to-end tests: one real pair per test module."""

import pytest

from .pair import Pair


@pytest.fixture(scope="module")
def pair():
    """A running pair (paper Case 1, inverse law, real time) for the module."""
    p = Pair().start()
    try:
        yield p
    finally:
        p.stop()


@pytest.fixture(scope="module")
def ground(pair):
    """A pymavlink connection on the pair's ground-station link."""
    conn = pair.connect()
    yield conn
    conn.close()
