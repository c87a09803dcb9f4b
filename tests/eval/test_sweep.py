"""The evaluation sweep: per-clip failures as the env's done reasons name them."""

from __future__ import annotations

import math

import pytest

from unitracker import robot
from unitracker.env import TrackingEnv, teacher_env_config
from unitracker.eval.metrics import summarize
from unitracker.eval.sweep import evaluation_config, reference_replay_policy, spread_indices, sweep
from unitracker.motion.library import MotionLibrary


def test_a_folding_robot_fails_and_the_sweep_names_the_failure(env_clips, device):
    """Env 0 replays its clip with PD; env 1 does the same with both hip pitches bent far forward and falls."""
    library = MotionLibrary.from_clips(env_clips[:2], device=device)
    env = TrackingEnv(evaluation_config(teacher_env_config(2, gain_scale=10.0), 2, max_frames=200), library,
                      device=device)
    replay = reference_replay_policy(env)
    hips = [robot.ACTUATED_JOINT_NAMES.index(f"{side}_hip_pitch_joint") for side in ("left", "right")]

    def folding(obs):
        actions = replay(obs).clone()
        actions[1, hips] -= 4.0
        return actions

    steady, folded = sweep(env, [0, 1], folding)
    assert not folded.success and folded.failure in ("fall", "tracking")
    assert folded.frames_tracked < folded.frame_count
    assert steady.success == (steady.failure == "")
    assert steady.frames_tracked > folded.frames_tracked
    for clip in (steady, folded):
        assert len(clip.keypoint_error_mm) == len(clip.keypoint_offset_mm) == len(robot.KEYPOINT_BODY_NAMES)
        # MPKPE is the mean over keypoints of each keypoint's mean distance; no offset exceeds its distance.
        assert sum(clip.keypoint_error_mm) / len(clip.keypoint_error_mm) == pytest.approx(clip.mpkpe_mm, rel=1e-9)
        for distance, offset in zip(clip.keypoint_error_mm, clip.keypoint_offset_mm):
            assert sum(o * o for o in offset) ** 0.5 <= distance + 1e-9


def test_a_diverged_clip_ends_nonfinite_with_finite_metrics(env_clips, device):
    """NaN in env 1's joint velocities at step 5: its clip fails as non-finite after the 5 frames before it, its
    metrics and the pooled summary stay finite, and env 0's clip is untouched."""
    library = MotionLibrary.from_clips(env_clips[:2], device=device)
    env = TrackingEnv(evaluation_config(teacher_env_config(2, gain_scale=10.0), 2, max_frames=200), library,
                      device=device)
    replay, joint_qd, calls = reference_replay_policy(env), env.sim.torch_views().joint_qd, []

    def diverging(obs):
        calls.append(None)
        if len(calls) == 5:
            joint_qd[1, 8] = float("nan")
        return replay(obs)

    clean = sweep(env, [0, 1], replay)
    steady, diverged = sweep(env, [0, 1], diverging)
    assert diverged.failure == "nonfinite" and not diverged.success and diverged.frames_tracked == 5
    assert steady == clean[0]
    pooled = summarize([steady, diverged])
    assert all(math.isfinite(v) for v in (diverged.mpkpe_mm, diverged.vel_dist, diverged.acc_dist, pooled.mpkpe_mm,
                                          pooled.vel_dist, pooled.acc_dist))


FAR_M = 1.0e6
SAME_SCORE_MM = 1e-3  # float32 rounding of the anchored clip (measured: 2e-8 mm); unanchored, tens of mm


def test_a_clip_far_from_the_origin_scores_as_at_the_origin(env_clips, device):
    """The same clip shifted by 1e6 m in x (float32 steps of 6 cm there) plays and scores as the unshifted one: the
    library anchors each clip at its start in float64 before the float32 cast."""
    import dataclasses

    import numpy as np

    clip = env_clips[0]
    far = dataclasses.replace(clip, name="test/far", body_pos_w=clip.body_pos_w + np.array([FAR_M, 0.0, 0.0]))
    library = MotionLibrary.from_clips([clip, far], device=device)
    np.testing.assert_allclose(library.clip(1).body_pos_w, far.body_pos_w, rtol=0.0, atol=1e-6)  # anchor added back
    env = TrackingEnv(evaluation_config(teacher_env_config(2, gain_scale=10.0), 2, max_frames=200), library,
                      device=device)
    near, shifted = sweep(env, [0, 1], reference_replay_policy(env))
    assert near.success and shifted.success
    assert shifted.mpkpe_mm == pytest.approx(near.mpkpe_mm, abs=SAME_SCORE_MM)
    assert shifted.acc_dist == pytest.approx(near.acc_dist, rel=1e-6)
    assert shifted.root_drift_m == pytest.approx(near.root_drift_m, abs=SAME_SCORE_MM / 1000.0)


def test_a_two_minute_clip_is_played_to_its_end(device):
    """Evaluation plays a clip of 2 minutes whole: no episode limit, time-out or tolerance cuts it (the robot stands
    in the default pose under stiff PD replay, and the sweep tracks every one of its 6,001 frames)."""
    import numpy as np

    from unitracker.motion.fk import clip_from_joints
    from unitracker.motion.generator.plan import default_posture

    frame_count = 6001
    standing = clip_from_joints("stand/120s", 50.0, np.tile([0.0, 0.0, robot.DEFAULT_ROOT_HEIGHT], (frame_count, 1)),
                                np.tile([0.0, 0.0, 0.0, 1.0], (frame_count, 1)),
                                np.tile(default_posture(), (frame_count, 1)), source="test", licence="test")
    library = MotionLibrary.from_clips([standing], device=device)
    config = evaluation_config(teacher_env_config(1, gain_scale=10.0), 1, max_frames=frame_count)
    assert config.termination.max_episode_steps >= frame_count
    env = TrackingEnv(config, library, device=device)
    (played,) = sweep(env, [0], reference_replay_policy(env))
    assert played.frames_tracked == frame_count and played.success, played


@pytest.mark.parametrize("total, count", [(240, 64), (60, 64), (10, 3), (7, 7), (1, 1)])
def test_spread_indices_are_distinct_ordered_and_cover_the_range(total, count):
    indices = spread_indices(total, count)
    assert len(indices) == min(total, count)
    assert indices == sorted(set(indices))
    assert indices[0] == 0 and indices[-1] < total
    # Evenly spread: no gap between neighbours (or after the last) exceeds the even gap, rounded up.
    gaps = [b - a for a, b in zip(indices, indices[1:] + [total])]
    assert max(gaps) <= -(-total // len(indices))


def test_spread_indices_reach_every_family_of_a_family_sorted_library():
    families = [f"family{f}" for f in range(12) for _ in range(20)]  # 240 clips, 20 per family, sorted by family
    assert {families[i] for i in spread_indices(len(families), 64)} == set(families)
