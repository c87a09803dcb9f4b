"""Stage 2 on "human" targets made from a known G1 motion: joint recovery, foot skating, batching, clips."""

from __future__ import annotations

import numpy as np
import pytest
from unitracker.retarget.optimize import g1_targets

from unitracker import robot
from unitracker.motion.io import load_clip, save_clip
from unitracker.retarget.optimize import align_ground, contact_labels, resample_positions, retarget
from unitracker.retarget.pipeline import RetargetJob, clip_from_result, retarget_jobs

CONSTRAINED_JOINTS = tuple(n for n in robot.JOINT_NAMES if "wrist" not in n and "ankle_roll" not in n)
"""Joints the 16 points determine: legs but ankle roll (set only by foot flatness when planted), waist, shoulders,
elbows. The wrists are held at zero."""
RECOVERY_MEAN_TOLERANCE = 0.02
"""[rad] per joint, mean over the clip."""
RECOVERY_MAX_TOLERANCE = 0.1
"""[rad] per joint and frame (measured 0.058 at worst)."""
SKATING_BOUND_MM = 0.3
"""[mm per frame] of planted-foot travel (measured 0.02; the source motion's own is 0)."""


@pytest.fixture(scope="module")
def recovered(kinematics64, stepping_clip):
    targets = align_ground(g1_targets(stepping_clip, kinematics64))
    return targets, retarget([targets])[0]


def test_retargeting_a_g1_motion_recovers_its_joint_angles(stepping_clip, recovered):
    _, result = recovered
    assert result.joint_pos.shape == stepping_clip.joint_pos.shape
    index = robot.index_of(robot.JOINT_NAMES, CONSTRAINED_JOINTS)
    error = np.abs(result.joint_pos - stepping_clip.joint_pos)[:, index]
    worst = CONSTRAINED_JOINTS[int(np.argmax(error.max(axis=0)))]
    assert error.mean(axis=0).max() < RECOVERY_MEAN_TOLERANCE, worst
    assert error.max() < RECOVERY_MAX_TOLERANCE, worst
    assert result.link_error_mm < 2.0
    assert np.linalg.norm(result.root_pos - stepping_clip.root_pos_w, axis=1).max() < 0.01
    locked = robot.index_of(robot.JOINT_NAMES, robot.LOCKED_JOINT_NAMES)
    assert np.all(result.joint_pos[:, locked] == 0.0)


def test_planted_feet_do_not_skate(recovered):
    targets, result = recovered
    # The stepping clip stands on both feet most of the time and lifts each foot in turn.
    assert 0.5 < result.contact.mean() < 1.0
    assert result.foot_skating_mm < SKATING_BOUND_MM
    assert result.penetration_mm < 1.0
    assert result.joint_limit_hits == 0


def test_contact_labels_follow_target_speed_and_height(kinematics64, stepping_clip):
    targets = align_ground(g1_targets(stepping_clip, kinematics64))
    moving = targets.copy()
    moving[:, :, 0] += 0.5 * np.arange(len(targets))[:, None] / 50.0  # everything glides at 0.5 m/s
    lifted = targets.copy()
    lifted[:, :, 2] += 0.2
    assert contact_labels(targets).any()
    assert not contact_labels(moving).any()
    assert not contact_labels(lifted).any()
    np.testing.assert_allclose(align_ground(lifted), targets, atol=1e-9)


def test_batching_with_padding_matches_a_lone_sequence(kinematics64, stepping_clip):
    targets = align_ground(g1_targets(stepping_clip, kinematics64))
    long, short = targets[:120], targets[40:80]
    alone = retarget([short])[0]
    together = retarget([short, long])  # the short one is padded to 120 frames and masked
    assert together[0].joint_pos.shape == (40, 29) and together[1].joint_pos.shape == (120, 29)
    # Adam is invariant to the loss's 1/batch factor; what is left is float32 rounding.
    assert np.abs(together[0].joint_pos - alone.joint_pos).max() < 5e-3
    assert together[0].link_error_mm == pytest.approx(alone.link_error_mm, abs=0.2)


def test_results_become_valid_clips_that_round_trip(recovered, tmp_path):
    targets, result = recovered
    clip = clip_from_result("retarget/steps", result, source="test", licence="CC0")
    assert clip.fps == 50.0 and clip.frame_count == len(targets)
    path = save_clip(clip, tmp_path / "steps.npz")
    again = load_clip(path)
    np.testing.assert_allclose(again.joint_pos, clip.joint_pos)
    np.testing.assert_allclose(again.body_pos_w, clip.body_pos_w, atol=1e-9)


def test_retarget_jobs_reports_short_sequences(recovered):
    targets, _ = recovered
    out = retarget_jobs([RetargetJob("short", targets[:2], "a", "CC0"), RetargetJob("tiny", targets[:6], "b", "CC0")])
    assert "too short" in str(out[0])
    assert "shorter than the minimum of 10" in str(out[1])  # 6 frames retarget, but the clip fails validation


def test_resample_positions_keeps_the_end_and_is_linear():
    t = np.arange(91) / 30.0
    positions = np.stack([t, 2.0 * t, np.ones_like(t)], axis=1)[:, None]
    out = resample_positions(positions, 30.0, 50.0)
    assert out.shape == (151, 1, 3)
    np.testing.assert_allclose(out[:, 0, 0], np.arange(151) / 50.0, atol=1e-12)
