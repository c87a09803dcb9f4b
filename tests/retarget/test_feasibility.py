"""The physical-feasibility pass of the paper's filter, with the PD-replay policy at stiff gains."""

from __future__ import annotations

import numpy as np
import pytest

from unitracker import robot
from unitracker.env import teacher_env_config
from unitracker.eval.sweep import reference_replay_policy
from unitracker.motion.filter import FilterConfig
from unitracker.motion.fk import clip_from_joints
from unitracker.retarget.feasibility import paper_filter, physical_feasibility_filter

STIFF = 10.0
"""Gain multiplier at which PD replay holds the G1 up (nominal gains do not, without a policy)."""


def _clip(name: str, frames: int, *, glide_speed: float = 0.0):
    """The default standing pose, optionally with the root gliding forward (no steps: not trackable)."""
    t = np.arange(frames) / 50.0
    joint_pos = np.tile([robot.DEFAULT_JOINT_POS.get(n, 0.0) for n in robot.JOINT_NAMES], (frames, 1))
    root_pos = np.tile([0.0, 0.0, robot.DEFAULT_ROOT_HEIGHT], (frames, 1))
    root_pos[:, 0] += glide_speed * t
    return clip_from_joints(name, 50.0, root_pos, np.tile([0.0, 0.0, 0.0, 1.0], (frames, 1)), joint_pos,
                            source="test", licence="CC0")


@pytest.fixture(scope="module")
def clips():
    return [_clip("stand", 40), _clip("glide", 40, glide_speed=3.0), _clip("carry_box", 40)]


def test_clips_the_policy_cannot_track_are_dropped(clips, device):
    report = physical_feasibility_filter(clips[:2], reference_replay_policy,
                                         env_config=teacher_env_config(2, gain_scale=STIFF), device=device)
    assert [c.name for c in report.kept] == ["stand"]
    assert [d.name for d in report.dropped] == ["glide"]
    assert "failed at frame" in report.dropped[0].reason and "of 40" in report.dropped[0].reason
    stand, glide = report.metrics
    assert stand.success and stand.frames_tracked == 40 and stand.mpkpe_mm < 100.0
    assert not glide.success and glide.frames_tracked < 40
    assert "dropped glide" in report.summary()


def test_paper_filter_runs_names_and_length_first_then_physics(clips, device, tmp_path):
    exclusion = tmp_path / "exclude.txt"
    exclusion.write_text("# user list\nstand\n")
    short = _clip("tiny_walk", 8)
    report = paper_filter(clips + [short], config=FilterConfig(exclusion_file=exclusion),
                          make_policy=reference_replay_policy, env_config=teacher_env_config(1, gain_scale=STIFF),
                          device=device)
    reasons = {d.name: d.reason for d in report.dropped}
    assert reasons["stand"].startswith("user exclusion list")
    assert reasons["carry_box"].startswith("object")
    assert reasons["tiny_walk"] == "8 frames < 10"
    assert reasons["glide"].startswith("not trackable")
    assert report.kept == () and [m.name for m in report.feasibility.metrics] == ["glide"]
    assert list(reasons) == ["stand", "glide", "carry_box", "tiny_walk"]  # input order
