"""train/teacher.py end to end at a tiny size: it trains, checkpoints, and a resumed run continues bitwise."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from unitracker.learn.checkpoint import load_checkpoint, read_checkpoint



def _args(module, run_dir: Path, iterations: int, resume: Path | None = None, init: Path | None = None, **overrides):
    ppo = dataclasses.replace(module.PPOConfig(), steps_per_env=8, mini_batch_count=2, epoch_count=2)
    model = module.ActorCriticConfig(actor_hidden_dims=(32,), critic_hidden_dims=(32,))
    run = module.RunConfig(device="cpu", env_count=4, iterations=iterations, run_dir=run_dir, resume=resume,
                           save_every=1000, eval_every=0)
    return module.Args(run=run, dataset=module.DatasetConfig(seed_count=2, real=False), init=init, ppo=ppo,
                       model=model, **overrides)


def test_resumed_run_equals_uninterrupted_run(tmp_path, train_script, capsys):
    """Train 3 iterations straight, and 2 then resume for 1: the final checkpoints hold identical learners."""
    module = train_script("teacher")
    module.main(_args(module, tmp_path / "straight", 3))
    module.main(_args(module, tmp_path / "split", 2))
    first = tmp_path / "split" / "checkpoint.pt"
    module.main(_args(module, tmp_path / "resumed", 3, resume=first))

    def learner(run: str):
        env_layout = read_checkpoint(tmp_path / run / "checkpoint.pt")["layout"]
        return load_checkpoint(tmp_path / run / "checkpoint.pt", layout=env_layout, restore_global_rng=False)

    straight, resumed = learner("straight"), learner("resumed")
    assert straight.iteration == resumed.iteration == 3
    for key, value in straight.learner["actor_critic"].items():
        assert torch.equal(value, resumed.learner["actor_critic"][key]), key
    for key in ("episode_return", "episode_length"):
        assert torch.equal(straight.learner[key], resumed.learner[key]), key
    state_a, state_b = straight.extra["env"]["arrays"], resumed.extra["env"]["arrays"]
    for key in state_a:
        assert (state_a[key] == state_b[key]).all(), key
    assert (tmp_path / "straight" / "config.json").exists()
    assert any((tmp_path / "straight" / "tensorboard").iterdir())
    # The portable file of the split run holds the same learner without the env arrays, and resumes a run.
    split = load_checkpoint(first, layout=straight.layout, restore_global_rng=False)
    portable = load_checkpoint(tmp_path / "split" / "portable.pt", layout=straight.layout, restore_global_rng=False)
    assert "env" not in portable.extra and portable.iteration == split.iteration == 2
    for key, value in split.learner["actor_critic"].items():
        assert torch.equal(value, portable.learner["actor_critic"][key]), key
    module.main(_args(module, tmp_path / "from_portable", 3, resume=tmp_path / "split" / "portable.pt"))
    from_portable = load_checkpoint(tmp_path / "from_portable" / "checkpoint.pt", layout=straight.layout,
                                    restore_global_rng=False)
    assert from_portable.iteration == 3
    # Its envs started afresh, so no episode in progress is older than the one iteration (8 steps) it ran.
    assert split.learner["episode_length"].max() > 8 >= from_portable.learner["episode_length"].max()

    # Stripped for shipping: loads as the same teacher, is smaller, and holds nothing to resume from.
    from unitracker.layout import ObsLayout
    from unitracker.learn.checkpoint import load_teacher
    from unitracker.learn.shipping import strip_checkpoint

    full = tmp_path / "straight" / "checkpoint.pt"
    shipped = strip_checkpoint(full, tmp_path / "shipped" / "teacher.pt")
    assert shipped.stat().st_size < full.stat().st_size / 2
    stored = load_checkpoint(shipped, layout=straight.layout, restore_global_rng=False)
    assert set(stored.learner) == {"actor_critic", "normalizers"} and stored.extra == {}
    assert stored.iteration == 3 and stored.config == straight.config
    obs_layout = ObsLayout(history_length=25, future_count=5)
    assert load_teacher(shipped, obs_layout, "cpu")[1] == load_teacher(full, obs_layout, "cpu")[1]

    # A new run from the shipped file starts from its policy and normalisers: after one more iteration its
    # normalisers have seen the three iterations of the shipped run and one of its own.
    # It may change the reward table, which the env is built with and the run's config records.
    reward = dataclasses.replace(module.RewardConfig(), keypoint_sigma=0.15)
    capsys.readouterr()
    module.main(_args(module, tmp_path / "warm", 1, init=shipped, reward=reward))
    default_sigma = module.RewardConfig().keypoint_sigma
    assert f"trained with: keypoint_sigma {default_sigma} -> 0.15" in capsys.readouterr().out
    warm = load_checkpoint(tmp_path / "warm" / "checkpoint.pt", layout=straight.layout, restore_global_rng=False)
    assert warm.iteration == 1
    assert warm.config["env"]["reward"]["keypoint_sigma"] == 0.15
    assert straight.config["env"]["reward"]["keypoint_sigma"] == default_sigma
    count = "teacher.count"
    assert warm.learner["normalizers"][count] > straight.learner["normalizers"][count] > 0
