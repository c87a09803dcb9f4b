"""Helpers shared by the training scripts."""

import pytest
import torch

from unitracker.learn.runs import spread_indices, start_process


@pytest.mark.parametrize("total, count", [(240, 64), (60, 64), (10, 3), (7, 7), (1, 1)])
def test_spread_indices_are_distinct_ordered_and_cover_the_range(total, count):
    indices = spread_indices(total, count)
    assert len(indices) == min(total, count)
    assert indices == sorted(set(indices))
    assert indices[0] == 0 and indices[-1] < total
    # Evenly spread: no gap between neighbours (or after the last) exceeds the even gap, rounded up.
    gaps = [b - a for a, b in zip(indices, indices[1:] + [total])]
    assert max(gaps) <= -(-total // len(indices))


def test_spread_indices_reach_every_family_of_a_family_sorted_library():
    families = [f"family{f}" for f in range(12) for _ in range(20)]  # 240 clips, 20 per family, sorted by family
    assert {families[i] for i in spread_indices(len(families), 64)} == set(families)


@pytest.mark.parametrize("tf32", [True, False])
def test_start_process_sets_the_matmul_precision_and_runs_alone(tf32, monkeypatch):
    for name in ("WORLD_SIZE", "RANK", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    saved = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    try:
        context = start_process("cpu", tf32=tf32)
        assert torch.backends.cuda.matmul.allow_tf32 is tf32 and torch.backends.cudnn.allow_tf32 is tf32
        assert context.world_size == 1 and context.device.type == "cpu"
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved
