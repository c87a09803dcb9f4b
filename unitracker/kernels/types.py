"""The two structs the launchers of the env's kernels take: the tracking model and the tracking data.

As in mujoco_warp's ``kinematics(m: Model, d: Data)``, a launcher reads constants from a :class:`TrackingModel` and
per-env buffers from a :class:`TrackingData`, beside the :class:`unitracker.kernels.state.RobotState` and the
:class:`unitracker.kernels.reference.ReferenceBuffers` it needs. ``E`` is the env count. Entries follow
:mod:`unitracker.layout`. Both structs are frozen: a captured graph keeps the pointers it was recorded with, so
write into the arrays, never replace them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from unitracker import robot
from unitracker.layout import (
    FEET_COUNT,
    JOINT_COUNT,
    PRIVILEGED_SIZE,
    REWARD_TERM_COUNT,
    ROOT_COORD_COUNT,
    ROOT_DOF_COUNT,
    ObsLayout,
    reward_sigmas,
    reward_weights,
)

__all__ = ["TrackingData", "TrackingModel"]


@dataclass(frozen=True)
class TrackingModel:
    """What the kernels read and a step does not change: indices, weights, widths and limits, on one device.

    The per-world fields are views of the Newton model's arrays: randomisation rewrites them in place between
    rollouts, and every kernel reads world ``env % shape[0]``.
    """

    # Indices:
    actuated_index: wp.array[wp.int32]
    """Index of each actuated joint among the reference's 29, shape [23]."""
    keypoint_index: wp.array[wp.int32]
    """Body index of each tracked keypoint, shape [14]."""
    feet_index: wp.array[wp.int32]
    """Body index of each foot, shape [2]."""
    # Actions:
    default_pos: wp.array[float]
    """Default joint positions [rad], shape [23]."""
    action_scale: wp.array[float]
    """Action scale [rad per action unit], shape [23]."""
    action_clip: float
    """Bound on each action entry before scaling."""
    # Observations:
    noise_scale: wp.array[float]
    """Uniform noise half-width per proprio group (joint pos, joint vel, root ang vel, gravity, action), shape [5];
    zero for no noise."""
    noise_seed: int
    """Seed of the observation noise."""
    # Rewards:
    reward_weight: wp.array[float]
    """Term weights in :data:`unitracker.layout.REWARD_TERM_NAMES` order, shape [11]."""
    reward_sigma: wp.array[float]
    """Widths of the tracking terms, in their order, shape [7]."""
    curriculum: wp.array[float]
    """Scale on the curriculum terms, shape [1]; changed at run time without recapturing the step."""
    contact_threshold: float
    """[N] of vertical foot force that counts as contact."""
    # Terminations:
    gravity_xy_limit: float
    """Fall when ``|g_x|`` or ``|g_y|`` of the root-frame projected gravity exceeds this."""
    keypoint_distance_limit: float
    """[m]: a tracking failure when the mean keypoint distance exceeds this."""
    max_episode_steps: int
    """Time limit [control steps]."""
    early_termination: bool
    """Apply the fall and tracking conditions (off: only time-outs and guards end episodes)."""
    # Resets:
    height_offset: float
    """[m] added to the reference root height at reference state initialisation."""
    # Per world:
    body_com: wp.array2d[wp.vec3]
    """Centre of mass of each body in its link frame [m], shape [E, 30]."""
    joint_target_ke: wp.array2d[float]
    """PD stiffness per DoF [N·m/rad], shape [E, 29] (root DoFs first)."""
    joint_target_kd: wp.array2d[float]
    """PD damping per DoF [N·m·s/rad], shape [E, 29]."""
    joint_effort_limit: wp.array2d[float]
    """Torque limit per DoF [N·m], shape [E, 29]."""

    @classmethod
    def from_config(cls, config, model) -> TrackingModel:
        """The tracking model of an env of ``config`` over the Newton model ``model`` of its worlds.

        Args:
            config: The env's :class:`unitracker.env.config.EnvConfig`.
            model: The Newton model; its per-world ``body_com``, ``joint_target_ke``, ``joint_target_kd`` and
                ``joint_effort_limit`` are viewed, not copied.
        """
        device, env_count = model.body_com.device, config.env_count

        def ints(values):
            return wp.array(np.asarray(values, dtype=np.int32), dtype=wp.int32, device=device)

        def floats(values):
            return wp.array(np.asarray(values, dtype=np.float32), dtype=wp.float32, device=device)

        reward, termination = config.reward, config.termination
        return cls(
            actuated_index=ints(robot.actuated_indices()),
            keypoint_index=ints(robot.index_of(robot.BODY_NAMES, robot.KEYPOINT_BODY_NAMES)),
            feet_index=ints(robot.index_of(robot.BODY_NAMES, robot.FEET_BODY_NAMES)),
            default_pos=floats([robot.DEFAULT_JOINT_POS.get(j, 0.0) for j in robot.ACTUATED_JOINT_NAMES]),
            action_scale=floats([robot.ACTION_SCALE[j] * config.action.scale_multiplier
                                 for j in robot.ACTUATED_JOINT_NAMES]),
            action_clip=config.action.clip,
            noise_scale=floats([config.obs.noise_level * s for s in config.obs.noise_scales]),
            noise_seed=config.randomization.seed,
            reward_weight=floats(reward_weights(reward)),
            reward_sigma=floats(reward_sigmas(reward)),
            curriculum=floats([config.penalty_scale]),
            contact_threshold=reward.contact_force_threshold,
            gravity_xy_limit=termination.gravity_xy_limit,
            keypoint_distance_limit=termination.keypoint_distance_limit,
            max_episode_steps=termination.max_episode_steps,
            early_termination=termination.early_termination,
            height_offset=config.reset_height_offset,
            body_com=model.body_com.reshape((env_count, -1)),
            joint_target_ke=model.joint_target_ke.reshape((env_count, -1)),
            joint_target_kd=model.joint_target_kd.reshape((env_count, -1)),
            joint_effort_limit=model.joint_effort_limit.reshape((env_count, -1)),
        )


@dataclass(frozen=True)
class TrackingData:
    """The per-env buffers of the tracking step, preallocated once on one device."""

    # Actions:
    action: wp.array2d[float]
    """Policy actions of this step, shape [E, 23] (written by torch); a non-finite row is zeroed."""
    action_finite: wp.array[wp.bool]
    """The env's action of this step was finite, shape [E]."""
    clipped_action: wp.array2d[float]
    """The clipped action of this step, before any delay, shape [E, 23]."""
    last_action: wp.array2d[float]
    """The clipped action of the previous step, shape [E, 23]; zeros after a reset."""
    action_line: wp.array3d[float]
    """Delay line of clipped actions, shape [E, max_delay + 1, 23]; zeros after a reset."""
    action_delay: wp.array[wp.int32]
    """Action delay [control steps], shape [E]."""
    # Episodes:
    episode_step: wp.array[wp.int32]
    """Control steps since the env's reset, shape [E]."""
    step_count: wp.array[wp.int32]
    """Control steps since the env was built, shape [1] (keys the per-step RNG)."""
    # Simulator (views of the Newton state and control):
    joint_q: wp.array2d[float]
    """Joint coordinates, shape [E, 30] (:data:`unitracker.layout.ROOT_COORD_COUNT` root, then hinges)."""
    joint_qd: wp.array2d[float]
    """Joint velocities, shape [E, 29] (:data:`unitracker.layout.ROOT_DOF_COUNT` root, then hinges)."""
    joint_target_q: wp.array2d[float]
    """PD targets in the coordinate layout, shape [E, 30] (root entries unused)."""
    joint_f: wp.array2d[float]
    """Feed-forward joint forces, shape [E, 29]."""
    feet_force: wp.array2d[wp.vec3]
    """Contact force per foot [N], world frame, shape [E, 2], from the last substep."""
    overflow: wp.array[wp.int32]
    """Solver overflow bits of the last control step, shape [E]."""
    # Observations:
    history: wp.array3d[float]
    """Ring of proprio steps, shape [E, H, 75]."""
    history_head: wp.array[wp.int32]
    """Slot of the newest proprio step, shape [E]."""
    teacher: wp.array2d[float]
    """Teacher observation, shape [E, 1263]."""
    critic: wp.array2d[float]
    """Critic observation, shape [E, 1278]."""
    student: wp.array2d[float]
    """Student observation, shape [E, H · 75 + K · 103]."""
    privileged: wp.array2d[float]
    """The env's randomised parameters, shape [E, 8]."""
    # Dones and rewards:
    keypoint_distance: wp.array[float]
    """Mean keypoint distance to reference frame 0 [m], world frame, shape [E]."""
    done_reason: wp.array[wp.int32]
    """:class:`unitracker.kernels.terminations.DoneReason` bits of this step, shape [E]."""
    terminated: wp.array[wp.bool]
    """Ended by a failure (and valid), shape [E]."""
    truncated: wp.array[wp.bool]
    """Ended otherwise (time-out or invalid), shape [E]."""
    valid: wp.array[wp.bool]
    """The transition may be learned from, shape [E]."""
    reset_mask: wp.array[wp.bool]
    """The env must be reset now, shape [E]."""
    reward_terms: wp.array2d[float]
    """Weighted reward terms, shape [E, 11]."""
    reward: wp.array[float]
    """Their sum, shape [E]."""
    # Resets:
    reset_joint_q: wp.array2d[float]
    """Joint coordinates of reference state initialisation, shape [E, 30]."""
    reset_joint_qd: wp.array2d[float]
    """Joint velocities of reference state initialisation, shape [E, 29]."""
    # Randomisation:
    pending_randomization: wp.array[wp.bool]
    """Reset since the last model-field draw, shape [E]."""
    draw_count: wp.array[wp.int32]
    """Model-field draws so far (their RNG counter), shape [E]."""
    mass_scale: wp.array2d[float]
    """Drawn link-mass scale, shape [E, 30]."""
    gain_scale: wp.array3d[float]
    """Drawn kp and kd scale per joint, shape [E, 23, 2]."""

    @classmethod
    def allocate(cls, layout: ObsLayout, env_count: int, device, *, max_delay: int, joint_q=None, joint_qd=None,
                 joint_target_q=None, joint_f=None, feet_force=None, overflow=None) -> TrackingData:
        """Buffers for ``env_count`` envs: zeros, except ones for ``action_finite``, ``valid``,
        ``pending_randomization`` and the randomisation scales.

        Args:
            layout: Observation windows.
            env_count: ``E``.
            device: Warp device.
            max_delay: Longest action delay [control steps].
            joint_q, joint_qd, joint_target_q, joint_f, feet_force, overflow: The simulator's arrays to view, shaped
                as the fields; allocated (zeros) when None.
        """
        e, j, d = env_count, JOINT_COUNT, device
        body_count = layout.body_count

        def zeros(shape, dtype=float):
            return wp.zeros(shape, dtype=dtype, device=d)

        def ones(shape, dtype=float):
            return wp.ones(shape, dtype=dtype, device=d)

        coords, dofs = ROOT_COORD_COUNT + j, ROOT_DOF_COUNT + j
        return cls(
            action=zeros((e, j)),
            action_finite=ones(e, wp.bool),
            clipped_action=zeros((e, j)),
            last_action=zeros((e, j)),
            action_line=zeros((e, max_delay + 1, j)),
            action_delay=zeros(e, wp.int32),
            episode_step=zeros(e, wp.int32),
            step_count=zeros(1, wp.int32),
            joint_q=zeros((e, coords)) if joint_q is None else joint_q,
            joint_qd=zeros((e, dofs)) if joint_qd is None else joint_qd,
            joint_target_q=zeros((e, coords)) if joint_target_q is None else joint_target_q,
            joint_f=zeros((e, dofs)) if joint_f is None else joint_f,
            feet_force=zeros((e, FEET_COUNT), wp.vec3) if feet_force is None else feet_force,
            overflow=zeros(e, wp.int32) if overflow is None else overflow,
            history=zeros((e, layout.history_length, layout.proprio_size)),
            history_head=zeros(e, wp.int32),
            teacher=zeros((e, layout.teacher_size)),
            critic=zeros((e, layout.critic_size)),
            student=zeros((e, layout.student_size)),
            privileged=zeros((e, PRIVILEGED_SIZE)),
            keypoint_distance=zeros(e),
            done_reason=zeros(e, wp.int32),
            terminated=zeros(e, wp.bool),
            truncated=zeros(e, wp.bool),
            valid=ones(e, wp.bool),
            reset_mask=zeros(e, wp.bool),
            reward_terms=zeros((e, REWARD_TERM_COUNT)),
            reward=zeros(e),
            reset_joint_q=zeros((e, coords)),
            reset_joint_qd=zeros((e, dofs)),
            pending_randomization=ones(e, wp.bool),
            draw_count=zeros(e, wp.int32),
            mass_scale=ones((e, body_count)),
            gain_scale=ones((e, j, 2)),
        )

    @property
    def env_count(self) -> int:
        return self.action.shape[0]
