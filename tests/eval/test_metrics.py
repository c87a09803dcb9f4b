"""Tracking metrics against hand-computed values on constructed clips."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from unitracker.eval import (
    ClipMetrics,
    acc_dist,
    evaluate_clip,
    heading_yaw,
    keypoint_errors_mm,
    mpkpe_local_mm,
    mpkpe_mm,
    pooled_keypoint_errors_mm,
    root_drift_m,
    success,
    summarize,
    vel_dist,
)
from unitracker.kernels.terminations import DoneReason, failure_name

FPS = 50.0


def test_success_needs_the_last_frame_and_no_failure():
    assert success(failed=False, frames_tracked=100, frame_count=100)
    assert not success(failed=True, frames_tracked=100, frame_count=100)  # failed on the last frame
    assert not success(failed=False, frames_tracked=99, frame_count=100)  # stopped early


def test_mpkpe_is_the_mean_euclidean_error_in_millimetres():
    reference = np.zeros((2, 2, 3))
    robot = np.zeros((2, 2, 3))
    robot[0, 0] = [0.003, 0.004, 0.0]  # 5 mm
    robot[0, 1] = [0.0, 0.0, 0.01]  # 10 mm
    robot[1, 1] = [0.0, -0.006, 0.008]  # 10 mm; keypoint (1, 0) exact
    assert mpkpe_mm(robot, reference) == pytest.approx((5 + 10 + 0 + 10) / 4)
    assert mpkpe_mm(robot + 1.5, reference + 1.5) == pytest.approx(6.25)  # world frame: a shift of both cancels


def test_local_mpkpe_removes_the_drift_of_the_whole_body_and_root_drift_measures_it():
    reference = np.zeros((2, 3, 3))
    reference[:, 1] = [0.0, 0.0, 0.5]
    reference[:, 2] = [0.3, 0.0, 0.5]
    robot = reference + [0.4, -0.3, 0.02]  # the whole body 0.4 m ahead, 0.3 m aside, 2 cm up
    robot[1, 2] += [0.0, 0.0, 0.01]  # and one keypoint 10 mm off on the last frame
    assert mpkpe_local_mm(robot, reference) == pytest.approx(10.0 / 6)
    assert mpkpe_mm(robot, reference) > 500.0
    assert root_drift_m(robot, reference) == pytest.approx(0.5)  # horizontal only: the 2 cm up do not count
    robot[0] += [1.0, 1.0, 0.0]  # an earlier frame does not count
    assert root_drift_m(robot, reference) == pytest.approx(0.5)


def test_keypoint_offsets_are_signed_means_in_the_reference_heading_frame():
    yaw = np.array([0.0, math.pi / 2])
    quat = np.stack([np.zeros(2), np.zeros(2), np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)  # (x, y, z, w)
    np.testing.assert_allclose(heading_yaw(quat), yaw, atol=1e-12)
    reference = np.zeros((2, 2, 3))
    robot = np.zeros((2, 2, 3))
    # Keypoint 0 is 10 mm behind the reference on both frames: -x at yaw 0, -y once the reference faces +y.
    robot[0, 0] = [-0.010, 0.0, 0.0]
    robot[1, 0] = [0.0, -0.010, 0.0]
    # Keypoint 1 is 20 mm low, then 20 mm high: a distance of 20 mm, an offset of zero.
    robot[0, 1] = [0.0, 0.0, -0.020]
    robot[1, 1] = [0.0, 0.0, 0.020]
    distance, offset = keypoint_errors_mm(robot, reference, yaw)
    np.testing.assert_allclose(distance, [10.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(offset, [[-10.0, 0.0, 0.0], [0.0, 0.0, 0.0]], atol=1e-9)
    with pytest.raises(ValueError, match="ref_yaw"):
        keypoint_errors_mm(robot, reference, yaw[:1])

    # Per clip through evaluate_clip, pooled over frames: a 2-frame clip and a 6-frame clip weigh 1 : 3.
    def clip(frames, shift_m):
        ref = np.zeros((frames, 2, 3))
        return evaluate_clip("c", body_pos_w=ref + [0.0, 0.0, shift_m], ref_body_pos_w=ref,
                             joint_vel=np.zeros((frames, 1)), ref_joint_vel=np.zeros((frames, 1)), fps=FPS,
                             frame_count=frames, failure="", ref_yaw=np.zeros(frames))
    distance, offset = pooled_keypoint_errors_mm([clip(2, -0.04), clip(6, 0.02)])
    np.testing.assert_allclose(distance, [25.0, 25.0])
    np.testing.assert_allclose(offset[:, 2], [5.0, 5.0])
    assert pooled_keypoint_errors_mm([_clip("x", 3, 3, error_m=0.0, vel_error=0.0, failed=False)]) is None
    assert json.loads(summarize([clip(2, -0.04)]).to_json())["clips"][0]["keypoint_offset_mm"] == [
        [0.0, 0.0, -40.0], [0.0, 0.0, -40.0]]


def test_failure_names_of_done_reasons():
    assert failure_name(int(DoneReason.TRACKING)) == "tracking"
    assert failure_name(int(DoneReason.FALL | DoneReason.TRACKING)) == "fall"
    assert failure_name(int(DoneReason.NONFINITE | DoneReason.FALL)) == "nonfinite"
    assert failure_name(int(DoneReason.OVERFLOW | DoneReason.END_OF_CLIP)) == "overflow"
    assert failure_name(int(DoneReason.END_OF_CLIP | DoneReason.TIME_LIMIT)) == ""  # time-outs are not failures


def test_vel_dist_is_the_mean_absolute_joint_velocity_difference():
    reference = np.array([[1.0, -2.0], [0.5, 0.0], [0.0, 1.0]])
    robot = reference + np.array([[0.1, -0.3], [0.0, 0.2], [-0.4, 0.0]])
    assert vel_dist(robot, reference) == pytest.approx((0.1 + 0.3 + 0.0 + 0.2 + 0.4 + 0.0) / 6)


def test_acc_dist_differences_velocities_at_the_frame_rate():
    reference = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    robot = np.array([[0.0, 0.0], [0.5, 0.1], [1.5, 2.1]])
    # Accelerations [rad/s²]: reference (50, 0), (0, 100); robot (25, 5), (50, 100).
    expected = (abs(25 - 50) + abs(5 - 0) + abs(50 - 0) + abs(100 - 100)) / 4
    assert acc_dist(robot, reference, FPS) == pytest.approx(expected)
    assert math.isnan(acc_dist(robot[:1], reference[:1], FPS))


def test_shape_mismatch_is_refused():
    with pytest.raises(ValueError, match="shape"):
        vel_dist(np.zeros((3, 23)), np.zeros((3, 29)))


def _clip(name: str, frames: int, frame_count: int, *, error_m: float, vel_error: float, failed: bool) -> ClipMetrics:
    body = np.zeros((frames, 4, 3))
    joint_vel = np.zeros((frames, 3))
    robot_body = body.copy()
    robot_body[..., 0] = error_m
    robot_vel = joint_vel.copy()
    robot_vel[1::2] = vel_error  # alternating error: acceleration error vel_error · FPS on every difference frame
    return evaluate_clip(name, body_pos_w=robot_body, ref_body_pos_w=body, joint_vel=robot_vel,
                         ref_joint_vel=joint_vel, fps=FPS, frame_count=frame_count,
                         failure="tracking" if failed else "")


def test_per_clip_and_aggregate_metrics():
    clips = [_clip("walk", 10, 10, error_m=0.02, vel_error=0.2, failed=False),
             _clip("kick", 4, 10, error_m=0.1, vel_error=1.0, failed=True),
             _clip("bow", 30, 30, error_m=0.04, vel_error=0.6, failed=False)]
    walk = clips[0]
    assert walk.success and walk.frames_tracked == 10
    assert walk.mpkpe_mm == pytest.approx(20.0)
    assert walk.vel_dist == pytest.approx(0.2 * 5 / 10)  # 5 of 10 frames carry the error
    assert walk.acc_dist == pytest.approx(0.2 * FPS)
    assert walk.mpkpe_local_mm == pytest.approx(0.0) and walk.root_drift_m == pytest.approx(0.02)
    assert walk.failure == "" and clips[1].failure == "tracking" and not clips[1].success

    overall = summarize(clips)
    assert overall.success_rate == pytest.approx(2 / 3)
    # Frame-pooled: 10, 4 and 30 frames (9, 3 and 29 difference frames for Acc-Dist).
    assert overall.mpkpe_mm == pytest.approx((10 * 20 + 4 * 100 + 30 * 40) / 44)
    assert overall.vel_dist == pytest.approx((10 * 0.1 + 4 * 0.5 + 30 * 0.3) / 44)
    assert overall.acc_dist == pytest.approx((9 * 10 + 3 * 50 + 29 * 30) / 41)

    succeeded = summarize(clips, successful_only=True)
    assert succeeded.success_rate == pytest.approx(2 / 3)
    assert succeeded.mpkpe_mm == pytest.approx((10 * 20 + 30 * 40) / 40)
    assert succeeded.acc_dist == pytest.approx((9 * 10 + 29 * 30) / 38)

    report = json.loads(succeeded.to_json())
    assert set(report) == {"success_rate", "mpkpe_mm", "vel_dist", "acc_dist", "mpkpe_local_mm", "clips"}
    assert [clip["name"] for clip in report["clips"]] == ["walk", "kick", "bow"]
    assert report["clips"][1]["success"] is False


def test_no_successful_clip_gives_null_metrics_in_strict_json():
    clips = [_clip("fall", 3, 10, error_m=0.3, vel_error=1.0, failed=True)]
    report = json.loads(summarize(clips, successful_only=True).to_json())
    assert report["success_rate"] == 0.0 and report["mpkpe_mm"] is None and report["acc_dist"] is None
