"""train/ablate.py end to end at a tiny size on the CPU: two values trained side by side from the shipped teacher,
each evaluated, the table written; a second call resumes each run from its checkpoint."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch

from unitracker.learn.checkpoint import read_checkpoint

REPO = Path(__file__).resolve().parents[2]
TINY_STUDENT = ["--teacher", str(REPO / "checkpoints" / "teacher.pt"), "--env-count", "2", "--eval-every", "0",
                "--dagger.steps-per-env", "4", "--dagger.epoch-count", "1", "--dagger.mini-batch-count", "1",
                "--cvae.encoder-hidden-dims", "16", "--cvae.prior-hidden-dims", "16",
                "--cvae.decoder-hidden-dims", "16", "--mlp.hidden-dims", "16", "--dagger.ema-decay", "0.5"]


def tiny_student(iterations: int) -> list[str]:
    """The tiny student's flags, trained to ``iterations``."""
    return [*TINY_STUDENT, "--iterations", str(iterations)]


@pytest.fixture(scope="module")
def ablate(train_script):
    return train_script("ablate")


def test_split_argv_forwards_what_follows_the_double_dash(ablate):
    assert ablate.split_argv(["arch", "--parallel", "--", "--env-count", "8"]) == (["arch", "--parallel"],
                                                                                  ["--env-count", "8"])
    assert ablate.split_argv(["kl"]) == (["kl"], [])


def test_sweeps_are_the_papers_ablations(ablate):
    assert ablate.SWEEPS["latent"] == ("--cvae.latent-dim", ("32", "64", "128", "256"))
    assert ablate.SWEEPS["future"] == ("--future-count", ("1", "5", "10", "20"))
    assert ablate.SWEEPS["kl"] == ("--cvae.kl-weight", ("1", "0.1", "0.01", "0.001"))


def test_arch_sweep_trains_evaluates_tabulates_and_resumes(ablate, tmp_path, capsys):
    args = ablate.Args(sweep="arch", device="cpu", parallel=True, splits=("train",), noise_levels=(0,),
                       env_count=2, seed_count=1, families=("idle_sway",), runs_dir=tmp_path / "runs",
                       out_dir=tmp_path / "out")
    rows = ablate.main(args, tiny_student(1))
    assert [(r["value"], r["noise_level"]) for r in rows] == [("cvae", 0), ("mlp", 0)]
    for row in rows:
        assert row["iterations"] == 1 and row["clips"] == 1 and 0.0 <= row["success_rate"] <= 1.0
        assert row["mpkpe_mm"] > 0.0
        assert row["loss_action"] > 0.0 and row["rollout_action_error"] > 0.0
    # The training logs' diagnostics: the CVAE logs its encoder's residual, the MLP has none (and a KL of zero).
    assert rows[0]["kl"] >= 0.0 and rows[0]["residual_rms"] > 0.0
    assert rows[1]["kl"] == 0.0 and rows[1]["residual_rms"] is None
    assert ablate.log_means(tmp_path, 20) == dict.fromkeys(("loss_action", "rollout_action_error", "kl",
                                                             "residual_rms"))
    for value in ("cvae", "mlp"):
        config = json.loads((tmp_path / "runs" / "arch" / value / "config.json").read_text())
        assert config["args"]["arch"] == value and config["args"]["run"]["env_count"] == 2
    with open(tmp_path / "out" / "arch" / "results.csv", newline="") as file:
        assert len(list(csv.DictReader(file))) == 2
    table = (tmp_path / "out" / "arch" / "table.md").read_text().splitlines()
    assert "| mlp | 1 |" in table[-1] and table[3] == "|" + "---|" * 13
    assert {len(line.split("|")) for line in table[2:]} == {15}
    # Per evaluation group: idle sway is a static family, so each value has one row, of its one clip.
    with open(tmp_path / "out" / "arch" / "groups.csv", newline="") as file:
        groups = list(csv.DictReader(file))
    assert [(g["value"], g["group"], g["clips"]) for g in groups] == [("cvae", "procedural static", "1"),
                                                                       ("mlp", "procedural static", "1")]
    assert "| cvae | train | 0 | procedural static | 1 |" in (tmp_path / "out" / "arch" / "groups.md").read_text()
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["sweep"] == "arch"

    # Called again with more iterations, each value continues from its checkpoint; scored at another noise level.
    rows = ablate.main(ablate.Args(**{**vars(args), "noise_levels": (2,), "parallel": False}), tiny_student(2))
    assert [(r["value"], r["iterations"], r["noise_level"]) for r in rows] == [("cvae", 2, 2), ("mlp", 2, 2)]
    assert "resumed" in (tmp_path / "runs" / "arch" / "mlp" / "train.log").read_text()

    # --eval-only scores the checkpoints as they stand: nothing trains, the iterations come from the checkpoints.
    log = (tmp_path / "runs" / "arch" / "cvae" / "train.log").read_text()
    rows = ablate.main(ablate.Args(**{**vars(args), "noise_levels": (1,), "eval_only": True}), ["--iterations", "9"])
    assert [(r["value"], r["iterations"], r["noise_level"], r["train_wall_s"]) for r in rows] == [
        ("cvae", 2, 1, None), ("mlp", 2, 1, None)]
    assert (tmp_path / "runs" / "arch" / "cvae" / "train.log").read_text() == log
    assert "| cvae | 2 | – | train | 1 |" in (tmp_path / "out" / "arch" / "table.md").read_text()

    # --train-only continues each run and scores nothing; --ema then scores the moving average of its weights (the
    # mean of its three iterates, not its last weights), shipped beside the checkpoint.
    tabled = (tmp_path / "out" / "arch" / "table.md").read_text()
    assert ablate.main(ablate.Args(**{**vars(args), "train_only": True}), tiny_student(3)) == []
    assert (tmp_path / "out" / "arch" / "table.md").read_text() == tabled
    rows = ablate.main(ablate.Args(**{**vars(args), "eval_only": True, "ema": True}), [])
    assert [(r["value"], r["iterations"]) for r in rows] == [("cvae", 3), ("mlp", 3)]
    assert "moving averages" in (tmp_path / "out" / "arch" / "table.md").read_text()
    for value in ("cvae", "mlp"):
        run = tmp_path / "runs" / "arch" / value
        last = read_checkpoint(run / "checkpoint.pt")["learner"]["network"]
        average = read_checkpoint(run / "ema.pt")["learner"]["network"]
        assert any(not torch.equal(last[name], average[name]) for name in average)


def test_a_failing_run_is_reported_with_its_log(ablate, tmp_path):
    args = ablate.Args(sweep="latent", values=("8",), device="cpu", seed_count=1, families=("idle_sway",),
                       runs_dir=tmp_path / "runs", out_dir=tmp_path / "out")
    with pytest.raises(RuntimeError, match="exited with"):
        ablate.main(args, ["--teacher", str(tmp_path / "missing.pt"), "--env-count", "2", "--iterations", "1"])
