"""Layouts of the tracking env's vectors, each defined once as named offsets and sizes.

The layouts are: the free joint's root coordinates, the teacher, critic and student observations, the privileged
vector of randomised parameters and the reward terms. Offsets are plain ints. The Warp kernels read them as
compile-time constants; the ONNX exporter, the MuJoCo observation builder and the tests read the same names.

This module imports no Warp, so that the host side (NumPy, MuJoCo, onnxruntime) can use it. Sizes follow the
robot tables: 30 bodies (:data:`unitracker.robot.BODY_NAMES`), 23 actuated joints
(:data:`unitracker.robot.ACTUATED_JOINT_NAMES`), 2 feet. Quaternions are (x, y, z, w). A 6-D rotation is the
first column of the rotation matrix, then the second.
"""

from __future__ import annotations

from dataclasses import dataclass

from unitracker import robot

__all__ = [
    "BODY_ANG_VEL",
    "BODY_COUNT",
    "BODY_LIN_VEL",
    "BODY_POS",
    "BODY_ROT",
    "BODY_SIZE",
    "CRITIC_FEET_FORCE",
    "CRITIC_PRIVILEGED",
    "CRITIC_SIZE",
    "CRITIC_TIME_LEFT",
    "CURRICULUM_TERMS",
    "CURRICULUM_TERM_BITS",
    "FEET_COUNT",
    "FEET_FORCE_SCALE",
    "FUTURE_BODY_POS",
    "FUTURE_FIELDS",
    "FUTURE_FRAME_SIZE",
    "FUTURE_ROOT_ANG_VEL",
    "FUTURE_ROOT_HEIGHT",
    "FUTURE_ROOT_LIN_VEL",
    "FUTURE_ROOT_ROT",
    "GOAL_ANG_VEL",
    "GOAL_LIN_VEL",
    "GOAL_POS",
    "GOAL_ROOT_POS",
    "GOAL_ROOT_ROT",
    "GOAL_ROT",
    "GOAL_SIZE",
    "JOINT_COUNT",
    "PRIVILEGED_ACTION_DELAY",
    "PRIVILEGED_COM_OFFSET",
    "PRIVILEGED_FRICTION",
    "PRIVILEGED_KD_SCALE",
    "PRIVILEGED_KP_SCALE",
    "PRIVILEGED_MASS_SCALE",
    "PRIVILEGED_SIZE",
    "PROPRIO_GRAVITY",
    "PROPRIO_FIELDS",
    "PROPRIO_JOINT_POS",
    "PROPRIO_JOINT_VEL",
    "PROPRIO_LAST_ACTION",
    "PROPRIO_ROOT_ANG_VEL",
    "PROPRIO_SIZE",
    "REWARD_ACTION_RATE",
    "REWARD_BODY_ANG_VEL",
    "REWARD_BODY_LIN_VEL",
    "REWARD_BODY_ROT",
    "REWARD_FEET",
    "REWARD_JOINT_POS",
    "REWARD_JOINT_VEL",
    "REWARD_KEYPOINT",
    "REWARD_SLIPPAGE",
    "REWARD_TERMINATION",
    "REWARD_TERM_COUNT",
    "REWARD_TERM_NAMES",
    "REWARD_TORQUE",
    "ROOT_ANG_VEL",
    "ROOT_COORD_COUNT",
    "ROOT_DOF_COUNT",
    "ROOT_LIN_VEL",
    "ROOT_POS",
    "ROOT_QUAT",
    "TEACHER_BODY",
    "TEACHER_GOAL",
    "TEACHER_GOAL_JOINT_POS",
    "TEACHER_JOINT_POS",
    "TEACHER_JOINT_VEL",
    "TEACHER_LAST_ACTION",
    "TEACHER_ROOT_HEIGHT",
    "TEACHER_SIZE",
    "TRACKING_TERMS",
    "TRACKING_TERM_COUNT",
    "ObsLayout",
    "reward_sigmas",
    "reward_weights",
]

BODY_COUNT = len(robot.BODY_NAMES)
"""Bodies of the G1 (30), in :data:`unitracker.robot.BODY_NAMES` order."""
JOINT_COUNT = len(robot.ACTUATED_JOINT_NAMES)
"""Actuated joints of the G1 (23), in :data:`unitracker.robot.ACTUATED_JOINT_NAMES` order."""
FEET_COUNT = len(robot.FEET_BODY_NAMES)
"""Feet (2), in :data:`unitracker.robot.FEET_BODY_NAMES` order."""

# Root coordinates ----------------------------------------------------------------------------------------------------
# A world's joint_q [30] is the free joint's 7 coordinates, then the 23 hinge angles [rad]; its joint_qd [29] is the
# free joint's 6 velocities, then the 23 hinge rates [rad/s].

ROOT_POS = 0
"""``joint_q[0:3]``: root position [m], world frame."""
ROOT_QUAT = 3
"""``joint_q[3:7]``: root orientation, quaternion (x, y, z, w)."""
ROOT_COORD_COUNT = 7
"""Free-joint coordinates: hinge ``j`` is ``joint_q[ROOT_COORD_COUNT + j]``."""
ROOT_LIN_VEL = 0
"""``joint_qd[0:3]``: root centre-of-mass linear velocity [m/s], world frame."""
ROOT_ANG_VEL = 3
"""``joint_qd[3:6]``: root angular velocity [rad/s], world frame."""
ROOT_DOF_COUNT = 6
"""Free-joint velocities: hinge ``j`` is ``joint_qd[ROOT_DOF_COUNT + j]``."""

# Teacher observation -------------------------------------------------------------------------------------------------
# Frames: _r is the robot's current root frame R_root. Per body b of 30 the body block, then the three joint blocks,
# then per body the goal block against reference frame t+1, then the goal joints.

TEACHER_ROOT_HEIGHT = 0
"""Pelvis z [m] (1)."""
TEACHER_BODY = 1
"""Start of the body blocks: body ``b``'s block starts at ``TEACHER_BODY + b * BODY_SIZE``."""
BODY_POS = 0
"""In a body block: ``R_rootᵀ(p_b − p_root)`` [m] (3)."""
BODY_ROT = 3
"""In a body block: ``6d(q_rootᵀ q_b)`` (6)."""
BODY_LIN_VEL = 9
"""In a body block: ``R_rootᵀ v_b`` [m/s], link origin (3)."""
BODY_ANG_VEL = 12
"""In a body block: ``R_rootᵀ ω_b`` [rad/s] (3)."""
BODY_SIZE = 15
"""Entries of a body block."""
TEACHER_JOINT_POS = TEACHER_BODY + BODY_COUNT * BODY_SIZE
"""``q − q_default`` [rad] (23)."""
TEACHER_JOINT_VEL = TEACHER_JOINT_POS + JOINT_COUNT
"""``q̇`` [rad/s] (23)."""
TEACHER_LAST_ACTION = TEACHER_JOINT_VEL + JOINT_COUNT
"""``a_{t−1}``, the clipped action commanded at the previous step (23)."""
TEACHER_GOAL = TEACHER_LAST_ACTION + JOINT_COUNT
"""Start of the goal blocks: body ``b``'s block starts at ``TEACHER_GOAL + b * GOAL_SIZE``."""
GOAL_POS = 0
"""In a goal block: ``R_rootᵀ(p̂_b − p_b)`` [m] (3)."""
GOAL_ROT = 3
"""In a goal block: ``6d(q_bᵀ q̂_b)`` (6)."""
GOAL_LIN_VEL = 9
"""In a goal block: ``R_rootᵀ(v̂_b − v_b)`` [m/s] (3)."""
GOAL_ANG_VEL = 12
"""In a goal block: ``R_rootᵀ(ω̂_b − ω_b)`` [rad/s] (3)."""
GOAL_ROOT_POS = 15
"""In a goal block: ``R_rootᵀ(p̂_b − p_root)`` [m] (3)."""
GOAL_ROOT_ROT = 18
"""In a goal block: ``6d(q_rootᵀ q̂_b)`` (6)."""
GOAL_SIZE = 24
"""Entries of a goal block."""
TEACHER_GOAL_JOINT_POS = TEACHER_GOAL + BODY_COUNT * GOAL_SIZE
"""``q̂ − q`` [rad] against reference frame t+1 (23)."""
TEACHER_SIZE = TEACHER_GOAL_JOINT_POS + JOINT_COUNT
"""Entries of the teacher observation (1263)."""

# Privileged vector ---------------------------------------------------------------------------------------------------
# The env's randomised parameters (written by unitracker.kernels.randomization), as the critic sees them.

PRIVILEGED_FRICTION = 0
"""Sliding friction of the robot's shapes (1)."""
PRIVILEGED_MASS_SCALE = 1
"""Mean link-mass scale (1)."""
PRIVILEGED_COM_OFFSET = 2
"""Torso centre-of-mass offset [m], torso frame (3)."""
PRIVILEGED_KP_SCALE = 5
"""Mean kp scale (1)."""
PRIVILEGED_KD_SCALE = 6
"""Mean kd scale (1)."""
PRIVILEGED_ACTION_DELAY = 7
"""Action delay [control steps] (1)."""
PRIVILEGED_SIZE = 8
"""Entries of the privileged vector."""

# Critic observation --------------------------------------------------------------------------------------------------

CRITIC_FEET_FORCE = TEACHER_SIZE
"""After the teacher observation: contact force per foot in the root frame / 100 N (3 per foot)."""
CRITIC_PRIVILEGED = CRITIC_FEET_FORCE + 3 * FEET_COUNT
"""The privileged vector (8)."""
CRITIC_TIME_LEFT = CRITIC_PRIVILEGED + PRIVILEGED_SIZE
"""Clip time left [s], clipped to [0, 1] (1)."""
CRITIC_SIZE = CRITIC_TIME_LEFT + 1
"""Entries of the critic observation (1278)."""
FEET_FORCE_SCALE = 100.0
"""[N] per unit of the critic's foot forces."""

# Student observation -------------------------------------------------------------------------------------------------
# history_length proprio steps, oldest first, then future_count frames k = 1..K of the reference.

PROPRIO_JOINT_POS = 0
"""In a proprio step: ``q − q_default`` [rad] (23)."""
PROPRIO_JOINT_VEL = PROPRIO_JOINT_POS + JOINT_COUNT
"""In a proprio step: ``q̇`` [rad/s] (23)."""
PROPRIO_ROOT_ANG_VEL = PROPRIO_JOINT_VEL + JOINT_COUNT
"""In a proprio step: ``R_rootᵀ ω_root`` [rad/s] (3)."""
PROPRIO_GRAVITY = PROPRIO_ROOT_ANG_VEL + 3
"""In a proprio step: ``R_rootᵀ (0, 0, −1)``, projected gravity (3)."""
PROPRIO_LAST_ACTION = PROPRIO_GRAVITY + 3
"""In a proprio step: ``a_{t−1}`` (23)."""
PROPRIO_SIZE = PROPRIO_LAST_ACTION + JOINT_COUNT
"""Entries of a proprio step (75)."""
PROPRIO_FIELDS = (PROPRIO_JOINT_POS, PROPRIO_JOINT_VEL, PROPRIO_ROOT_ANG_VEL, PROPRIO_GRAVITY, PROPRIO_LAST_ACTION)
"""Starts of the proprio fields in order; also the groups of :attr:`unitracker.env.config.ObsConfig.noise_scales`."""

FUTURE_ROOT_HEIGHT = 0
"""In a future frame: reference pelvis z [m], world frame (1)."""
FUTURE_ROOT_ROT = 1
"""In a future frame: ``6d(q_rootᵀ q̂_root)``, current root frame (6)."""
FUTURE_ROOT_LIN_VEL = 7
"""In a future frame: ``R_rootᵀ v̂_root`` [m/s], link origin (3)."""
FUTURE_ROOT_ANG_VEL = 10
"""In a future frame: ``R_rootᵀ ω̂_root`` [rad/s] (3)."""
FUTURE_BODY_POS = 13
"""In a future frame: ``R̂_rootᵀ(p̂_b − p̂_root)`` [m] per body, *reference* root frame (3 per body)."""
FUTURE_FRAME_SIZE = FUTURE_BODY_POS + 3 * BODY_COUNT
"""Entries of a future frame (103)."""
FUTURE_FIELDS = (FUTURE_ROOT_HEIGHT, FUTURE_ROOT_ROT, FUTURE_ROOT_LIN_VEL, FUTURE_ROOT_ANG_VEL, FUTURE_BODY_POS)
"""Starts of the future-frame fields in order."""

# Reward terms --------------------------------------------------------------------------------------------------------

TRACKING_TERMS: tuple[str, ...] = (
    "keypoint", "feet", "body_rot", "joint_pos", "joint_vel", "body_lin_vel", "body_ang_vel",
)
"""The ``exp(−mse / σ²)`` terms, first in the reward vector; term ``t`` has width ``sigma[t]``."""
REWARD_TERM_NAMES: tuple[str, ...] = TRACKING_TERMS + ("action_rate", "torque", "slippage", "termination")
"""Columns of the reward-term vector, in order."""
CURRICULUM_TERMS: tuple[str, ...] = ("action_rate", "torque", "slippage")
"""Terms whose value is multiplied by the curriculum scale (regularisation and penalties; not the termination)."""
REWARD_KEYPOINT = REWARD_TERM_NAMES.index("keypoint")
REWARD_FEET = REWARD_TERM_NAMES.index("feet")
REWARD_BODY_ROT = REWARD_TERM_NAMES.index("body_rot")
REWARD_JOINT_POS = REWARD_TERM_NAMES.index("joint_pos")
REWARD_JOINT_VEL = REWARD_TERM_NAMES.index("joint_vel")
REWARD_BODY_LIN_VEL = REWARD_TERM_NAMES.index("body_lin_vel")
REWARD_BODY_ANG_VEL = REWARD_TERM_NAMES.index("body_ang_vel")
REWARD_ACTION_RATE = REWARD_TERM_NAMES.index("action_rate")
REWARD_TORQUE = REWARD_TERM_NAMES.index("torque")
REWARD_SLIPPAGE = REWARD_TERM_NAMES.index("slippage")
REWARD_TERMINATION = REWARD_TERM_NAMES.index("termination")
REWARD_TERM_COUNT = len(REWARD_TERM_NAMES)
"""Entries of the reward-term vector (11)."""
TRACKING_TERM_COUNT = len(TRACKING_TERMS)
"""Tracking terms, and widths (7)."""
CURRICULUM_TERM_BITS = sum(1 << REWARD_TERM_NAMES.index(name) for name in CURRICULUM_TERMS)
"""Bit ``t`` set for each term of :data:`CURRICULUM_TERMS` (for the kernels, which cannot read a tuple)."""


def reward_weights(config) -> list[float]:
    """The weights of a :class:`unitracker.env.config.RewardConfig` in :data:`REWARD_TERM_NAMES` order."""
    return [getattr(config, f"{name}_weight") for name in REWARD_TERM_NAMES]


def reward_sigmas(config) -> list[float]:
    """The widths of a :class:`unitracker.env.config.RewardConfig` in :data:`TRACKING_TERMS` order."""
    return [getattr(config, f"{name}_sigma") for name in TRACKING_TERMS]


@dataclass(frozen=True)
class ObsLayout:
    """Sizes of the observation vectors for given history and future windows.

    The teacher and critic observations do not depend on the windows; the student's does.
    """

    history_length: int
    """Proprio steps in the student observation."""
    future_count: int
    """Future reference frames in the student observation."""

    @property
    def body_count(self) -> int:
        return BODY_COUNT

    @property
    def joint_count(self) -> int:
        return JOINT_COUNT

    @property
    def teacher_size(self) -> int:
        return TEACHER_SIZE

    @property
    def critic_size(self) -> int:
        return CRITIC_SIZE

    @property
    def proprio_size(self) -> int:
        return PROPRIO_SIZE

    @property
    def future_frame_size(self) -> int:
        return FUTURE_FRAME_SIZE

    @property
    def student_future(self) -> int:
        """Offset of the first future frame in the student observation (after the history)."""
        return self.history_length * PROPRIO_SIZE

    @property
    def student_size(self) -> int:
        return self.student_future + self.future_count * FUTURE_FRAME_SIZE

    def describe(self) -> dict:
        """The layout as plain data (for checkpoints and ONNX metadata)."""
        return {"teacher": self.teacher_size, "critic": self.critic_size, "student": self.student_size,
                "history_length": self.history_length, "future_count": self.future_count,
                "proprio_size": self.proprio_size, "future_frame_size": self.future_frame_size,
                "body_count": self.body_count, "joint_count": self.joint_count}
