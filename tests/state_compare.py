"""``assert_states_equal``: bitwise equality of nested training states (the resume tests of every stage)."""

from __future__ import annotations

import math

import torch


def assert_states_equal(a, b, where: str = "state") -> None:
    """Assert that ``a`` and ``b`` are equal to the bit: tensors (dtype included), NumPy arrays, dicts (same
    keys), lists and tuples (same length), and plain values, a NaN equal to a NaN. ``where`` names the entry
    that differs."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            assert_states_equal(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_states_equal(x, y, f"{where}[{i}]")
    elif hasattr(a, "shape"):  # NumPy arrays of the env state
        assert a.shape == b.shape and a.dtype == b.dtype and (a == b).all(), where
    else:
        assert a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)), where
