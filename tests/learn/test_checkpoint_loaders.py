"""The checkpoint readers of the evaluator and the exporter, on the shipped checkpoints."""

from pathlib import Path

import pytest
import torch

from unitracker.env import EnvConfig
from unitracker.learn.checkpoint import checkpoint_kind, load_deployable, load_student

CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"
LAYOUT = EnvConfig().obs_layout


def test_deployable_student_acts_as_the_student_loader():
    obs = torch.randn(4, LAYOUT.student_size, generator=torch.Generator().manual_seed(0))
    deployable = load_deployable(CHECKPOINTS / "student.pt", LAYOUT, "cpu")
    assert torch.equal(deployable(obs), load_student(CHECKPOINTS / "student.pt", LAYOUT, "cpu")(obs))


def test_teacher_is_not_deployable():
    assert checkpoint_kind(CHECKPOINTS / "teacher.pt") == "teacher"
    assert checkpoint_kind(CHECKPOINTS / "student.pt") == "student"
    with pytest.raises(ValueError, match="oracle observation"):
        load_deployable(CHECKPOINTS / "teacher.pt", LAYOUT, "cpu")
