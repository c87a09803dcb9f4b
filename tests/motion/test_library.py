"""The motion library: packing of clips into flat device arrays, read-back, checks and memory report."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from unitracker.motion.clip import MotionClip
from unitracker.motion.fk import G1Kinematics, clip_from_joints
from unitracker.motion.library import MotionLibrary

FLOAT32_TOLERANCE = 1e-6  # relative: the library stores float32
FRAME_COUNTS = (4, 1, 6)


@pytest.fixture(scope="module")
def clips() -> list[MotionClip]:
    """FK-consistent clips of 4, 1 and 6 frames (the single-frame one gets zero velocities)."""
    kinematics = G1Kinematics()
    rng = np.random.default_rng(0)
    out = []
    for c, frame_count in enumerate(FRAME_COUNTS):
        built_count = max(frame_count, 2)  # velocities need two frames
        root_pos = np.array([0.1 * c, 0.0, 0.76]) + 0.01 * rng.normal(size=(built_count, 3))
        root_quat = np.tile([0.0, 0.0, np.sin(0.1 * c), np.cos(0.1 * c)], (built_count, 1))
        joint_pos = 0.1 * rng.normal(size=(built_count, 29))
        clip = clip_from_joints(f"clip{c}", 50.0, root_pos, root_quat, joint_pos, source="test", licence="CC0",
                                kinematics=kinematics)
        if frame_count == 1:
            clip = dataclasses.replace(clip, **{name: getattr(clip, name)[:1] for name in
                                                ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w",
                                                 "body_lin_vel_w", "body_ang_vel_w")})
        out.append(clip)
    return out


def test_clips_pack_frame_major_with_offsets(clips, device):
    """Pack 3 clips: starts are running sums of the frame counts and each clip reads back unchanged."""
    library = MotionLibrary.from_clips(clips, device=device)
    assert library.clip_names == ("clip0", "clip1", "clip2")
    assert (library.clip_count, library.frame_count, library.joint_count, library.body_count) == (3, 11, 29, 30)
    np.testing.assert_array_equal(library.clip_start.numpy(), [0, 4, 5])
    np.testing.assert_array_equal(library.clip_frame_count.numpy(), FRAME_COUNTS)
    np.testing.assert_array_equal(library.clip_fps.numpy(), [50.0, 50.0, 50.0])
    np.testing.assert_allclose(library.clip_duration.numpy(), [3 / 50, 0.0, 5 / 50], rtol=FLOAT32_TOLERANCE)
    assert library.body_quat_w.numpy().shape == (11, 30, 4)
    for index, clip in enumerate(clips):
        back = library.clip(library.clip_index(clip.name))
        assert back.frame_count == clip.frame_count and back.fps == clip.fps
        for name in ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
            np.testing.assert_allclose(getattr(back, name), getattr(clip, name), rtol=FLOAT32_TOLERANCE, atol=1e-6,
                                       err_msg=f"{clip.name}.{name}")
    with pytest.raises(KeyError, match="nope"):
        library.clip_index("nope")


def test_clips_keep_their_own_frame_rate(clips, device):
    """A 25 Hz clip keeps 25 Hz, and its duration is (frames - 1) / 25."""
    slow = dataclasses.replace(clips[2], name="slow", fps=25.0)
    library = MotionLibrary.from_clips([clips[0], slow], device=device)
    np.testing.assert_array_equal(library.clip_fps.numpy(), [50.0, 25.0])
    np.testing.assert_allclose(library.clip_duration.numpy()[1], 5 / 25, rtol=FLOAT32_TOLERANCE)


def test_quaternions_are_renormalised(clips, device):
    """Quaternions off unit norm by 5e-4 are stored with unit norm."""
    scaled = dataclasses.replace(clips[0], body_quat_w=clips[0].body_quat_w * (1.0 + 5e-4))
    quat = MotionLibrary.from_clips([scaled], device=device).body_quat_w.numpy()
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=FLOAT32_TOLERANCE)


def test_memory_report_sums_array_sizes(clips, device):
    """The report gives each array's bytes and their total: 11 frames of float32 joints and bodies, 4 clip tables."""
    report = MotionLibrary.from_clips(clips, device=device).memory_bytes()
    per_frame = 4 * (2 * 29 + 3 * 30 * 3 + 30 * 4)
    assert report["total"] == 11 * per_frame + 4 * 3 * 4
    assert report["total"] == sum(v for k, v in report.items() if k != "total")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda c: dataclasses.replace(c, joint_pos=c.joint_pos[:, :28]), "joint_pos has shape"),
        (lambda c: dataclasses.replace(c, joint_names=tuple(reversed(c.joint_names))), "names differ"),
        (lambda c: dataclasses.replace(c, fps=0.0), "fps must be positive"),
        (lambda c: dataclasses.replace(c, body_pos_w=np.where(np.arange(4)[:, None, None] == 2, np.nan, c.body_pos_w)),
         "body_pos_w is not finite at frame 2"),
        (lambda c: dataclasses.replace(c, body_quat_w=c.body_quat_w * 1.01), "not unit-norm at frame 0"),
    ],
)
def test_bad_clips_are_refused_by_name(clips, device, change, message):
    """Each broken clip raises ValueError naming the clip, the field and, where it applies, the frame."""
    with pytest.raises(ValueError, match=f"clip0.*{message}"):
        MotionLibrary.from_clips([change(clips[0]), clips[1]], device=device)


def test_empty_or_repeated_names_are_refused(clips, device):
    """No clips, or two clips of one name, raise ValueError."""
    with pytest.raises(ValueError, match="at least one clip"):
        MotionLibrary.from_clips([], device=device)
    with pytest.raises(ValueError, match="repeated: \\['clip0'\\]"):
        MotionLibrary.from_clips([clips[0], clips[1], clips[0]], device=device)
