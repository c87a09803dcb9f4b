"""Shared fixtures: everything runs on Warp's CPU device."""

from __future__ import annotations

import pytest

DEVICE = "cpu"


@pytest.fixture(scope="session")
def device() -> str:
    """The Warp device of the test suite."""
    import warp as wp

    wp.config.quiet = True
    wp.init()
    return DEVICE
