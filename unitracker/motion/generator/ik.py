"""Balance-aware whole-body IK of a plan: weighted damped least squares on MuJoCo Jacobians, frame by frame.

The unknowns are the pelvis pose (6 dofs) and the 12 leg joints; arms, waist and wrists are set from the plan's
posture. In each frame Gauss–Newton steps minimise, in decreasing order of weight:

1. planted feet: link position and orientation equal to the plan (a stiff weight, so they are held to well under
   a micrometre: this is what pins the stance feet and makes the pelvis follow);
2. lifted feet: link position equal to the spline target, orientation as firmly as the plan says (flat for
   steps, softly for kicks);
3. the centre of mass ground projection on the plan's CoM target (balance), and its height where the plan sets one
   (the cart-table height profile of a gait);
4. the pelvis orientation and the leg posture, softly (they choose among the remaining solutions).

Joint limits (minus a margin) are an active set: a leg joint that would cross its bound is fixed at the bound and
the step is solved again without it. Each frame starts from the previous frame's solution, so the result is as
smooth as the plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unitracker import robot
from unitracker.motion.generator.geometry import RobotGeometry
from unitracker.motion.generator.plan import Plan
from unitracker.motion.generator.profiles import rot_rpy, rotvec_between

__all__ = ["IKConfig", "IKResult", "solve_plan"]


@dataclass(frozen=True)
class IKConfig:
    """Weights and iteration limits of the plan IK (cost = Σ weight · error²)."""

    foot_position_weight: float = 1e8
    """Weight of foot link position errors [1/m²], planted and lifted feet."""
    planted_orientation_weight: float = 1e6
    """Weight of planted-foot orientation errors [1/rad²]."""
    released_orientation_weight: float = 30.0
    """Weight of a fully released foot's orientation errors [1/rad²] (the plan's ``orientation_release`` = 1;
    in between, the weight is interpolated log-linearly from the planted one)."""
    com_weight: float = 1e5
    """Weight of centre-of-mass ground projection errors [1/m²]."""
    root_orientation_weight: float = 20.0
    """Weight of pelvis orientation errors [1/rad²]."""
    leg_posture_weight: float = 1.0
    """Weight of leg joint errors from the plan's posture [1/rad²]."""
    smoothing_weight: float = 10.0
    """Weight of each unknown's distance from its prediction from the last two frames [1/m² or 1/rad²]: where two
    solutions are almost equally good, the IK stays on the branch it is on instead of jumping."""
    smoothing_momentum: float = 0.8
    """Fraction of the last frame's velocity kept in the prediction that smoothing pulls towards: below 1 the
    smoothing also damps velocity, so the soft directions settle instead of ringing."""
    damping: float = 1e-6
    """Levenberg damping added to every unknown [same units as the weights]."""
    limit_margin: float = 0.02
    """Distance [rad] the IK keeps from each leg joint limit (a hard bound)."""
    limit_zone: float = 0.1
    """Width of the soft zone inside each hard bound where a leg joint is pushed back towards the inside, as a
    fraction of the joint's range. Without it a joint would run into its bound and stop dead, which kinks the
    other joints' velocities."""
    limit_weight: float = 2e3
    """Weight of a leg joint's depth into its soft zone [1/rad²]."""
    iteration_count: int = 12
    """Most Gauss–Newton steps per frame."""
    first_iteration_count: int = 200
    """Most Gauss–Newton steps for the first frame (which starts from the default pose)."""
    max_step: float = 0.05
    """Largest change of any unknown in one Gauss–Newton step [m or rad] (a trust region)."""
    step_tolerance: float = 1e-8
    """A frame is converged when no unknown moves more than this [m or rad] in a step."""


@dataclass(frozen=True, eq=False)
class IKResult:
    """The solved motion: the inputs of :func:`unitracker.motion.fk.clip_from_joints`."""

    root_pos: np.ndarray
    """Pelvis positions [m], shape [T, 3], world frame."""
    root_quat_xyzw: np.ndarray
    """Pelvis orientations, quaternions (x, y, z, w), shape [T, 4], world frame."""
    joint_pos: np.ndarray
    """Joint positions [rad], shape [T, 29], :data:`unitracker.robot.JOINT_NAMES` order."""
    max_step: np.ndarray
    """Largest unknown change [m or rad] in the last Gauss–Newton step of each frame, shape [T] (convergence)."""

    def frames(self, start: int, stop: int) -> IKResult:
        """The solution of frames ``start .. stop - 1``."""
        cut = slice(start, stop)
        return IKResult(root_pos=self.root_pos[cut], root_quat_xyzw=self.root_quat_xyzw[cut],
                        joint_pos=self.joint_pos[cut], max_step=self.max_step[cut])


_ROOT_DOF_COUNT = 6
"""Dofs of the pelvis free joint: the first unknowns of every step, before the leg joints."""


def _consecutive(*sizes: int) -> list[slice]:
    """Consecutive slices of the given lengths, from 0."""
    ends = np.cumsum(sizes)
    return [slice(int(e - n), int(e)) for e, n in zip(ends, sizes)]


def solve_plan(plan: Plan, geometry: RobotGeometry, config: IKConfig = IKConfig()) -> IKResult:
    """Pelvis pose and joint positions of every frame of ``plan`` (of its :attr:`~Plan.kept` frames, if it names
    them)."""
    import mujoco

    model, data = geometry.kinematics.model, geometry.kinematics.data
    legs = geometry.leg_joints
    leg_count, foot_count = len(legs), len(geometry.foot_body_ids)
    other = np.setdiff1d(np.arange(len(robot.JOINT_NAMES)), legs)
    cols = np.concatenate([geometry.root_dof + np.arange(_ROOT_DOF_COUNT), geometry.joint_dof[legs]])
    unknown_count = len(cols)
    if np.array_equal(cols, np.arange(unknown_count)):
        cols = slice(0, unknown_count)  # the MJCF lists the legs first: a view instead of a gather
    leg_qpos = geometry.joint_qpos[legs]
    other_qpos = geometry.joint_qpos[other]
    root_pos_qpos = slice(geometry.root_qpos, geometry.root_qpos + 3)
    root_quat_qpos = slice(geometry.root_qpos + 3, geometry.root_qpos + 7)
    limits = geometry.kinematics.joint_limits[legs]
    lower, upper = limits[:, 0] + config.limit_margin, limits[:, 1] - config.limit_margin
    zone = config.limit_zone * (limits[:, 1] - limits[:, 0])

    release = np.where(plan.planted, 0.0, plan.orientation_release)
    orientation_weight = (config.planted_orientation_weight ** (1.0 - release)
                          * config.released_orientation_weight ** release)  # [T, 2]
    foot_rot = rot_rpy(plan.foot_rpy[..., 0], plan.foot_rpy[..., 1], plan.foot_rpy[..., 2])
    root_rot = rot_rpy(plan.root_rpy[:, 0], plan.root_rpy[:, 1], plan.root_rpy[:, 2])

    # Task rows: per foot position (3) and orientation (3), CoM xy, pelvis orientation, leg posture, leg limit
    # zones, and the smoothing of every unknown.
    com_axes = 2 if plan.com_z is None else 3
    foot_rows, com_rows, root_rows, leg_rows, zone_rows, smooth_rows = _consecutive(
        6 * foot_count, com_axes, 3, leg_count, leg_count, unknown_count)
    com_target = plan.com_xy if plan.com_z is None else np.concatenate([plan.com_xy, plan.com_z[:, None]], axis=-1)
    row_count = smooth_rows.stop
    foot_slices = [(slice(foot_rows.start + 6 * f, foot_rows.start + 6 * f + 3),
                    slice(foot_rows.start + 6 * f + 3, foot_rows.start + 6 * f + 6)) for f in range(foot_count)]
    jac = np.zeros((row_count, unknown_count))
    err = np.zeros(row_count)
    weight = np.zeros(row_count)
    jac[leg_rows, _ROOT_DOF_COUNT:] = np.eye(leg_count)
    jac[zone_rows, _ROOT_DOF_COUNT:] = np.eye(leg_count)
    jac[smooth_rows] = np.eye(unknown_count)
    weight[leg_rows] = config.leg_posture_weight
    weight[com_rows] = config.com_weight
    weight[root_rows] = config.root_orientation_weight
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    step = np.zeros(model.nv)
    damping = config.damping * np.eye(unknown_count)
    velocity = np.zeros(model.nv)
    previous = np.zeros(model.nq)
    predicted = np.zeros(model.nq)
    to_prediction = np.zeros(model.nv)

    frame_count = plan.frame_count
    qpos = model.qpos0.copy()
    centre = plan.foot_pos[0, :, :2].mean(axis=0)
    qpos[root_pos_qpos] = (centre[0], centre[1], robot.DEFAULT_ROOT_HEIGHT)
    yaw = plan.root_rpy[0, 2]
    qpos[root_quat_qpos] = (np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0))
    qpos[leg_qpos] = plan.joint_target[0, legs]

    root_pos = np.empty((frame_count, 3))
    root_quat = np.empty((frame_count, 4))
    joint_pos = np.empty((frame_count, len(robot.JOINT_NAMES)))
    max_step = np.empty(frame_count)
    for t in range(frame_count):
        if t >= 2:
            # Start from a constant-velocity prediction of this frame, the closest guess at hand.
            mujoco.mj_differentiatePos(model, velocity, 1.0, previous, qpos)
            previous[:] = qpos
            mujoco.mj_integratePos(model, qpos, velocity, 1.0)
        else:
            previous[:] = qpos
        qpos[other_qpos] = plan.joint_target[t, other]
        predicted[:] = previous
        if t >= 2:
            mujoco.mj_integratePos(model, predicted, velocity, config.smoothing_momentum)
        weight[smooth_rows] = config.smoothing_weight if t >= 2 else 0.0
        for f, (position, orientation) in enumerate(foot_slices):
            weight[position] = config.foot_position_weight
            weight[orientation] = orientation_weight[t, f]
        iterations = config.first_iteration_count if t == 0 else config.iteration_count
        for _ in range(iterations):
            data.qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            for f, (body, (position, orientation)) in enumerate(zip(geometry.foot_body_ids, foot_slices)):
                mujoco.mj_jacBody(model, data, jacp, jacr, body)
                jac[position] = jacp[:, cols]
                jac[orientation] = jacr[:, cols]
                err[position] = plan.foot_pos[t, f] - data.xpos[body]
                err[orientation] = rotvec_between(foot_rot[t, f], data.xmat[body].reshape(3, 3))
            mujoco.mj_jacSubtreeCom(model, data, jacp, geometry.pelvis_body_id)
            jac[com_rows] = jacp[:com_axes, cols]
            err[com_rows] = com_target[t] - data.subtree_com[geometry.pelvis_body_id, :com_axes]
            mujoco.mj_jacBody(model, data, jacp, jacr, geometry.pelvis_body_id)
            jac[root_rows] = jacr[:, cols]
            err[root_rows] = rotvec_between(root_rot[t], data.xmat[geometry.pelvis_body_id].reshape(3, 3))
            leg_q = qpos[leg_qpos]
            err[leg_rows] = plan.joint_target[t, legs] - leg_q
            into_low = np.maximum(lower + zone - leg_q, 0.0)
            into_high = np.maximum(leg_q - (upper - zone), 0.0)
            err[zone_rows] = into_low - into_high
            weight[zone_rows] = np.where((into_low > 0.0) | (into_high > 0.0), config.limit_weight, 0.0)
            mujoco.mj_differentiatePos(model, to_prediction, 1.0, qpos, predicted)
            err[smooth_rows] = to_prediction[cols]

            delta = _limited_step(jac, err, weight, damping, leg_q, lower, upper)
            largest = float(np.abs(delta).max())
            if largest > config.max_step:
                # A trust region: far from the solution (or against a limit) the linearisation overshoots.
                delta *= config.max_step / largest
            step[:] = 0.0
            step[cols] = delta
            mujoco.mj_integratePos(model, qpos, step, 1.0)
            if largest < config.step_tolerance:
                break
        max_step[t] = largest
        root_pos[t] = qpos[root_pos_qpos]
        w, x, y, z = qpos[root_quat_qpos]  # MuJoCo's order
        root_quat[t] = (x, y, z, w)
        joint_pos[t] = qpos[geometry.joint_qpos]
    result = IKResult(root_pos=root_pos, root_quat_xyzw=root_quat, joint_pos=joint_pos, max_step=max_step)
    return result if plan.kept is None else result.frames(*plan.kept)


def _limited_step(jac: np.ndarray, err: np.ndarray, weight: np.ndarray, damping: np.ndarray, leg_q: np.ndarray,
                  lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Weighted damped least-squares step over [6 root dofs, leg joints], leg joints kept inside [lower, upper].

    ``damping`` is the diagonal matrix added to the normal equations. A leg joint whose step would leave its
    bounds is fixed exactly on the bound and the others are solved again.
    """
    jw = jac.T * weight
    hessian = jw @ jac + damping
    gradient = jw @ err
    delta = np.linalg.solve(hessian, gradient)
    new_q = leg_q + delta[_ROOT_DOF_COUNT:]
    outside = (new_q < lower) | (new_q > upper)
    if not outside.any():
        return delta
    free = np.ones(jac.shape[1], dtype=bool)
    for _ in range(len(leg_q)):
        index = np.flatnonzero(outside) + _ROOT_DOF_COUNT
        delta[index] = np.clip(new_q[outside], lower[outside], upper[outside]) - leg_q[outside]
        free[index] = False
        rhs = gradient[free] - hessian[np.ix_(free, ~free)] @ delta[~free]
        delta[free] = np.linalg.solve(hessian[np.ix_(free, free)], rhs)
        new_q = leg_q + delta[_ROOT_DOF_COUNT:]
        outside = free[_ROOT_DOF_COUNT:] & ((new_q < lower) | (new_q > upper))
        if not outside.any():
            break
    return delta
