"""Every class of bad clip gets its own error; a good clip comes back unchanged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from unitracker import robot
from unitracker.motion.clip import quat_conjugate, quat_rotate
from unitracker.motion.validate import MotionFileError, ValidationConfig, breadth_first_body_order, validate


def test_valid_clip_passes_unchanged(clip, kinematics):
    out = validate(clip, kinematics=kinematics)
    for key in ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        np.testing.assert_array_equal(getattr(out, key), getattr(clip, key))
    assert validate(out, kinematics=kinematics).body_quat_w.tobytes() == out.body_quat_w.tobytes()


def test_stored_bodies_equal_fk(clip, kinematics):
    pos, quat = kinematics.body_poses(clip.root_pos_w, clip.root_quat_w, clip.joint_pos)
    np.testing.assert_allclose(clip.body_pos_w, pos, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(clip.body_quat_w * quat, axis=-1)), 1.0, atol=1e-9)


def test_error_names_the_file(clip, kinematics):
    bad = dataclasses.replace(clip, fps=0.0)
    with pytest.raises(MotionFileError, match=r"^/data/x\.npz: fps is 0"):
        validate(bad, path="/data/x.npz", kinematics=kinematics)


@pytest.mark.parametrize("fps", [0.0, -50.0, float("nan")])
def test_non_positive_fps(clip, kinematics, fps):
    with pytest.raises(MotionFileError, match="expected a positive frame rate"):
        validate(dataclasses.replace(clip, fps=fps), kinematics=kinematics)


def test_fps_mismatch(clip, kinematics):
    with pytest.raises(MotionFileError, match="fps is 30, expected 50"):
        validate(dataclasses.replace(clip, fps=30.0), kinematics=kinematics)
    # Relabelled, the stored velocities are no longer the poses' derivative (tested below); not checked here.
    assert validate(dataclasses.replace(clip, fps=30.0), kinematics=kinematics,
                    config=ValidationConfig(fps=None, check_fk=False, velocity_tolerance=None)).fps == 30.0


def test_wrong_joint_count(clip, kinematics):
    bad = dataclasses.replace(clip, joint_pos=clip.joint_pos[:, :23], joint_vel=clip.joint_vel[:, :23],
                              joint_names=robot.JOINT_NAMES[:23])
    with pytest.raises(MotionFileError, match="23 joints, expected the 29"):
        validate(bad, kinematics=kinematics)


def test_permuted_joint_names_are_remapped(clip, kinematics):
    perm = np.random.default_rng(3).permutation(len(robot.JOINT_NAMES))
    shuffled = dataclasses.replace(clip, joint_pos=clip.joint_pos[:, perm], joint_vel=clip.joint_vel[:, perm],
                                   joint_names=tuple(robot.JOINT_NAMES[i] for i in perm))
    out = validate(shuffled, kinematics=kinematics)
    assert out.joint_names == robot.JOINT_NAMES
    np.testing.assert_array_equal(out.joint_pos, clip.joint_pos)


def test_permuted_body_names_are_remapped(clip, kinematics):
    perm = np.random.default_rng(4).permutation(len(robot.BODY_NAMES))
    keys = ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")
    shuffled = dataclasses.replace(clip, body_names=tuple(robot.BODY_NAMES[i] for i in perm),
                                   **{k: getattr(clip, k)[:, perm] for k in keys})
    out = validate(shuffled, kinematics=kinematics)
    np.testing.assert_array_equal(out.body_pos_w, clip.body_pos_w)


def test_unknown_names(clip, kinematics):
    names = ("mystery_joint",) + robot.JOINT_NAMES[1:]
    with pytest.raises(MotionFileError, match="unknown joint names.*mystery_joint"):
        validate(dataclasses.replace(clip, joint_names=names), kinematics=kinematics)
    bodies = ("world",) + robot.BODY_NAMES[1:]
    with pytest.raises(MotionFileError, match="unknown body names.*world"):
        validate(dataclasses.replace(clip, body_names=bodies), kinematics=kinematics)


def test_breadth_first_body_order_caught_by_fk(clip, kinematics):
    bfs = breadth_first_body_order(kinematics)
    assert bfs[:4] == ("pelvis", "left_hip_pitch_link", "right_hip_pitch_link", "waist_yaw_link")
    order = robot.index_of(robot.BODY_NAMES, bfs)
    keys = ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")
    # Isaac Lab layout with the names dropped, as in its npz files.
    bad = dataclasses.replace(clip, **{k: getattr(clip, k)[:, order] for k in keys})
    with pytest.raises(MotionFileError, match="cm from FK.*breadth-first order"):
        validate(bad, kinematics=kinematics)


def test_stored_bodies_off_fk(clip, kinematics):
    pos = clip.body_pos_w.copy()
    pos[7, robot.BODY_NAMES.index("torso_link")] += [0.0, 0.0, 0.02]
    with pytest.raises(MotionFileError, match="'torso_link' is 2.0 cm from FK at frame 7"):
        validate(dataclasses.replace(clip, body_pos_w=pos), kinematics=kinematics)
    pos[7, robot.BODY_NAMES.index("torso_link")] -= [0.0, 0.0, 0.015]
    validate(dataclasses.replace(clip, body_pos_w=pos), kinematics=kinematics)


@pytest.mark.parametrize("key", ["joint_pos", "body_quat_w", "body_ang_vel_w"])
def test_nan_names_key_and_frame(clip, kinematics, key):
    values = getattr(clip, key).copy()
    values[12, 3] = np.nan
    with pytest.raises(MotionFileError, match=f"{key} holds NaN or inf, first at frame 12"):
        validate(dataclasses.replace(clip, **{key: values}), kinematics=kinematics)


def test_inf(clip, kinematics):
    values = clip.body_lin_vel_w.copy()
    values[5, 0, 0] = np.inf
    with pytest.raises(MotionFileError, match="body_lin_vel_w holds NaN or inf, first at frame 5"):
        validate(dataclasses.replace(clip, body_lin_vel_w=values), kinematics=kinematics)


def test_non_unit_quaternion(clip, kinematics):
    quat = clip.body_quat_w.copy()
    quat[4, 2] *= 1.01
    with pytest.raises(MotionFileError, match="'left_hip_roll_link' has norm 1.01.* at frame 4"):
        validate(dataclasses.replace(clip, body_quat_w=quat), kinematics=kinematics)
    quat[4, 2] *= 1.0005 / 1.01
    out = validate(dataclasses.replace(clip, body_quat_w=quat), kinematics=kinematics)
    np.testing.assert_allclose(np.linalg.norm(out.body_quat_w, axis=-1), 1.0, atol=1e-12)


def test_sign_flips_are_not_discontinuities(clip, kinematics):
    quat = clip.body_quat_w.copy()
    quat[::3] *= -1.0
    out = validate(dataclasses.replace(clip, body_quat_w=quat), kinematics=kinematics)
    assert (np.sum(out.body_quat_w[1:] * out.body_quat_w[:-1], axis=-1) > 0).all()


def test_discontinuous_quaternion(clip, kinematics):
    quat = clip.body_quat_w.copy()
    elbow = robot.BODY_NAMES.index("left_elbow_link")
    quat[15:, elbow] = [1.0, 0.0, 0.0, 0.0]  # a 180-degree flip from frame 15 on
    with pytest.raises(MotionFileError, match="'left_elbow_link' jumps by .* between frames 14 and 15"):
        validate(dataclasses.replace(clip, body_quat_w=quat), kinematics=kinematics,
                 config=ValidationConfig(check_fk=False))


def test_joint_limit_violation(clip, kinematics):
    joint_pos = clip.joint_pos.copy()
    knee = robot.JOINT_NAMES.index("right_knee_joint")
    upper = kinematics.joint_limits[knee, 1]
    joint_pos[9, knee] = upper + 0.04  # within the margin (bodies and velocities left as they were)
    validate(dataclasses.replace(clip, joint_pos=joint_pos), kinematics=kinematics,
             config=ValidationConfig(check_fk=False, velocity_tolerance=None))
    joint_pos[9, knee] = upper + 0.06
    with pytest.raises(MotionFileError, match="joint 'right_knee_joint' .* at frame 9, outside its range"):
        validate(dataclasses.replace(clip, joint_pos=joint_pos), kinematics=kinematics,
                 config=ValidationConfig(check_fk=False))


def test_too_short_clip(clip, kinematics):
    short = dataclasses.replace(clip, **{k: getattr(clip, k)[:9] for k in (
        "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")})
    with pytest.raises(MotionFileError, match="9 frames, shorter than the minimum of 10"):
        validate(short, kinematics=kinematics)
    assert validate(short, kinematics=kinematics, config=ValidationConfig(min_frame_count=5)).frame_count == 9


def test_shape_mismatch(clip, kinematics):
    with pytest.raises(MotionFileError, match=r"body_lin_vel_w has shape \(29, 30, 3\), expected \(30, 30, 3\)"):
        validate(dataclasses.replace(clip, body_lin_vel_w=clip.body_lin_vel_w[1:]), kinematics=kinematics)
    with pytest.raises(MotionFileError, match="joint_pos has shape"):
        validate(dataclasses.replace(clip, joint_pos=clip.joint_pos[0]), kinematics=kinematics)


def _other_convention(clip, kinematics, convention: str) -> dict[str, np.ndarray]:
    lin, ang, q = clip.body_lin_vel_w, clip.body_ang_vel_w, clip.body_quat_w
    to_body = quat_conjugate(q)
    if convention == "com":
        return {"body_lin_vel_w": lin + np.cross(ang, quat_rotate(q, np.broadcast_to(kinematics.body_com_offsets,
                                                                                      lin.shape)))}
    if convention == "body frame angular":
        return {"body_ang_vel_w": quat_rotate(to_body, ang)}
    if convention == "body frame linear":
        return {"body_lin_vel_w": quat_rotate(to_body, lin)}
    if convention == "degrees":
        return {"joint_vel": np.degrees(clip.joint_vel)}
    if convention == "zero":
        return {"body_ang_vel_w": np.zeros_like(ang)}
    raise ValueError(convention)


@pytest.mark.parametrize(("convention", "message"), [
    ("com", r"body_lin_vel_w is the velocity of the centre of mass"),
    ("body frame angular", r"body_ang_vel_w is in the body frame"),
    ("body frame linear", r"body_lin_vel_w is in the body frame"),
    ("degrees", r"joint_vel is 57.3 times the derivative"),
    ("zero", r"body_ang_vel_w differs from the derivative of the stored poses .* by 100% RMS, more than the "
             r"tolerance of 50%; most at frame \d+, '\w+'"),
])
def test_velocities_in_another_convention(clip, kinematics, convention, message):
    """Stored velocities that are not the poses' derivative are refused, naming the convention that fits them."""
    bad = dataclasses.replace(clip, **_other_convention(clip, kinematics, convention))
    with pytest.raises(MotionFileError, match=message):
        validate(bad, kinematics=kinematics)
    validate(bad, kinematics=kinematics, config=ValidationConfig(velocity_tolerance=None))


def test_forward_difference_velocities_pass(clip, kinematics):
    """Velocities half a frame late (forward differences, a common export) are within the tolerance."""
    ahead = np.concatenate([clip.body_pos_w[1:], clip.body_pos_w[-1:]])
    joint_ahead = np.concatenate([clip.joint_pos[1:], clip.joint_pos[-1:]])
    late = dataclasses.replace(clip, body_lin_vel_w=(ahead - clip.body_pos_w) * clip.fps,
                               joint_vel=(joint_ahead - clip.joint_pos) * clip.fps)
    validate(late, kinematics=kinematics)


def _shifted(clip, offset):
    """The clip moved rigidly by ``offset`` [m] (bodies and root; velocities unchanged)."""
    return dataclasses.replace(clip, body_pos_w=clip.body_pos_w + np.asarray(offset, dtype=np.float64))


@pytest.mark.parametrize(("offset", "message"), [
    ((1e9, 0.0, 0.0), r"root x is 1e\+09 m at frame 0, beyond the horizontal bound of ±10000 m"),
    ((0.0, -2e4, 0.0), r"root y is -20000.* beyond the horizontal bound"),
    ((0.0, 0.0, 75.24), r"root height is 76 m at frame 0, outside \[-0.5, 3\] m .*centimetres"),
])
def test_huge_coordinates_refused(clip, kinematics, offset, message):
    with pytest.raises(MotionFileError, match=r"^/data/far\.npz: " + message):
        validate(_shifted(clip, offset), path="/data/far.npz", kinematics=kinematics)


def test_coordinates_within_bounds_pass(clip, kinematics):
    far = validate(_shifted(clip, (9.9e3, -9.9e3, 0.5)), kinematics=kinematics)
    np.testing.assert_array_equal(far.body_pos_w, clip.body_pos_w + [9.9e3, -9.9e3, 0.5])
    with pytest.raises(MotionFileError, match=r"root y is -0\.5387\d* m at frame 0, beyond .* ±0\.5 m"):
        validate(clip, kinematics=kinematics, config=ValidationConfig(root_horizontal_limit=0.5))
