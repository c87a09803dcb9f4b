"""Helpers shared by the training scripts."""

import pytest

from unitracker.learn.runs import spread_indices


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
