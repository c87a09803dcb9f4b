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

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np

from unitracker import robot
from unitracker.motion.generator.geometry import RobotGeometry
from unitracker.motion.generator.plan import Plan
from unitracker.motion.generator.profiles import rot_rpy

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
    step_tolerance: float = 1e-6
    """A frame is converged when no unknown moves more than this [m or rad] in a step (that step is still taken).
    Near the solution each step is 20-200 times smaller than the one before, so the frame is then within about
    1e-7 of it: at 1e-8 a frame took about one step more (a fifth of the iterations) for changes of at most 3e-6
    rad in the clips (210 clips of every family, the same attempts passing)."""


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


def _view_or_gather(indices: np.ndarray) -> slice | np.ndarray:
    """``indices`` as a slice when they are consecutive (indexing with it gives a view, not a copy)."""
    if len(indices) and np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices


def solve_plan(plan: Plan, geometry: RobotGeometry, config: IKConfig = IKConfig(), *,
               stop: Callable[[np.ndarray], bool] | None = None) -> IKResult | None:
    """Pelvis pose and joint positions of every frame of ``plan`` (of its :attr:`~Plan.kept` frames, if it names
    them).

    Args:
        stop: Called after each kept frame with the joint positions [rad] of the kept frames so far, shape
            [k + 1, 29]; when it returns true the IK stops and returns ``None`` (an attempt that already fails a
            gate).
    """
    import mujoco

    model, data = geometry.kinematics.model, geometry.kinematics.data
    legs = geometry.leg_joints
    feet, pelvis = geometry.foot_body_ids, geometry.pelvis_body_id
    other = np.setdiff1d(np.arange(len(robot.JOINT_NAMES)), legs)
    # The MJCF lists the legs first: their dofs and coordinates are slices, and the columns below views.
    cols = _view_or_gather(np.concatenate([geometry.root_dof + np.arange(_ROOT_DOF_COUNT), geometry.joint_dof[legs]]))
    unknown_count = _ROOT_DOF_COUNT + len(legs)
    leg_qpos = _view_or_gather(geometry.joint_qpos[legs])
    other_qpos = geometry.joint_qpos[other]
    root_pos_qpos = slice(geometry.root_qpos, geometry.root_qpos + 3)
    root_quat_qpos = slice(geometry.root_qpos + 3, geometry.root_qpos + 7)
    limits = geometry.kinematics.joint_limits[legs]
    lower, upper = limits[:, 0] + config.limit_margin, limits[:, 1] - config.limit_margin
    zone = config.limit_zone * (limits[:, 1] - limits[:, 0])
    zone_low, zone_high = lower + zone, upper - zone

    release = np.where(plan.planted, 0.0, plan.orientation_release)
    orientation_weight = (config.planted_orientation_weight ** (1.0 - release)
                          * config.released_orientation_weight ** release)  # [T, 2]
    foot_quat = _quat_wxyz(rot_rpy(plan.foot_rpy[..., 0], plan.foot_rpy[..., 1], plan.foot_rpy[..., 2]))
    root_quat_target = _quat_wxyz(rot_rpy(plan.root_rpy[:, 0], plan.root_rpy[:, 1], plan.root_rpy[:, 2]))
    leg_target = plan.joint_target[:, legs]
    com_axes = 2 if plan.com_z is None else 3
    com_target = plan.com_xy if plan.com_z is None else np.concatenate([plan.com_xy, plan.com_z[:, None]], axis=-1)

    # Rows of the task Jacobian: per foot position (3) and orientation (3), the CoM, the pelvis orientation. The
    # leg posture, the limit zones and the smoothing each act on one unknown: they go straight onto the diagonal
    # of the normal equations. Every buffer is allocated once, and the views of it that the loop writes too.
    row_count = 6 * len(feet) + com_axes + 3
    jac = np.zeros((row_count, model.nv))
    err = np.zeros(row_count)
    weight = np.zeros(row_count)
    foot_position_rows = [slice(6 * f, 6 * f + 3) for f in range(len(feet))]
    foot_orientation_rows = [slice(6 * f + 3, 6 * f + 6) for f in range(len(feet))]
    com_rows = slice(6 * len(feet), 6 * len(feet) + com_axes)
    root_rows = slice(com_rows.stop, row_count)
    for rows in foot_position_rows:
        weight[rows] = config.foot_position_weight
    weight[com_rows] = config.com_weight
    weight[root_rows] = config.root_orientation_weight
    com_jac = np.zeros((3, model.nv))
    weighted = np.zeros((unknown_count, row_count))
    hessian = np.zeros((unknown_count, unknown_count))
    hessian_diagonal = hessian.reshape(-1)[::unknown_count + 1]
    gradient = np.zeros(unknown_count)
    diagonal = np.full(unknown_count, config.damping)
    diagonal[_ROOT_DOF_COUNT:] += config.leg_posture_weight
    scratch = np.zeros(3)
    step = np.zeros(model.nv)
    velocity = np.zeros(model.nv)
    previous = np.zeros(model.nq)
    predicted = np.zeros(model.nq)
    to_prediction = np.zeros(model.nv)
    foot_xpos = [data.xpos[body] for body in feet]
    foot_xquat = [data.xquat[body] for body in feet]
    pelvis_xquat = data.xquat[pelvis]
    com_now = data.subtree_com[pelvis, :com_axes]
    data_qpos = data.qpos

    frame_count = plan.frame_count
    # The IK is causal: frames after the kept ones cannot change them, so they are not solved.
    kept_start, solved_count = (0, frame_count) if plan.kept is None else plan.kept
    qpos = model.qpos0.copy()
    centre = plan.foot_pos[0, :, :2].mean(axis=0)
    qpos[root_pos_qpos] = (centre[0], centre[1], robot.DEFAULT_ROOT_HEIGHT)
    yaw = plan.root_rpy[0, 2]
    qpos[root_quat_qpos] = (np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0))
    qpos[leg_qpos] = plan.joint_target[0, legs]

    root_pos = np.empty((solved_count, 3))
    root_quat = np.empty((solved_count, 4))
    joint_pos = np.empty((solved_count, len(robot.JOINT_NAMES)))
    max_step = np.empty(solved_count)
    for t in range(solved_count):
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
        smoothing = config.smoothing_weight if t >= 2 else 0.0
        for f, rows in enumerate(foot_orientation_rows):
            weight[rows] = orientation_weight[t, f]
        frame_diagonal = diagonal + smoothing
        foot_target, foot_quat_target = plan.foot_pos[t], foot_quat[t]
        iterations = config.first_iteration_count if t == 0 else config.iteration_count
        for _ in range(iterations):
            data_qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            for f, body in enumerate(feet):
                position, orientation = foot_position_rows[f], foot_orientation_rows[f]
                mujoco.mj_jacBody(model, data, jac[position], jac[orientation], body)
                np.subtract(foot_target[f], foot_xpos[f], out=err[position])
                _orientation_error(err[orientation], foot_quat_target[f], foot_xquat[f], scratch)
            mujoco.mj_jacSubtreeCom(model, data, com_jac, pelvis)
            jac[com_rows] = com_jac[:com_axes]
            np.subtract(com_target[t], com_now, out=err[com_rows])
            mujoco.mj_jacBody(model, data, None, jac[root_rows], pelvis)
            _orientation_error(err[root_rows], root_quat_target[t], pelvis_xquat, scratch)
            leg_q = qpos[leg_qpos]
            into_zone = np.maximum(zone_low - leg_q, 0.0) - np.maximum(leg_q - zone_high, 0.0)
            zoned = np.where(into_zone != 0.0, config.limit_weight, 0.0)
            mujoco.mj_differentiatePos(model, to_prediction, 1.0, qpos, predicted)

            # The normal equations of the weighted least squares over every row.
            task = jac[:, cols]
            np.multiply(task.T, weight, out=weighted)
            np.matmul(weighted, task, out=hessian)
            hessian_diagonal += frame_diagonal
            hessian_diagonal[_ROOT_DOF_COUNT:] += zoned
            np.matmul(weighted, err, out=gradient)
            gradient += smoothing * to_prediction[cols]
            gradient[_ROOT_DOF_COUNT:] += config.leg_posture_weight * (leg_target[t] - leg_q) + zoned * into_zone

            delta = _limited_step(hessian, gradient, leg_q, lower, upper)
            largest = float(np.abs(delta).max())
            if largest > config.max_step:
                # A trust region: far from the solution (or against a limit) the linearisation overshoots.
                delta *= config.max_step / largest
            step[cols] = delta
            mujoco.mj_integratePos(model, qpos, step, 1.0)
            if largest < config.step_tolerance:
                break
        max_step[t] = largest
        root_pos[t] = qpos[root_pos_qpos]
        w, x, y, z = qpos[root_quat_qpos]  # MuJoCo's order
        root_quat[t] = (x, y, z, w)
        joint_pos[t] = qpos[geometry.joint_qpos]
        if stop is not None and t >= kept_start and stop(joint_pos[kept_start:t + 1]):
            return None
    result = IKResult(root_pos=root_pos, root_quat_xyzw=root_quat, joint_pos=joint_pos, max_step=max_step)
    return result if plan.kept is None else result.frames(*plan.kept)


def _quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), MuJoCo's order, of rotation matrices, shape [..., 3, 3] -> [..., 4]."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(rotation.reshape(-1, 3, 3)).as_quat()
    return np.ascontiguousarray(xyzw[:, [3, 0, 1, 2]].reshape(*rotation.shape[:-2], 4))


def _orientation_error(out: np.ndarray, target: np.ndarray, current: np.ndarray, scratch: np.ndarray) -> None:
    """Write into ``out`` the world-frame rotation vector [rad], shape [3], that turns the (w, x, y, z) quaternion
    ``current`` into ``target`` (MuJoCo's difference is in ``current``'s frame: rotate it into the world)."""
    import mujoco

    mujoco.mju_subQuat(scratch, target, current)
    mujoco.mju_rotVecQuat(out, scratch, current)


@cache
def _cholesky_solver():
    """LAPACK's Cholesky solve of a symmetric positive definite system (NumPy's general solver costs several times
    as much on these 18 × 18 systems, mostly in its Python wrapper); imported once, on first use."""
    from scipy.linalg.lapack import dposv

    return dposv


def _solve(hessian: np.ndarray, gradient: np.ndarray) -> np.ndarray:
    """``hessian⁻¹ · gradient`` of a symmetric positive definite system."""
    _, solution, info = _cholesky_solver()(hessian, gradient)
    return solution if info == 0 else np.linalg.solve(hessian, gradient)


def _limited_step(hessian: np.ndarray, gradient: np.ndarray, leg_q: np.ndarray, lower: np.ndarray,
                  upper: np.ndarray) -> np.ndarray:
    """Damped least-squares step over [6 root dofs, leg joints] from its normal equations, leg joints kept inside
    [lower, upper].

    A leg joint whose step would leave its bounds is fixed exactly on the bound and the others are solved again.
    """
    delta = _solve(hessian, gradient)
    new_q = leg_q + delta[_ROOT_DOF_COUNT:]
    below, above = new_q < lower, new_q > upper
    outside = below | above
    if not outside.any():
        return delta
    free = np.ones(len(gradient), dtype=bool)
    free_legs, delta_legs = free[_ROOT_DOF_COUNT:], delta[_ROOT_DOF_COUNT:]  # views
    for _ in range(len(leg_q)):
        free_legs &= ~outside
        delta_legs[outside] = np.where(below, lower, upper)[outside] - leg_q[outside]
        rows = hessian[free]
        delta[free] = _solve(rows[:, free], gradient[free] - rows[:, ~free] @ delta[~free])
        new_q = leg_q + delta_legs
        below, above = new_q < lower, new_q > upper
        outside = free_legs & (below | above)
        if not outside.any():
            break
    return delta
