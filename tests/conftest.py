"""Shared fixtures: everything runs on Warp's CPU device; small FK-built clips for env tests."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unitracker import robot
from unitracker.motion.fk import G1Kinematics, clip_from_joints

DEVICE = "cpu"

# Learner tests train small networks on the CPU, where denormal floats (Adam's second moments) run ~50x slower.
torch.set_flush_denormal(True)


@pytest.fixture(scope="session")
def device() -> str:
    """The Warp device of the test suite."""
    import logging

    import warp as wp

    wp.config.log_level = logging.WARNING
    wp.init()
    return DEVICE


def make_clip(name: str, frame_count: int, seed: int):
    """A standing clip with swinging arms and a slow squat (feet stay near the ground)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frame_count) / 50.0
    joint_pos = np.zeros((frame_count, len(robot.JOINT_NAMES)))
    for joint, value in robot.DEFAULT_JOINT_POS.items():
        joint_pos[:, robot.JOINT_NAMES.index(joint)] = value
    for side in ("left", "right"):
        joint_pos[:, robot.JOINT_NAMES.index(f"{side}_shoulder_pitch_joint")] += 0.4 * np.sin(
            rng.uniform(1.0, 3.0) * t + rng.uniform(0, np.pi))
    squat = 0.1 * (1.0 - np.cos(rng.uniform(0.5, 1.5) * t))
    for side in ("left", "right"):
        joint_pos[:, robot.JOINT_NAMES.index(f"{side}_knee_joint")] += 2.0 * squat
        joint_pos[:, robot.JOINT_NAMES.index(f"{side}_hip_pitch_joint")] -= squat
        joint_pos[:, robot.JOINT_NAMES.index(f"{side}_ankle_pitch_joint")] -= squat
    root_pos = np.tile([0.0, 0.0, robot.DEFAULT_ROOT_HEIGHT], (frame_count, 1))
    root_pos[:, 2] -= 0.12 * squat
    root_quat = np.tile([0.0, 0.0, 0.0, 1.0], (frame_count, 1))
    return clip_from_joints(name, 50.0, root_pos, root_quat, joint_pos, source=f"test:{seed}", licence="test",
                            kinematics=_KINEMATICS)


_KINEMATICS = G1Kinematics()


@pytest.fixture(scope="session")
def env_clips():
    """Three clips of 3–5 s."""
    return [make_clip(f"test/{i}", 150 + 50 * i, seed=i) for i in range(3)]


@pytest.fixture(scope="session")
def train_script():
    """``train_script(name)``: a train/ script as a module, imported as when run from train/ (the scripts import
    each other by name)."""
    import importlib
    import sys
    from pathlib import Path

    scripts = str(Path(__file__).resolve().parents[1] / "train")

    def load(name: str):
        sys.path.insert(0, scripts)
        try:
            return importlib.import_module(name)
        finally:
            sys.path.remove(scripts)

    return load
