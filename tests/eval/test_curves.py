"""Learning curves: scalars read back from TensorBoard logs as written, and a figure of the panels present."""

from __future__ import annotations

import math

import pytest

from unitracker.eval.curves import finite_series, plot_curves, read_scalars


def test_scalars_round_trip_and_a_resumed_step_keeps_its_last_value(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    first = SummaryWriter(tmp_path / "tensorboard", filename_suffix=".a")
    for step in range(1, 4):
        first.add_scalar("ppo/episode_length_mean", 10.0 * step, step)
    first.add_scalar("ppo/episode_length_mean", math.nan, 4)
    first.close()
    second = SummaryWriter(tmp_path / "tensorboard", filename_suffix=".b")  # a resume from iteration 2
    second.add_scalar("ppo/episode_length_mean", 99.0, 3)
    second.add_scalar("eval/success_rate", 0.5, 3)
    second.close()

    series = read_scalars(tmp_path)
    assert series["ppo/episode_length_mean"][1] == 10.0 and series["ppo/episode_length_mean"][3] == 99.0
    assert finite_series(series["ppo/episode_length_mean"]) == ([1, 2, 3], [10.0, 20.0, 99.0])
    assert set(read_scalars(tmp_path, ("eval/success_rate",))) == {"eval/success_rate"}

    path = plot_curves(tmp_path / "curves.png", series, "run", smooth=2)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no finite values"):
        plot_curves(tmp_path / "none.png", series, "run", panels=(("missing/tag", "missing"),))


def test_a_run_without_logs_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="no TensorBoard logs"):
        read_scalars(tmp_path)
