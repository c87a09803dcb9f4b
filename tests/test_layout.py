"""The named layouts: fields tile their vectors in the documented order and sizes, and the host side can read them."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from unitracker import robot
from unitracker import layout as L


def _sizes(starts: list[int], stop: int) -> list[int]:
    bounds = np.array(starts + [stop])
    assert np.all(np.diff(bounds) > 0), f"fields out of order: {bounds}"
    return np.diff(bounds).tolist()


def test_root_coordinates():
    """Position then (x, y, z, w) quaternion; linear then angular velocity; hinges after them."""
    assert _sizes([L.ROOT_POS, L.ROOT_QUAT], L.ROOT_COORD_COUNT) == [3, 4]
    assert _sizes([L.ROOT_LIN_VEL, L.ROOT_ANG_VEL], L.ROOT_DOF_COUNT) == [3, 3]
    assert L.ROOT_POS == L.ROOT_LIN_VEL == 0


def test_teacher_blocks_tile_the_vector():
    """Root height, 30 body blocks of 15, three joint blocks, 30 goal blocks of 24, goal joints."""
    starts = [L.TEACHER_ROOT_HEIGHT, L.TEACHER_BODY, L.TEACHER_JOINT_POS, L.TEACHER_JOINT_VEL, L.TEACHER_LAST_ACTION,
              L.TEACHER_GOAL, L.TEACHER_GOAL_JOINT_POS]
    assert _sizes(starts, L.TEACHER_SIZE) == [1, 30 * 15, 23, 23, 23, 30 * 24, 23]
    assert _sizes([L.BODY_POS, L.BODY_ROT, L.BODY_LIN_VEL, L.BODY_ANG_VEL], L.BODY_SIZE) == [3, 6, 3, 3]
    goal = [L.GOAL_POS, L.GOAL_ROT, L.GOAL_LIN_VEL, L.GOAL_ANG_VEL, L.GOAL_ROOT_POS, L.GOAL_ROOT_ROT]
    assert _sizes(goal, L.GOAL_SIZE) == [3, 6, 3, 3, 3, 6]


def test_critic_and_privileged_blocks():
    """The teacher, feet forces (3 per foot), the privileged vector of 8, the time left."""
    assert _sizes([0, L.CRITIC_FEET_FORCE, L.CRITIC_PRIVILEGED, L.CRITIC_TIME_LEFT], L.CRITIC_SIZE) == [
        L.TEACHER_SIZE, 3 * len(robot.FEET_BODY_NAMES), L.PRIVILEGED_SIZE, 1]
    privileged = [L.PRIVILEGED_FRICTION, L.PRIVILEGED_MASS_SCALE, L.PRIVILEGED_COM_OFFSET, L.PRIVILEGED_KP_SCALE,
                  L.PRIVILEGED_KD_SCALE, L.PRIVILEGED_ACTION_DELAY]
    assert _sizes(privileged, L.PRIVILEGED_SIZE) == [1, 1, 3, 1, 1, 1]


def test_student_blocks():
    """Proprio: joint pos, joint vel, root angular velocity, gravity, action; future frame: height, 6-D rotation,
    velocities, 30 body positions."""
    assert _sizes(list(L.PROPRIO_FIELDS), L.PROPRIO_SIZE) == [23, 23, 3, 3, 23]
    assert _sizes(list(L.FUTURE_FIELDS), L.FUTURE_FRAME_SIZE) == [1, 6, 3, 3, 3 * 30]
    layout = L.ObsLayout(history_length=4, future_count=2)
    assert layout.student_future == 4 * L.PROPRIO_SIZE
    assert layout.student_size == 4 * L.PROPRIO_SIZE + 2 * L.FUTURE_FRAME_SIZE


def test_reward_terms():
    """Tracking terms first, then the penalties; the curriculum bits name exactly the curriculum terms."""
    assert L.REWARD_TERM_NAMES[:L.TRACKING_TERM_COUNT] == L.TRACKING_TERMS
    assert L.REWARD_TERM_COUNT == len(set(L.REWARD_TERM_NAMES)) == 11
    named = [L.REWARD_KEYPOINT, L.REWARD_FEET, L.REWARD_BODY_ROT, L.REWARD_JOINT_POS, L.REWARD_JOINT_VEL,
             L.REWARD_BODY_LIN_VEL, L.REWARD_BODY_ANG_VEL, L.REWARD_ACTION_RATE, L.REWARD_TORQUE, L.REWARD_SLIPPAGE,
             L.REWARD_TERMINATION]
    assert named == list(range(L.REWARD_TERM_COUNT))
    scaled = [name for t, name in enumerate(L.REWARD_TERM_NAMES) if L.CURRICULUM_TERM_BITS >> t & 1]
    assert tuple(scaled) == L.CURRICULUM_TERMS


def test_onnx_contract_reads_the_layout():
    """The exported observation layout's field sizes are the layout's."""
    from unitracker.export.contract import observation_layout

    exported = observation_layout(2, 3, control_rate_hz=50.0)
    assert [f["size"] for f in exported["proprio_fields"]] == _sizes(list(L.PROPRIO_FIELDS), L.PROPRIO_SIZE)
    assert [f["size"] for f in exported["future_fields"]] == _sizes(list(L.FUTURE_FIELDS), L.FUTURE_FRAME_SIZE)
    assert exported["size"] == L.ObsLayout(2, 3).student_size


def test_layout_imports_no_warp():
    """The host side (ONNX, MuJoCo) reads the layout without Warp."""
    code = "import sys, unitracker.layout; print('warp' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout == "False\n"
