"""Left/right mirroring: an involution that reflects the FK body positions."""

from __future__ import annotations

import numpy as np

from unitracker import robot
from unitracker.motion.mirror import body_mirror_index, joint_mirror_map, mirror_clip, mirror_name, mirror_position
from unitracker.motion.validate import validate

_ARRAYS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


def test_joint_signs_from_mjcf_axes(kinematics):
    index, sign = joint_mirror_map(kinematics)
    for j, name in enumerate(robot.JOINT_NAMES):
        partner = robot.JOINT_NAMES[index[j]]
        assert partner == name.replace("left_", "@").replace("right_", "left_").replace("@", "right_")
        expected = -1.0 if ("_roll_" in name or "_yaw_" in name) else 1.0
        assert sign[j] == expected, name


def test_mirror_twice_is_identity(clip, kinematics):
    twice = mirror_clip(mirror_clip(clip, kinematics=kinematics), kinematics=kinematics)
    assert (twice.name, twice.source, twice.licence) == (clip.name, clip.source, clip.licence)
    for key in _ARRAYS:
        np.testing.assert_allclose(getattr(twice, key), getattr(clip, key), atol=1e-6, err_msg=key)


def test_mirror_reflects_fk_body_positions(clip, kinematics):
    mirrored = mirror_clip(clip, kinematics=kinematics)
    assert mirrored.name == "synthetic@mirror" and mirrored.source.endswith("@mirror")
    partner = body_mirror_index()
    # The G1's two halves agree to about 1e-5 m, so the mirror image of body i is body partner[i] reflected.
    np.testing.assert_allclose(mirrored.body_pos_w, mirror_position(clip.body_pos_w[:, partner]), atol=1e-4)
    np.testing.assert_allclose(mirrored.body_lin_vel_w, mirror_position(clip.body_lin_vel_w[:, partner]), atol=1e-3)
    # Angular velocity is a pseudo-vector: (x, y, z) -> (-x, y, -z).
    np.testing.assert_allclose(mirrored.body_ang_vel_w, -mirror_position(clip.body_ang_vel_w[:, partner]), atol=1e-3)
    left_foot, right_foot = robot.index_of(robot.BODY_NAMES, robot.FEET_BODY_NAMES)
    assert not np.allclose(mirrored.body_pos_w[:, left_foot], clip.body_pos_w[:, left_foot], atol=1e-3)
    validate(mirrored, kinematics=kinematics)


def test_mirror_name():
    assert mirror_name("amp/walk") == "amp/walk@mirror"
    assert mirror_name("amp/walk@mirror") == "amp/walk"
