"""train/teacher.py under torchrun with two gloo processes on the CPU: ranks stay in lockstep."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from scripts import run_train
from unitracker.learn.checkpoint import load_checkpoint, read_checkpoint

TINY = ["--device", "cpu", "--env-count", "4", "--iterations", "2", "--eval-every", "0", "--seed-count", "2",
        "--save-every", "1000", "--ppo.steps-per-env", "8", "--ppo.mini-batch-count", "2", "--ppo.epoch-count", "2",
        "--model.actor-hidden-dims", "32", "--model.critic-hidden-dims", "32"]


def test_two_gloo_ranks_train_identical_networks_on_different_envs(tmp_path):
    """Run 2 iterations on 2 ranks: both end with bitwise equal networks (averaged gradients from one broadcast
    initialisation) while their envs, seeded per rank, differ."""
    run_train("teacher.py", *TINY, "--run-dir", str(tmp_path), processes=2, timeout=600)
    rank0, rank1 = (_load(tmp_path / name) for name in ("checkpoint.pt", "checkpoint.rank1.pt"))
    assert rank0.iteration == rank1.iteration == 2
    for key, value in rank0.learner["actor_critic"].items():
        assert torch.equal(value, rank1.learner["actor_critic"][key]), key
    env0, env1 = rank0.extra["env"]["arrays"], rank1.extra["env"]["arrays"]
    assert not np.array_equal(env0["joint_q"], env1["joint_q"])


def _load(path: Path):
    layout = read_checkpoint(path)["layout"]
    return load_checkpoint(path, layout=layout, restore_global_rng=False)
