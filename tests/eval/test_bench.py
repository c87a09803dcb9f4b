"""The benchmarks' own machinery (not timings)."""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from unitracker.env import TrackingEnv, teacher_env_config
from unitracker.eval.bench import split_step
from unitracker.motion.library import MotionLibrary


def test_the_split_step_is_the_env_step(env_clips, device):
    """The three parts that time the physics apart from the env's own stages make exactly one env step."""
    config = teacher_env_config(4)
    whole, split = (TrackingEnv(config, MotionLibrary.from_clips(env_clips, device=device), device=device)
                    for _ in range(2))
    whole.reset(), split.reset()
    parts = split_step(split, wp.get_device(device))
    for step in range(12):  # random actions: robots fall, so resets run inside the parts too
        actions = 0.5 * torch.randn(4, 23, generator=torch.Generator().manual_seed(step))
        whole.step(actions)
        split.action.copy_(actions)
        for part in parts:
            part()
    for key in ("teacher", "critic", "student"):
        np.testing.assert_array_equal(split.obs[key].numpy(), whole.obs[key].numpy(), err_msg=key)
    np.testing.assert_array_equal(split.reward.numpy(), whole.reward.numpy())
    np.testing.assert_array_equal(split.sim.state.joint_q.numpy(), whole.sim.state.joint_q.numpy())
