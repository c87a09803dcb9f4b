"""The per-iteration console line: the rsl_rl fields from a training iteration's scalars."""

from __future__ import annotations

import math

from unitracker.learn.console import iteration_line, print_line


def test_iteration_line_holds_the_fields_it_finds():
    scalars = {"perf/samples_per_s": 61234.0, "ppo/reward_mean": 0.41234, "ppo/episode_length_mean": 187.26,
               "ppo/loss_surrogate": -0.00421, "ppo/loss_value": 0.01134, "ppo/kl": 0.01, "reward/keypoint": 0.3}
    line = iteration_line(120, 3000, scalars, learner="ppo", seconds=1.634)
    assert line == ("it 120/3000 | 61.2k samples/s | 1.63 s | reward 0.4123 | episode 187.3 steps | "
                    "loss surrogate -0.00421 value 0.01134")
    sparse = iteration_line(1, 2, {"dagger/loss_action": 0.5, "dagger/episode_length_mean": math.nan},
                            learner="dagger", seconds=0.5)
    assert sparse == "it 1/2 | 0.50 s | episode - steps | loss action 0.5"


def test_print_line_prints_on_the_main_process_only(capsys):
    print_line("a line", enabled=True)
    print_line("another", enabled=False)
    assert capsys.readouterr().out == "a line\n"
