"""update_terminations: each DoneReason bit alone and in combination, and the terminated/truncated/valid/reset flags.

Every env of one batch is a case: a healthy upright robot on its reference, with one or more conditions switched on.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from oracle import BODY_COUNT, quat_from_axis_angle, quat_multiply
from structs import tracking_data, tracking_model
from unitracker import robot
from unitracker.env.config import TerminationConfig
from unitracker.kernels.reference import ReferenceBuffers, ReferenceConfig
from unitracker.kernels.state import RobotState
from unitracker.kernels.terminations import FAILURE_BITS, INVALID_BITS, DoneReason, update_terminations

TOLERANCE = 1e-5
R = DoneReason
CONFIG = TerminationConfig()
KEYPOINTS = np.array(robot.index_of(robot.BODY_NAMES, robot.KEYPOINT_BODY_NAMES))
NON_KEYPOINT = next(b for b in range(BODY_COUNT) if b not in KEYPOINTS)
# Tilt [rad] about a root axis whose projected-gravity component is sin(tilt): 1.0 -> 0.84 falls, 0.9 -> 0.78 not.
FALL_TILT, SAFE_TILT = 1.0, 0.9

CASES = {  # name: (conditions, expected bits)
    "healthy": ({}, R.NONE),
    "tilt_x_fall": ({"tilt": ("x", FALL_TILT)}, R.FALL),
    "tilt_y_fall": ({"tilt": ("y", FALL_TILT)}, R.FALL),
    "tilt_x_safe": ({"tilt": ("x", SAFE_TILT)}, R.NONE),
    "yaw_only": ({"tilt": ("z", 2.0)}, R.NONE),  # a pure yaw never tilts gravity
    "far_keypoints": ({"shift": 0.6}, R.TRACKING),
    "near_keypoints": ({"shift": 0.4}, R.NONE),
    "one_keypoint_far": ({"one_far": 0.4 * len(KEYPOINTS)}, R.NONE),  # mean 0.4 m (root-mean-square 1.5 m)
    "non_keypoint_far": ({"non_keypoint": 10.0}, R.NONE),
    "end_of_clip": ({"ref_done": True}, R.END_OF_CLIP),
    "time_limit": ({"step": CONFIG.max_episode_steps}, R.TIME_LIMIT),
    "before_time_limit": ({"step": CONFIG.max_episode_steps - 1}, R.NONE),
    "nonfinite": ({"nonfinite": True}, R.NONFINITE),
    "overflow": ({"overflow": 4}, R.OVERFLOW),
    "nonfinite_action": ({"action_nonfinite": True}, R.NONFINITE_ACTION),
    "fall_and_nonfinite_action": ({"tilt": ("x", FALL_TILT), "action_nonfinite": True},
                                  R.FALL | R.NONFINITE_ACTION),
    "fall_and_time_limit": ({"tilt": ("y", FALL_TILT), "step": CONFIG.max_episode_steps}, R.FALL | R.TIME_LIMIT),
    "fall_tracking_overflow_clip": ({"tilt": ("x", FALL_TILT), "shift": 0.6, "overflow": 1, "ref_done": True},
                                    R.FALL | R.TRACKING | R.OVERFLOW | R.END_OF_CLIP),
}


def _build(cases: dict, rng: np.random.Generator) -> dict:
    e = len(cases)
    pos = rng.normal(size=(e, BODY_COUNT, 3)) + [0.0, 0.0, 0.8]
    yaw = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi, (e, BODY_COUNT)))
    data = {"pos": pos, "quat": yaw, "ref_pos": pos + rng.normal(scale=0.01, size=pos.shape),
            "finite": np.ones(e, bool), "action_finite": np.ones(e, bool), "overflow": np.zeros(e, np.int32),
            "ref_done": np.zeros(e, bool),
            "step": np.full(e, 3, np.int32)}
    axes = {"x": [1.0, 0.0, 0.0], "y": [0.0, 1.0, 0.0], "z": [0.0, 0.0, 1.0]}
    for i, (conditions, _) in enumerate(cases.values()):
        if "tilt" in conditions:
            axis, angle = conditions["tilt"]
            data["quat"][i, 0] = quat_multiply(yaw[i, 0], quat_from_axis_angle(np.array(axes[axis]), np.array(angle)))
        direction = rng.normal(size=(len(KEYPOINTS), 3))
        direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
        if "shift" in conditions:
            data["ref_pos"][i, KEYPOINTS] = data["pos"][i, KEYPOINTS] + conditions["shift"] * direction
        if "one_far" in conditions:
            data["ref_pos"][i, KEYPOINTS] = data["pos"][i, KEYPOINTS]
            data["ref_pos"][i, KEYPOINTS[3]] += conditions["one_far"] * direction[0]
        if "non_keypoint" in conditions:
            data["ref_pos"][i, NON_KEYPOINT] += conditions["non_keypoint"]
        if conditions.get("nonfinite"):
            data["finite"][i] = False
            data["pos"][i] = np.nan
        data["action_finite"][i] = not conditions.get("action_nonfinite", False)
        data["overflow"][i] = conditions.get("overflow", 0)
        data["ref_done"][i] = conditions.get("ref_done", False)
        data["step"][i] = conditions.get("step", 3)
    return data


def _run(data: dict, device, config: TerminationConfig = CONFIG) -> dict:
    e = len(data["finite"])
    state = RobotState(e, BODY_COUNT, device)
    state.body_pos_w.assign(data["pos"].astype(np.float32))
    state.body_quat_w.assign(data["quat"].astype(np.float32))
    state.finite.assign(data["finite"])
    reference = ReferenceBuffers(e, config=ReferenceConfig(future_count=1), device=device)
    ref_pos = np.repeat(data["ref_pos"][:, None], 2, axis=1)
    ref_pos[:, 1] += 5.0  # frame 1 is the future: never compared
    reference.ref_body_pos_w.assign(ref_pos.astype(np.float32))
    reference.ref_done.assign(data["ref_done"])
    model = tracking_model(e, device, keypoint_index=KEYPOINTS, gravity_xy_limit=config.gravity_xy_limit,
                           keypoint_distance_limit=config.keypoint_distance_limit,
                           max_episode_steps=config.max_episode_steps, early_termination=config.early_termination)
    d = tracking_data(e, device, action_finite=data["action_finite"], overflow=data["overflow"],
                      episode_step=data["step"], valid=np.zeros(e, bool))
    update_terminations(model, d, state, reference)
    out = {"distance": d.keypoint_distance, "reason": d.done_reason, "terminated": d.terminated,
           "truncated": d.truncated, "valid": d.valid, "reset": d.reset_mask}
    return {name: value.numpy() for name, value in out.items()}


@pytest.fixture(scope="module")
def batch() -> dict:
    return _build(CASES, np.random.default_rng(0))


@pytest.mark.parametrize("case", list(CASES))
def test_done_reason_bits(batch, device, case):
    """Set exactly the bits of each condition, alone and combined."""
    out = _run(batch, device)
    i = list(CASES).index(case)
    assert R(int(out["reason"][i])) == CASES[case][1]


def test_flags_follow_the_bits(batch, device):
    """terminated = failure and valid; truncated = any other end; valid = no invalid bit; reset = any bit."""
    out = _run(batch, device)
    reason = out["reason"]
    failed = (reason & int(R.FALL | R.TRACKING)) != 0
    invalid = (reason & int(R.NONFINITE_ACTION | R.NONFINITE | R.OVERFLOW)) != 0
    np.testing.assert_array_equal(out["terminated"], failed & ~invalid)
    np.testing.assert_array_equal(out["truncated"], (reason != 0) & ~(failed & ~invalid))
    np.testing.assert_array_equal(out["valid"], ~invalid)
    np.testing.assert_array_equal(out["reset"], reason != 0)
    assert int(FAILURE_BITS) == int(R.FALL | R.TRACKING) and int(INVALID_BITS) == int(R.NONFINITE_ACTION | R.NONFINITE
                                                                                       | R.OVERFLOW)


def test_flags_of_named_cases(batch, device):
    """A fall with a time-out terminates; a fall with an overflow does not (invalid); time-outs truncate."""
    out = _run(batch, device)
    names = list(CASES)
    expect = {  # name: (terminated, truncated, valid, reset)
        "healthy": (False, False, True, False),
        "tilt_y_fall": (True, False, True, True),
        "fall_and_time_limit": (True, False, True, True),
        "time_limit": (False, True, True, True),
        "end_of_clip": (False, True, True, True),
        "nonfinite": (False, True, False, True),
        "fall_and_nonfinite_action": (False, True, False, True),
        "fall_tracking_overflow_clip": (False, True, False, True),
    }
    for name, flags in expect.items():
        i = names.index(name)
        got = tuple(bool(out[k][i]) for k in ("terminated", "truncated", "valid", "reset"))
        assert got == flags, name


def test_keypoint_distance_is_the_mean_link_distance(batch, device):
    """Write the mean over the 14 keypoints of the world-frame distance to reference frame 0."""
    out = _run(batch, device)
    want = np.mean(np.linalg.norm(batch["ref_pos"][:, KEYPOINTS] - batch["pos"][:, KEYPOINTS], axis=-1), axis=-1)
    finite = batch["finite"]
    np.testing.assert_allclose(out["distance"][finite], want[finite], atol=TOLERANCE, rtol=TOLERANCE)


def test_early_termination_off_keeps_only_time_outs_and_guards(batch, device):
    """With early termination off, falls and tracking losses set no bit; time-outs and guards still do."""
    out = _run(batch, device, dataclasses.replace(CONFIG, early_termination=False))
    for i, (_, bits) in enumerate(CASES.values()):
        assert R(int(out["reason"][i])) == bits & ~(R.FALL | R.TRACKING)
    assert not out["terminated"].any()
