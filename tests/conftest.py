"""Shared fixtures: everything runs on Warp's CPU device."""

from __future__ import annotations

import pytest
import torch

DEVICE = "cpu"

# Learner tests train small networks on the CPU, where denormal floats (Adam's second moments) run ~50x slower.
torch.set_flush_denormal(True)


@pytest.fixture(scope="session")
def device() -> str:
    """The Warp device of the test suite."""
    import warp as wp

    wp.config.quiet = True
    wp.init()
    return DEVICE
