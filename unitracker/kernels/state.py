"""Robot state in the quantities the references use: link-origin velocities and non-finite guards.

Newton's ``body_qd`` holds the velocity of each link's centre of mass (world frame); motion clips hold the
velocity of the link origin. ``v_origin = v_com + ω × (p_origin − p_com) = v_com − ω × (R · com_b)``.
"""

from __future__ import annotations

import warp as wp

__all__ = ["RobotState", "update_robot_state"]


class RobotState:
    """Per-env body state in world frame, preallocated.

    Attributes:
        body_pos_w: Link-origin positions [m], shape [E, 30] of vec3.
        body_quat_w: Link orientations (x, y, z, w), shape [E, 30] of quat.
        body_lin_vel_w: Link-origin linear velocities [m/s], shape [E, 30] of vec3.
        body_ang_vel_w: Angular velocities [rad/s], shape [E, 30] of vec3.
        finite: The env's joint and body state is finite, shape [E], bool.
    """

    def __init__(self, env_count: int, body_count: int, device):
        shape = (env_count, body_count)
        self.body_pos_w = wp.zeros(shape, dtype=wp.vec3, device=device)
        self.body_quat_w = wp.zeros(shape, dtype=wp.quat, device=device)
        self.body_lin_vel_w = wp.zeros(shape, dtype=wp.vec3, device=device)
        self.body_ang_vel_w = wp.zeros(shape, dtype=wp.vec3, device=device)
        self.finite = wp.ones(env_count, dtype=wp.bool, device=device)


@wp.kernel
def _robot_state(
    # Model:
    body_com: wp.array2d[wp.vec3],
    # State in:
    body_q_in: wp.array2d[wp.transform],
    body_qd_in: wp.array2d[wp.spatial_vector],
    # In:
    env_mask_in: wp.array[wp.bool],
    # Out:
    body_pos_out: wp.array2d[wp.vec3],
    body_quat_out: wp.array2d[wp.quat],
    body_lin_vel_out: wp.array2d[wp.vec3],
    body_ang_vel_out: wp.array2d[wp.vec3],
):
    env, body = wp.tid()
    if env_mask_in:
        if not env_mask_in[env]:
            return
    pose = body_q_in[env, body]
    twist = body_qd_in[env, body]
    q = wp.transform_get_rotation(pose)
    w = wp.spatial_bottom(twist)
    lever = wp.quat_rotate(q, body_com[env % body_com.shape[0], body])
    body_pos_out[env, body] = wp.transform_get_translation(pose)
    body_quat_out[env, body] = q
    body_lin_vel_out[env, body] = wp.spatial_top(twist) - wp.cross(w, lever)
    body_ang_vel_out[env, body] = w


@wp.kernel
def _finite_check(
    # State in:
    joint_q_in: wp.array2d[float],
    joint_qd_in: wp.array2d[float],
    # In:
    env_mask_in: wp.array[wp.bool],
    # Out:
    finite_out: wp.array[wp.bool],
):
    env = wp.tid()
    if env_mask_in:
        if not env_mask_in[env]:
            return
    ok = bool(True)
    for k in range(joint_q_in.shape[1]):
        if not wp.isfinite(joint_q_in[env, k]):
            ok = False
    for k in range(joint_qd_in.shape[1]):
        if not wp.isfinite(joint_qd_in[env, k]):
            ok = False
    finite_out[env] = ok


def update_robot_state(model, state, out: RobotState, *, env_mask: wp.array | None = None) -> None:
    """Fill ``out`` from the simulator's state: link-origin poses and velocities, and the finite flag.

    With ``env_mask`` ([E], bool) only those envs are written (a reset changes only the envs it resets).

    The finite flag checks the joint state, which the solver integrates; body state is derived from it. A non-finite
    env's body state is still written; consumers check :attr:`RobotState.finite` first.

    Args:
        model: The Newton model (per-world ``body_com``).
        state: The Newton state (``body_q``, ``body_qd``, ``joint_q``, ``joint_qd`` of all worlds).
        out: The robot state of the E worlds.
    """
    env_count, body_count = out.body_pos_w.shape
    wp.launch(
        _robot_state, dim=(env_count, body_count),
        inputs=[model.body_com.reshape((env_count, body_count)), state.body_q.reshape((env_count, body_count)),
                state.body_qd.reshape((env_count, body_count)), env_mask],
        outputs=[out.body_pos_w, out.body_quat_w, out.body_lin_vel_w, out.body_ang_vel_w],
        device=model.device,
    )
    wp.launch(
        _finite_check, dim=env_count,
        inputs=[state.joint_q.reshape((env_count, -1)), state.joint_qd.reshape((env_count, -1)), env_mask],
        outputs=[out.finite], device=model.device,
    )
