"""Fixtures shared by several test modules."""

import pytest


@pytest.fixture(scope="module")
def no_data(tmp_path_factory):
    """The built-in hand and objects whether or not the reference data is there (an empty data folder hides it)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_DATA", str(tmp_path_factory.mktemp("no_data")))
        yield
