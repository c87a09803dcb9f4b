"""The moving average of weights: the mean of the first iterates then exponential, a prefix, its state, its copy."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from unitracker.learn.average import WeightAverage


def two_layers() -> nn.Sequential:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4))  # BatchNorm: a non-float counter in the state


def step(module: nn.Module, k: int) -> None:
    with torch.no_grad():
        for parameter in module.parameters():
            parameter.add_(float(k))
    module[1].num_batches_tracked += 1


def test_the_first_iterates_are_averaged_plainly_then_exponentially_and_counters_copied():
    module = two_layers()
    average = WeightAverage(module, 0.75)  # a window of 4
    snapshots = []
    for k in range(1, 7):
        step(module, k)
        average.update(module)
        snapshots.append({name: value.clone() for name, value in module.state_dict().items()})
    expected = sum(snapshot["0.weight"] for snapshot in snapshots[:4]) / 4
    for snapshot in snapshots[4:]:
        expected = 0.75 * expected + 0.25 * snapshot["0.weight"]
    torch.testing.assert_close(average.weights["0.weight"], expected, rtol=0, atol=1e-6)
    assert average.count == 6 and average.weights["1.num_batches_tracked"] == 6


def test_a_prefix_averages_only_its_entries_and_the_copy_carries_the_rest_as_they_are():
    module = two_layers()
    average = WeightAverage(module, 0.5, prefix="0.")
    assert set(average.weights) == {"0.weight", "0.bias"}
    for k in (1, 2):
        step(module, k)
        average.update(module)
    copy = average.averaged_copy(module)
    assert torch.equal(copy.state_dict()["0.weight"], average.weights["0.weight"])
    assert not torch.equal(copy.state_dict()["0.weight"], module.state_dict()["0.weight"])
    assert torch.equal(copy.state_dict()["1.weight"], module.state_dict()["1.weight"])
    assert copy is not module and copy[0].weight.data_ptr() != module[0].weight.data_ptr()
    with pytest.raises(ValueError, match="no state-dict entry"):
        WeightAverage(module, 0.5, prefix="2.")


def test_state_round_trip_and_a_missing_state_starts_over_from_the_module():
    module = two_layers()
    average = WeightAverage(module, 0.5)
    for k in (1, 2, 3):
        step(module, k)
        average.update(module)
    restored = WeightAverage(two_layers(), 0.9)
    restored.load_state_dict(average.state_dict(), module)
    assert restored.count == 3 and restored.decay == 0.9  # the restoring average keeps its own decay
    for name, value in average.weights.items():
        assert torch.equal(restored.weights[name], value)
    restored.load_state_dict(None, module)
    assert restored.count == 0 and torch.equal(restored.weights["0.weight"], module.state_dict()["0.weight"])
    with pytest.raises(ValueError, match="other entries"):
        WeightAverage(module, 0.5, prefix="0.").load_state_dict(average.state_dict(), module)
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        WeightAverage(module, 1.0)
