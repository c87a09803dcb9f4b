"""The stage-1 penalty curriculum."""

import math

from unitracker.learn.curriculum import Curriculum


def test_scale_grows_on_long_episodes_decays_on_short_ones_and_stays_in_bounds():
    c = Curriculum(start=0.1, growth=1.5, decay=0.5, length_threshold=100.0)
    assert c.next_scale(0.2, 150.0) == 0.2 * 1.5
    assert c.next_scale(0.8, 150.0) == 1.0  # capped at full scale
    assert c.next_scale(0.4, 40.0) == 0.2
    assert c.next_scale(0.15, 40.0) == 0.1  # floored at the start
    assert c.next_scale(0.4, 75.0) == 0.4  # between half the threshold and the threshold: unchanged


def test_no_finished_episode_counts_as_long():
    assert Curriculum().next_scale(0.5, math.nan) == 0.5 * Curriculum().growth
