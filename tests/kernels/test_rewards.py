"""update_rewards against a NumPy oracle of the reward table, term by term.

Reference frame 0 is placed near the robot (small position, rotation, velocity and joint errors), so that every
tracking kernel ``exp(-mse / σ²)`` lies well inside (0, 1) and a wrong error measure shows.
"""

from __future__ import annotations

import numpy as np
import pytest

from oracle import ACTUATED_COUNT, BODY_COUNT, quat_angle_between, quat_multiply, random_scene, small_rotation
from structs import tracking_data, tracking_model
from unitracker import robot
from unitracker.env.config import RewardConfig
from unitracker.layout import (
    CURRICULUM_TERMS,
    REWARD_TERM_NAMES,
    ROOT_COORD_COUNT,
    ROOT_DOF_COUNT,
    TRACKING_TERMS,
    reward_sigmas,
    reward_weights,
)
from unitracker.kernels.reference import ReferenceBuffers, ReferenceConfig
from unitracker.kernels.rewards import update_rewards
from unitracker.kernels.state import RobotState
from unitracker.kernels.terminations import DoneReason

TOLERANCE = 1e-5
CONTACT_THRESHOLD = 1.0
CURRICULUM = 0.37
DOF_COUNT = 29
R = DoneReason
DONE_REASONS = (R.NONE, R.FALL, R.TRACKING, R.END_OF_CLIP, R.TIME_LIMIT, R.NONFINITE, R.OVERFLOW,
                R.FALL | R.TIME_LIMIT, R.TRACKING | R.OVERFLOW, R.NONE)
ENV_COUNT = len(DONE_REASONS)
FOOT_FORCE_Z = ((-3.0, 0.5), (1.0, 1.01), (50.0, 200.0), (0.0, 0.0), (2.0, -1.0))  # 1.0 is not above the threshold
HINGE_Q = slice(ROOT_COORD_COUNT, None)
HINGE_QD = slice(ROOT_DOF_COUNT, None)


def _f32(x):
    return np.ascontiguousarray(x, dtype=np.float32)


def _inputs(rng: np.random.Generator) -> dict:
    """Robot, reference near it, PD gains with some torques past their limits, actions and foot forces."""
    s = random_scene(rng, ENV_COUNT, future_count=1)
    e = ENV_COUNT
    s["ref_body_pos"][:, 0] = s["body_pos"] + rng.normal(scale=0.1, size=(e, BODY_COUNT, 3))
    turn = small_rotation(rng, (e, BODY_COUNT), 0.4)
    sign = rng.choice([-1.0, 1.0], size=(e, BODY_COUNT, 1))  # q and -q are one orientation
    s["ref_body_quat"][:, 0] = sign * quat_multiply(turn, s["body_quat"])
    s["ref_body_lin_vel"][:, 0] = s["body_lin_vel"] + rng.normal(scale=0.5, size=(e, BODY_COUNT, 3))
    s["ref_body_ang_vel"][:, 0] = s["body_ang_vel"] + rng.normal(scale=1.0, size=(e, BODY_COUNT, 3))
    s["actuated_index"] = np.sort(rng.choice(29, ACTUATED_COUNT, replace=False))
    s["ref_joint_pos"][:, 0] = rng.normal(scale=5.0, size=(e, 29))  # unmapped joints far off: the map matters
    s["ref_joint_vel"][:, 0] = rng.normal(scale=20.0, size=(e, 29))
    s["ref_joint_pos"][:, 0, s["actuated_index"]] = s["joint_q"][:, HINGE_Q] + rng.normal(scale=0.3, size=(e, 23))
    s["ref_joint_vel"][:, 0, s["actuated_index"]] = s["joint_qd"][:, HINGE_QD] + rng.normal(scale=2.0, size=(e, 23))
    s["joint_target_q"] = rng.normal(size=(e, 30))
    s["joint_target_q"][:, HINGE_Q] = s["joint_q"][:, HINGE_Q] + rng.normal(scale=0.5, size=(e, 23))
    s["ke"] = rng.uniform(20.0, 100.0, size=(e, DOF_COUNT))
    s["kd"] = rng.uniform(1.0, 5.0, size=(e, DOF_COUNT))
    s["effort"] = rng.uniform(10.0, 60.0, size=(e, DOF_COUNT))
    s["action"] = rng.normal(size=(e, 23))
    s["feet_force"][:, :, 2] = np.resize(np.array(FOOT_FORCE_Z), (e, 2))
    s["done_reason"] = np.array([int(r) for r in DONE_REASONS], dtype=np.int32)
    s["keypoint_index"] = np.array(robot.index_of(robot.BODY_NAMES, robot.KEYPOINT_BODY_NAMES))
    s["feet_index"] = np.array(robot.index_of(robot.BODY_NAMES, robot.FEET_BODY_NAMES))
    return s


def _run(s: dict, device, curriculum: float = CURRICULUM) -> tuple[np.ndarray, np.ndarray]:
    e = ENV_COUNT
    state = RobotState(e, BODY_COUNT, device)
    for name in ("body_pos", "body_quat", "body_lin_vel", "body_ang_vel"):
        getattr(state, f"{name}_w").assign(_f32(s[name]))
    reference = ReferenceBuffers(e, config=ReferenceConfig(future_count=1), device=device)
    for name in ("body_pos", "body_quat", "body_lin_vel", "body_ang_vel"):
        getattr(reference, f"ref_{name}_w").assign(_f32(s[f"ref_{name}"]))
    reference.ref_joint_pos.assign(_f32(s["ref_joint_pos"]))
    reference.ref_joint_vel.assign(_f32(s["ref_joint_vel"]))
    config = RewardConfig()
    model = tracking_model(
        e, device, reward_weight=np.array(reward_weights(config)), reward_sigma=np.array(reward_sigmas(config)),
        curriculum=np.array([curriculum]), keypoint_index=s["keypoint_index"], feet_index=s["feet_index"],
        actuated_index=s["actuated_index"], contact_threshold=CONTACT_THRESHOLD, joint_target_ke=s["ke"],
        joint_target_kd=s["kd"], joint_effort_limit=s["effort"])
    data = tracking_data(
        e, device, joint_q=s["joint_q"], joint_qd=s["joint_qd"], joint_target_q=s["joint_target_q"],
        feet_force=s["feet_force"], clipped_action=s["action"], last_action=s["last_action"],
        done_reason=s["done_reason"])
    update_rewards(model, data, state, reference)
    return data.reward_terms.numpy(), data.reward.numpy()


def _unclamped_torque(s: dict) -> np.ndarray:
    error = s["joint_target_q"][:, HINGE_Q] - s["joint_q"][:, HINGE_Q]
    return s["ke"][:, HINGE_QD] * error - s["kd"][:, HINGE_QD] * s["joint_qd"][:, HINGE_QD]


def _oracle(s: dict, curriculum: float = CURRICULUM) -> tuple[np.ndarray, np.ndarray]:
    """The reward table: tracking kernels of mean squared errors, scaled penalties, failure-only termination."""
    config = RewardConfig()
    body_err = s["ref_body_pos"][:, 0] - s["body_pos"]
    mse = {
        "keypoint": np.mean(np.sum(body_err[:, s["keypoint_index"]] ** 2, -1), -1),
        "feet": np.mean(np.sum(body_err[:, s["feet_index"]] ** 2, -1), -1),
        "body_rot": np.mean(quat_angle_between(s["body_quat"], s["ref_body_quat"][:, 0]) ** 2, -1),
        "joint_pos": np.mean((s["ref_joint_pos"][:, 0, s["actuated_index"]] - s["joint_q"][:, HINGE_Q]) ** 2, -1),
        "joint_vel": np.mean((s["ref_joint_vel"][:, 0, s["actuated_index"]] - s["joint_qd"][:, HINGE_QD]) ** 2, -1),
        "body_lin_vel": np.mean(np.sum((s["ref_body_lin_vel"][:, 0] - s["body_lin_vel"]) ** 2, -1), -1),
        "body_ang_vel": np.mean(np.sum((s["ref_body_ang_vel"][:, 0] - s["body_ang_vel"]) ** 2, -1), -1),
    }
    value = {name: np.exp(-mse[name] / getattr(config, f"{name}_sigma") ** 2) for name in TRACKING_TERMS}
    value["action_rate"] = curriculum * np.sum((s["action"] - s["last_action"]) ** 2, -1)
    limit = s["effort"][:, HINGE_QD]
    value["torque"] = curriculum * np.sum(np.clip(_unclamped_torque(s), -limit, limit) ** 2, -1)
    feet_speed = np.linalg.norm(s["body_lin_vel"][:, s["feet_index"], :2], axis=-1)
    value["slippage"] = curriculum * np.sum(feet_speed * (s["feet_force"][:, :, 2] > CONTACT_THRESHOLD), -1)
    value["termination"] = ((s["done_reason"] & int(R.FALL | R.TRACKING)) != 0).astype(float)
    terms = np.stack([getattr(config, f"{name}_weight") * value[name] for name in REWARD_TERM_NAMES], axis=-1)
    invalid = (s["done_reason"] & int(R.NONFINITE | R.OVERFLOW)) != 0
    terms[invalid] = 0.0
    return terms, terms.sum(-1)


@pytest.fixture(scope="module")
def inputs() -> dict:
    return _inputs(np.random.default_rng(3))


def test_inputs_exercise_every_term(inputs):
    """Check the data: tracking kernels inside (0.05, 0.95), torques clamped and not, feet in and out of contact."""
    terms, _ = _oracle(inputs)
    valid = (inputs["done_reason"] & int(R.NONFINITE | R.OVERFLOW)) == 0
    weights = np.array(reward_weights(RewardConfig()))
    tracking = terms[valid, :len(TRACKING_TERMS)] / weights[:len(TRACKING_TERMS)]
    assert np.all((tracking > 0.05) & (tracking < 0.95)), tracking
    over = np.abs(_unclamped_torque(inputs)) > inputs["effort"][:, HINGE_QD]
    assert over.any() and not over.all()
    contact = inputs["feet_force"][:, :, 2] > CONTACT_THRESHOLD
    assert contact.any() and not contact.all()


@pytest.mark.parametrize("term", REWARD_TERM_NAMES)
def test_term_matches_oracle(inputs, device, term):
    """Match each weighted term of every env (invalid envs: zero) to the NumPy reward table."""
    got, _ = _run(inputs, device)
    want, _ = _oracle(inputs)
    k = REWARD_TERM_NAMES.index(term)
    np.testing.assert_allclose(got[:, k], want[:, k], atol=TOLERANCE, rtol=TOLERANCE, err_msg=term)


def test_reward_is_the_sum_of_terms(inputs, device):
    """Write the row sum of the weighted terms as the reward, equal to the oracle's."""
    terms, reward = _run(inputs, device)
    np.testing.assert_allclose(reward, terms.sum(-1), atol=TOLERANCE, rtol=TOLERANCE)
    np.testing.assert_allclose(reward, _oracle(inputs)[1], atol=TOLERANCE, rtol=TOLERANCE)


def test_invalid_envs_get_zeros_even_with_nan_state(inputs, device):
    """Write all zeros (no NaN) for NONFINITE and OVERFLOW envs, whose robot state may be garbage."""
    s = dict(inputs)
    s["body_pos"] = inputs["body_pos"].copy()
    s["joint_qd"] = inputs["joint_qd"].copy()
    invalid = (s["done_reason"] & int(R.NONFINITE | R.OVERFLOW)) != 0
    s["body_pos"][invalid] = np.nan
    s["joint_qd"][invalid] = np.inf
    terms, reward = _run(s, device)
    np.testing.assert_array_equal(terms[invalid], 0.0)
    np.testing.assert_array_equal(reward[invalid], 0.0)
    assert np.all(np.isfinite(terms[~invalid]))


def test_termination_only_for_failures(inputs, device):
    """Pay the termination weight for FALL or TRACKING (with a time-out too), not for time-outs or no reason."""
    terms, _ = _run(inputs, device)
    paid = terms[:, REWARD_TERM_NAMES.index("termination")] != 0.0
    expected = [r in (R.FALL, R.TRACKING, R.FALL | R.TIME_LIMIT) for r in DONE_REASONS]
    np.testing.assert_array_equal(paid, expected)


def test_curriculum_scales_exactly_the_regularisation_terms(inputs, device):
    """Scale action rate, torque and slippage by the curriculum; leave tracking and termination unchanged."""
    full, _ = _run(inputs, device, curriculum=1.0)
    scaled, _ = _run(inputs, device, curriculum=CURRICULUM)
    for k, name in enumerate(REWARD_TERM_NAMES):
        factor = CURRICULUM if name in CURRICULUM_TERMS else 1.0
        np.testing.assert_allclose(scaled[:, k], factor * full[:, k], atol=TOLERANCE, rtol=TOLERANCE, err_msg=name)
    assert np.all(np.any(full[:, [REWARD_TERM_NAMES.index(n) for n in CURRICULUM_TERMS]] != 0.0, axis=0))


def test_slippage_counts_only_feet_above_the_contact_threshold(inputs, device):
    """A foot at exactly the threshold does not slip; just above, its horizontal speed is paid."""
    s = dict(inputs)
    s["feet_force"] = inputs["feet_force"].copy()
    k = REWARD_TERM_NAMES.index("slippage")
    s["feet_force"][:, :, 2] = CONTACT_THRESHOLD
    assert np.all(_run(s, device)[0][:, k] == 0.0)
    s["feet_force"][:, 0, 2] = CONTACT_THRESHOLD + 0.01
    speed = np.linalg.norm(inputs["body_lin_vel"][:, inputs["feet_index"][0], :2], axis=-1)
    want = RewardConfig().slippage_weight * CURRICULUM * speed
    valid = (s["done_reason"] & int(R.NONFINITE | R.OVERFLOW)) == 0
    np.testing.assert_allclose(_run(s, device)[0][valid, k], want[valid], atol=TOLERANCE, rtol=TOLERANCE)


def test_weights_follow_the_paper_table_in_term_order():
    """Give the terms the paper's weights, in :data:`REWARD_TERM_NAMES` order, and one sigma per tracking term."""
    config = RewardConfig()
    assert reward_weights(config) == [1.6, 2.1, 0.5, 0.75, 0.5, 0.5, 0.5, -0.5, -1e-6, -1.0, -200.0]
    assert reward_sigmas(config) == [getattr(config, f"{n}_sigma") for n in TRACKING_TERMS]
    assert TRACKING_TERMS == REWARD_TERM_NAMES[:7]
    assert CURRICULUM_TERMS == ("action_rate", "torque", "slippage")  # the regularisation terms, not termination
