"""Running observation normaliser: exact merged statistics, masking, clipping, eval freeze, state dict."""

from __future__ import annotations

import math

import numpy as np
import torch

from unitracker.learn import ObsNormalizer


def test_merged_statistics_equal_numpy_over_the_valid_rows():
    generator = torch.Generator().manual_seed(0)
    normalizer = ObsNormalizer(3, clip=None)
    kept = []
    for size, shift in ((50, 0.0), (7, 10.0), (200, -3.0)):
        batch = shift + 2.0 * torch.randn(size, 3, generator=generator)
        mask = torch.rand(size, generator=generator) > 0.3
        batch[~mask] = math.nan  # masked rows never count, NaN included
        normalizer.update(batch, mask=mask)
        kept.append(batch[mask].double().numpy())
    data = np.concatenate(kept)
    assert normalizer.count.item() == len(data)
    np.testing.assert_allclose(normalizer.mean_running.numpy(), data.mean(0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(normalizer.var_running.numpy(), data.var(0), rtol=1e-6)
    x = torch.tensor([[1.0, 2.0, 3.0]])
    expected = (x.double().numpy() - data.mean(0)) / np.sqrt(data.var(0) + normalizer.epsilon)
    np.testing.assert_allclose(normalizer(x).numpy(), expected, rtol=1e-5)


def test_empty_batch_and_eval_mode_leave_the_statistics_unchanged():
    normalizer = ObsNormalizer(2)
    normalizer.update(torch.tensor([[1.0, 2.0], [3.0, 6.0]]))
    state = {key: value.clone() for key, value in normalizer.state_dict().items()}
    normalizer.update(torch.full((4, 2), math.nan), mask=torch.zeros(4, dtype=torch.bool))
    normalizer.eval()
    normalizer.update(torch.full((4, 2), 100.0))
    for key, value in normalizer.state_dict().items():
        assert torch.equal(value, state[key]), key


def test_output_is_clipped_and_state_dict_round_trips():
    normalizer = ObsNormalizer(2, clip=5.0)
    normalizer.update(torch.tensor([[0.0, 0.0], [2.0, 2.0]]))  # mean 1, var 1
    assert set(normalizer.state_dict()) == {"count", "mean_running", "var_running"}
    assert torch.equal(normalizer(torch.tensor([[100.0, -100.0]])), torch.tensor([[5.0, -5.0]]))
    restored = ObsNormalizer(2, clip=5.0)
    restored.load_state_dict(normalizer.state_dict())
    x = torch.tensor([[0.5, 3.0]])
    assert torch.equal(restored(x), normalizer(x))  # the float32 forward buffers follow the loaded statistics
    assert restored.count.item() == 2
