"""Tests of the procedural G1 motion generator (unitracker.motion.generator)."""

from __future__ import annotations

import inspect

import mujoco
import numpy as np
import pytest

from unitracker import robot
from unitracker.motion.clip import MotionClip, finite_difference_velocities, quat_multiply
from unitracker.motion.fk import clip_from_joints
from unitracker.motion.generator import (
    FAMILIES,
    GENERATOR_VERSION,
    LICENCE,
    GateFailure,
    GateLimits,
    GeneratorConfig,
    cache_root,
    clip_name,
    gate_report,
    generate_clip,
    generate_clip_and_report,
    generate_default_clips,
    source_digest,
)
from unitracker.motion.generator import generate as generate_module
from unitracker.motion.generator.gates import support_margin
from unitracker.motion.generator.geometry import robot_geometry
from unitracker.motion.generator.plan import default_posture

SAMPLE_SEEDS = (0, 13)
"""Seeds tested per family (the generator itself gates every clip it returns)."""
SINGLE_SUPPORT_FAMILIES = ("march", "steps", "turn", "lunge", "kick")
CONTACT_HEIGHT = GateLimits().contact_height

_ARRAYS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


@pytest.fixture(scope="module")
def samples() -> dict[tuple[str, int], tuple[MotionClip, object, int]]:
    """(clip, gate report, attempt) of every family at the sample seeds."""
    return {(f, s): generate_clip_and_report(f, s) for f in FAMILIES for s in SAMPLE_SEEDS}


def _assert_same_arrays(a: MotionClip, b: MotionClip) -> None:
    for name in _ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def _sole_points_w(clip: MotionClip) -> np.ndarray:
    """Sole capsule end points [m], shape [T, 2, P, 3], world frame, from the clip's stored foot poses."""
    geometry = robot_geometry()
    feet = robot.index_of(robot.BODY_NAMES, robot.FEET_BODY_NAMES)
    out = np.empty((clip.frame_count, 2, geometry.sole_points_b.shape[1], 3))
    for f, b in enumerate(feet):
        mat = np.empty((clip.frame_count, 9))
        for t in range(clip.frame_count):
            x, y, z, w = clip.body_quat_w[t, b]
            mujoco.mju_quat2Mat(mat[t], np.array([w, x, y, z]))
        out[:, f] = clip.body_pos_w[:, b, None] + np.einsum("tij,pj->tpi", mat.reshape(-1, 3, 3),
                                                            geometry.sole_points_b[f])
    return out


def _com_w(clip: MotionClip) -> np.ndarray:
    """Whole-robot centre of mass [m], shape [T, 3], by MuJoCo on the clip's configurations."""
    geometry = robot_geometry()
    kin = geometry.kinematics
    com = np.empty((clip.frame_count, 3))
    for t in range(clip.frame_count):
        kin.set_qpos(clip.root_pos_w[t], clip.root_quat_w[t], clip.joint_pos[t])
        mujoco.mj_comPos(kin.model, kin.data)
        com[t] = kin.data.subtree_com[geometry.pelvis_body_id]
    return com


def test_families_and_default_set_names():
    """There are at least 12 families, and the 300 default clip names are unique and well formed."""
    assert len(FAMILIES) >= 12
    assert len(set(FAMILIES)) == len(FAMILIES)
    assert inspect.signature(generate_default_clips).parameters["seed_count"].default == 25
    names = [clip_name(f, s) for f in FAMILIES for s in range(25)]
    assert len(names) >= 300 and len(set(names)) == len(names)
    assert clip_name("squat", 7) == "proc/squat/007"


def test_default_clips_order_names_and_metadata():
    """generate_default_clips returns every (family, seed) in order, with names, source and licence."""
    families = ("idle_sway", "kick")
    clips = generate_default_clips(seed_count=2, families=families, cache=False)
    assert [c.name for c in clips] == [clip_name(f, s) for f in families for s in range(2)]
    for clip, (family, seed) in zip(clips, [(f, s) for f in families for s in range(2)]):
        assert clip.source == f"procedural:{family}:seed={seed}"
        assert clip.licence == LICENCE == "unitracker-generated (MIT)"
        assert clip.fps == 50.0
        assert clip.joint_names == robot.JOINT_NAMES and clip.body_names == robot.BODY_NAMES


def test_unknown_family_is_rejected():
    """An unknown family name raises, naming the known ones."""
    with pytest.raises(KeyError, match="squat"):
        generate_clip("cartwheel", 0)


def test_same_seed_same_arrays_different_seed_differs():
    """Generation is a function of (family, seed) only: repeatable, order-independent, seed-sensitive."""
    first = generate_clip("turn", 4)
    generate_clip("bow", 2)  # another clip in between must not change anything
    again = generate_clip("turn", 4)
    _assert_same_arrays(first, again)
    other = generate_clip("turn", 5)
    assert first.frame_count != other.frame_count or not np.array_equal(first.joint_pos, other.joint_pos)


def test_every_gate_holds_on_samples_of_every_family(samples):
    """Every sample clip meets every gate when re-measured from the clip alone."""
    limits = GateLimits()
    for (family, seed), (clip, _, _) in samples.items():
        report = gate_report(clip)
        assert report.violations(limits) == (), (family, seed)
        assert report.frame_count >= 10
        assert report.max_penetration < 0.01 and report.max_foot_penetration < 0.01
        assert report.max_slip < 0.002
        assert report.min_com_margin >= 0.01
        assert report.min_joint_limit_margin >= 0.01
        assert report.self_collision_frame_count == 0
        assert 4.0 - 1e-9 <= clip.duration <= 10.0 + 1e-9


def test_samples_are_grounded_and_start_and_end_near_default(samples):
    """The lowest sole point of every frame is on the ground (z = 0); clips start and end still, near the
    default pose; the locked wrists never move."""
    default = default_posture()
    wrists = robot.index_of(robot.JOINT_NAMES, robot.LOCKED_JOINT_NAMES)
    radius = robot_geometry().sole_radius
    for (family, seed), (clip, _, _) in samples.items():
        lowest = (_sole_points_w(clip)[..., 2].min(axis=(1, 2))) - radius
        np.testing.assert_allclose(lowest, 0.0, atol=1e-4, err_msg=f"{family} {seed}")
        for t in (0, -1):
            assert np.abs(clip.joint_pos[t] - default).max() < 0.2, (family, seed, t)
            assert np.abs(clip.joint_vel[t]).max() < 0.1, (family, seed, t)
        assert np.all(clip.joint_pos[:, wrists] == 0.0)


def test_stored_bodies_equal_fk_of_the_mjcf(samples):
    """Body poses are MuJoCo FK of the stored root pose and joints."""
    kin = robot_geometry().kinematics
    for key in [(f, SAMPLE_SEEDS[0]) for f in FAMILIES]:
        clip = samples[key][0]
        pos, quat = kin.body_poses(clip.root_pos_w, clip.root_quat_w, clip.joint_pos)
        np.testing.assert_allclose(clip.body_pos_w, pos, atol=1e-12)
        same_sign = np.sign(np.sum(quat * clip.body_quat_w, axis=-1, keepdims=True))
        np.testing.assert_allclose(clip.body_quat_w, quat * same_sign, atol=1e-12)


def test_velocities_are_finite_differences(samples):
    """Stored velocities are central differences of the stored positions."""
    for key in [(f, SAMPLE_SEEDS[1]) for f in FAMILIES]:
        clip = samples[key][0]
        dt = 1.0 / clip.fps
        np.testing.assert_allclose(clip.joint_vel[1:-1], (clip.joint_pos[2:] - clip.joint_pos[:-2]) / (2 * dt),
                                   atol=1e-9)
        np.testing.assert_allclose(clip.body_lin_vel_w[1:-1],
                                   (clip.body_pos_w[2:] - clip.body_pos_w[:-2]) / (2 * dt), atol=1e-9)
        _, _, ang = finite_difference_velocities(clip.fps, clip.joint_pos, clip.body_pos_w, clip.body_quat_w)
        np.testing.assert_allclose(clip.body_ang_vel_w, ang, atol=1e-9)
        # The world-frame angular velocity turns each body's orientation from frame t-1 into frame t+1.
        rotvec = clip.body_ang_vel_w[1:-1] * 2 * dt
        angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
        axis = rotvec / np.maximum(angle, 1e-12)
        turn = np.concatenate([axis * np.sin(angle / 2), np.cos(angle / 2)], axis=-1)
        np.testing.assert_allclose(quat_multiply(turn, clip.body_quat_w[:-2]), clip.body_quat_w[2:], atol=1e-9)


def test_single_support_keeps_com_over_the_stance_foot(samples):
    """In every single-support frame the CoM projection is inside the stance sole, at least 1 cm from its edge."""
    for family in SINGLE_SUPPORT_FAMILIES:
        single_frames = 0
        for seed in SAMPLE_SEEDS:
            clip = samples[(family, seed)][0]
            soles = _sole_points_w(clip)
            contact = soles[..., 2].min(axis=2) - robot_geometry().sole_radius < CONTACT_HEIGHT
            com = _com_w(clip)
            for t in np.flatnonzero(contact.sum(axis=1) == 1):
                stance = int(np.flatnonzero(contact[t])[0])
                assert support_margin(com[t, :2], soles[t, stance, :, :2]) >= 0.01, (family, seed, t)
                single_frames += 1
        assert single_frames > 50, family


def test_generator_refuses_clips_that_fail_a_gate():
    """A clip that fails a gate is never returned: with one attempt an oversized arm motion raises, with more
    attempts the generator shrinks it until it passes."""
    loud = GeneratorConfig(amplitude_scale=3.0)
    with pytest.raises(GateFailure) as failure:
        generate_clip("arms", 0, config=GeneratorConfig(amplitude_scale=3.0, attempt_count=1))
    assert failure.value.failures and failure.value.failures[0]
    clip, report, attempt = generate_clip_and_report("arms", 0, config=loud)
    assert attempt >= 1 and report.violations(loud.gates) == ()
    with pytest.raises(GateFailure, match="CoM margin"):
        generate_clip("squat", 0, config=GeneratorConfig(gates=GateLimits(min_com_margin=0.5), attempt_count=2))


def test_joint_gates_frame_by_frame_agree_with_the_gate_report(samples):
    """The joint gates the IK checks on each new frame find a violation as soon as its frames exist, and none in a
    clip that passes; an attempt stopped by them is reported as such."""
    from unitracker.motion.generator.gates import JointGates

    limits = GateLimits()
    gates = JointGates.of(limits, 50.0, robot_geometry())
    clip, report, _ = samples[("kick", 0)]
    assert all(gates.violation(clip.joint_pos[:k + 1]) is None for k in range(clip.frame_count))
    # The speeds of every frame but the last (which the IK has no next frame for) and every acceleration, exactly.
    measured = np.array([gates.measure(clip.joint_pos[:k + 1]) for k in range(clip.frame_count)])
    assert measured[:, 0].min() == report.min_joint_limit_margin
    assert measured[:, 2].max() == report.max_joint_acceleration
    speed_ratio = np.abs(clip.joint_vel) / gates.speed_limit
    assert measured[:, 1].max() == speed_ratio[:-1].max()
    knee = robot.JOINT_NAMES.index("left_knee_joint")
    # A step of the knee (accelerations), a knee moved at the first frame only (its one-sided speed), a knee
    # beyond its limit.
    for frame, frames, jump, expected in ((40, slice(40, None), 0.2, "joint acceleration"),
                                          (0, slice(0, 1), 0.5, "joint speed"),
                                          (70, slice(70, None), 5.0, "joint limit margin")):
        joint_pos = clip.joint_pos.copy()
        joint_pos[frames, knee] += jump
        bad = clip_from_joints(clip.name, clip.fps, clip.root_pos_w, clip.root_quat_w, joint_pos, source=clip.source,
                               licence=clip.licence, kinematics=robot_geometry().kinematics)
        first = next(k for k in range(bad.frame_count) if gates.violation(joint_pos[:k + 1]) is not None)
        assert first <= frame + 1 and expected in gates.violation(joint_pos[:first + 1])
        assert any(v.startswith(expected) for v in gate_report(bad, limits=limits).violations(limits))
    with pytest.raises(GateFailure, match="where the IK stopped"):
        generate_clip("kick", 0, config=GeneratorConfig(gates=GateLimits(max_joint_acceleration=1.0),
                                                        attempt_count=1))


def test_gates_detect_penetration_slip_and_self_collision(samples):
    """The gate report catches a sunk root, a sliding stance foot and an arm driven into the torso."""
    clip = samples[("idle_sway", 0)][0]
    kin = robot_geometry().kinematics

    def rebuilt(root_pos, joint_pos):
        return clip_from_joints("x", clip.fps, root_pos, clip.root_quat_w, joint_pos, source="test", licence="test",
                                kinematics=kin)

    sunk = clip.root_pos_w - np.array([0.0, 0.0, 0.02])
    assert gate_report(rebuilt(sunk, clip.joint_pos)).max_penetration == pytest.approx(0.02, abs=1e-3)
    sliding = clip.root_pos_w + np.linspace(0.0, 1.0, clip.frame_count)[:, None] * np.array([1.0, 0.0, 0.0])
    report = gate_report(rebuilt(sliding, clip.joint_pos))
    assert report.max_slip > 0.002 and any("slip" in v for v in report.violations())
    hugging = clip.joint_pos.copy()
    hugging[:, robot.JOINT_NAMES.index("left_shoulder_roll_joint")] = -1.5
    hugging[:, robot.JOINT_NAMES.index("left_elbow_joint")] = 0.0
    report = gate_report(rebuilt(clip.root_pos_w, hugging))
    assert report.self_collision_frame_count == clip.frame_count
    assert any("self-collision" in v for v in report.violations())


def test_support_margin():
    """Signed distance to a convex support polygon: positive inside, negative outside."""
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])
    assert support_margin(np.array([0.5, 0.4]), square) == pytest.approx(0.4)
    assert support_margin(np.array([1.5, 0.5]), square) == pytest.approx(-0.5)
    assert support_margin(np.array([2.0, 2.0]), square) == pytest.approx(-np.sqrt(2.0))


def test_vectorised_support_margins_equal_the_scalar_ones():
    """The gates' per-frame support polygons (one sole's outline, or the hull of both, reused across frames while
    it still encloses the corners) give the margins of :func:`support_margin` on the corners themselves."""
    from unitracker.motion.generator.gates import _outline, _polygon_margins, _support_polygons
    from unitracker.motion.generator.profiles import rot_rpy

    geometry = robot_geometry()
    rng = np.random.default_rng(0)
    frame_count = 60
    # Feet that turn, pitch (heel and toe rockers) and move apart, a few frames at a time.
    yaw = np.repeat(rng.uniform(-0.4, 0.4, (frame_count // 6, 2)), 6, axis=0)
    pitch = rng.uniform(-0.3, 0.3, (frame_count, 2)) * (rng.random((frame_count, 1)) < 0.5)
    origin = np.repeat(rng.uniform(-0.2, 0.2, (frame_count // 6, 2, 2)), 6, axis=0) + [[0.0, 0.12], [0.0, -0.12]]
    rotation = rot_rpy(np.zeros_like(pitch), pitch, yaw)  # [T, 2, 3, 3]
    sole_xy = origin[:, :, None] + np.einsum("tfij,fpj->tfpi", rotation, geometry.sole_points_b)[..., :2]
    contact = rng.random((frame_count, 2)) < 0.7
    contact[~contact.any(axis=1), 0] = True
    points = rng.uniform(-0.3, 0.3, (frame_count, 2))
    points[::3] = sole_xy[::3, 0, 0]  # some on a corner

    outline = [_outline(geometry.sole_points_b[f]) for f in range(2)]
    margins = _polygon_margins(points, _support_polygons(sole_xy, contact, outline))
    expected = [support_margin(points[t], np.concatenate([sole_xy[t, f, outline[f]] for f in range(2)
                                                          if contact[t, f]])) for t in range(frame_count)]
    np.testing.assert_allclose(margins, expected, rtol=0.0, atol=1e-10)
    assert (margins > 0).any() and (margins < 0).any()


def test_ik_orientation_error_is_the_world_rotation_from_current_to_target():
    from scipy.spatial.transform import Rotation

    from unitracker.motion.generator.ik import _orientation_error

    rng = np.random.default_rng(1)
    for _ in range(20):
        target, current = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
        error = np.zeros(3)
        _orientation_error(error, target.as_quat(scalar_first=True), current.as_quat(scalar_first=True), np.zeros(3))
        turned = Rotation.from_rotvec(error) * current
        assert (turned.inv() * target).magnitude() < 1e-9
        assert np.linalg.norm(error) <= np.pi + 1e-12


def test_cache_round_trip_gives_identical_arrays(tmp_path, monkeypatch):
    """Cached clips equal fresh ones (the worker processes write them); a cached clip is not regenerated; a corrupt
    cache file is replaced."""
    monkeypatch.setenv("UNITRACKER_CACHE", str(tmp_path))
    families = ("squat", "march")
    fresh = generate_default_clips(seed_count=1, families=families, cache=False)
    written = generate_default_clips(seed_count=1, families=families, workers=2)
    path = cache_root() / "squat" / "000.npz"
    assert path.is_file() and cache_root().name == GENERATOR_VERSION
    assert not list(cache_root().rglob("*.tmp"))

    def no_generation(key, cache):
        raise AssertionError(f"regenerated {key} instead of reading the cache")

    with monkeypatch.context() as m:
        m.setattr(generate_module, "_generate_default", no_generation)
        cached = generate_default_clips(seed_count=1, families=families)
    read_by_workers = generate_default_clips(seed_count=1, families=families, workers=2)
    for a, b, c, d in zip(fresh, written, cached, read_by_workers):
        _assert_same_arrays(a, b)
        _assert_same_arrays(a, c)
        _assert_same_arrays(a, d)
        assert a.name == c.name and a.source == c.source and a.licence == c.licence

    path.write_bytes(b"not an npz file")
    repaired = generate_default_clips(seed_count=1, families=("squat",))
    _assert_same_arrays(fresh[0], repaired[0])
    assert np.load(path)["joint_pos"].shape == fresh[0].joint_pos.shape

    # A file of the same version written by other generator code is not served.
    with np.load(path) as f:
        stale = {k: f[k] for k in f.files}
    stale["source_digest"] = np.array("0" * 16)
    stale["joint_pos"] = np.zeros_like(stale["joint_pos"])
    np.savez(path, **stale)
    _assert_same_arrays(fresh[0], generate_default_clips(seed_count=1, families=("squat",))[0])
    assert str(np.load(path)["source_digest"]) == source_digest()


def test_worker_processes_give_identical_clips():
    """Clips generated in spawned worker processes equal those generated here, in the order asked for, although
    the pool takes the dynamic families first."""
    from unitracker.motion.generator import generate_clips

    keys = [("idle_sway", 0), ("steps", 0), ("hop", 0), ("idle_sway", 1)]
    here = generate_clips(keys, cache=False)
    there = generate_clips(keys, cache=False, workers=2)
    assert [c.name for c in there] == [clip_name(*key) for key in keys]
    for a, b in zip(here, there):
        _assert_same_arrays(a, b)
