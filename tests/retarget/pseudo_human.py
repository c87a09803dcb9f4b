"""Pseudo-human targets from a known G1 motion: the 16 correspondence points of the G1 itself."""

from __future__ import annotations

import numpy as np
import torch

from unitracker import robot


def g1_targets(kinematics, clip) -> np.ndarray:
    """The 16 correspondence points [T, 16, 3] of a G1 clip: "human" joints the G1 can match exactly."""
    from scipy.spatial.transform import Rotation

    from unitracker.retarget.correspondence import CORRESPONDENCES

    points, _ = kinematics.points(
        torch.as_tensor(clip.root_pos_w), torch.as_tensor(Rotation.from_quat(clip.root_quat_w).as_matrix()),
        torch.as_tensor(clip.joint_pos), [robot.BODY_NAMES.index(c.body) for c in CORRESPONDENCES],
        torch.as_tensor([c.offset for c in CORRESPONDENCES], dtype=torch.float64))
    return points.numpy()
