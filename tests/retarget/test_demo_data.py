"""holosoma-retargeting's demo joints (OMOMO, climbing mocap): reading, targets, retargeting, and the filter."""

from __future__ import annotations

import io

import numpy as np
import pytest

from unitracker.motion.filter import filter_clips
from unitracker.motion.validate import MotionFileError
from unitracker.retarget.correspondence import correspondence_index, g1_height
from unitracker.retarget.demo_data import joint_sequence_targets, read_climb_mocap
from unitracker.retarget.pipeline import RetargetJob, retarget_jobs


def test_demo_sequences_have_their_documented_layouts(demo):
    names = [s.name for s in demo.sequences]
    assert names[:2] == ["omomo/sub10_largebox_049", "omomo/sub3_largebox_003"]
    assert [n for n in names if n.startswith("climb/")] == [f"climb/mocap_climb_seq_{k}" for k in range(5)]
    omomo, climb = demo.sequences[1], demo.sequences[2]
    assert omomo.positions.shape == (196, 52, 3) and omomo.fps == 30.0
    assert omomo.human_height == pytest.approx(1.941, abs=1e-3)  # height_dict.pkl's sub3
    np.testing.assert_allclose(omomo.positions[:, 0].mean(0)[2], 0.95, atol=0.1)  # pelvis ~hip height, z up
    assert climb.positions.shape[1:] == (53, 3) and climb.human_height == 1.78


def test_targets_are_scaled_to_the_g1_and_grounded(demo):
    omomo = demo.sequences[1]
    targets = joint_sequence_targets(omomo)
    assert targets.shape == (int((196 - 1) / 30 * 50) + 1, 16, 3)
    head, pelvis = targets[:, correspondence_index("head")], targets[:, correspondence_index("pelvis")]
    ratio = g1_height() / omomo.human_height
    raw_head = omomo.positions[:, omomo.skeleton.joint_names.index("Head")]
    assert np.median(head[:, 2] - pelvis[:, 2]) == pytest.approx(
        ratio * np.median(raw_head[:, 2] - omomo.positions[:, 0, 2]), rel=0.05)
    feet = targets[:, [correspondence_index(n) for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]]
    assert 0.0 < feet[..., 2].min() < 0.04


def test_demo_clips_retarget_and_the_filter_drops_them(demo):
    """Every demo clip involves a box or climbing: retargeted (2 s excerpts) and then dropped."""
    picks = [demo.sequences[1], demo.sequences[2]]  # OMOMO largebox, climb
    jobs = [RetargetJob(s.name, joint_sequence_targets(s)[:100], s.source, s.licence) for s in picks]
    outcomes = retarget_jobs(jobs)
    clips = []
    for job, outcome in zip(jobs, outcomes):
        assert not isinstance(outcome, Exception), outcome
        assert outcome.clip.frame_count == 100 and outcome.clip.licence == "research-only"
        # Without a body model the proportions stay the human's: centimetres off (65 and 32 mm measured), not metres.
        assert outcome.result.link_error_mm < 90.0
        clips.append(outcome.clip)
    report = filter_clips(clips)
    assert not report.kept
    reasons = {d.name: d.reason for d in report.dropped}
    assert reasons["omomo/sub3_largebox_003"].startswith("object")
    assert reasons["climb/mocap_climb_seq_0"].startswith("terrain")


def test_bad_joint_files_are_refused():
    buffer = io.BytesIO()
    np.save(buffer, np.zeros((10, 52, 3), dtype=np.float32))
    with pytest.raises(MotionFileError, match=r"x.npy: array of shape \(10, 52, 3\), expected \[T, 53, 3\]"):
        read_climb_mocap(buffer.getvalue(), origin="x.npy")
    with pytest.raises(MotionFileError, match="not an npy array"):
        read_climb_mocap(b"garbage", origin="y.npy")
