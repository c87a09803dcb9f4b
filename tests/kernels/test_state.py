"""update_robot_state against a NumPy oracle: link-origin velocity from the COM twist, and the finite flag."""

from __future__ import annotations

import types

import numpy as np
import warp as wp

from oracle import BODY_COUNT, quat_rotate, random_quat
from unitracker.kernels.state import RobotState, update_robot_state

TOLERANCE = 1e-5
FINITE_DIFFERENCE_TOLERANCE = 1e-4  # float32 outputs plus the second-order term |ω|²·|r|·dt of the difference
ENV_COUNT = 5
COORD_COUNT = 30
DOF_COUNT = 29


def _simulator_state(rng: np.random.Generator, device) -> tuple[types.SimpleNamespace, types.SimpleNamespace, dict]:
    """A stand-in model (body_com) and state (body_q, body_qd, joint_q, joint_qd) as flat Newton-like arrays."""
    n = ENV_COUNT * BODY_COUNT
    data = {
        "pos": rng.normal(size=(n, 3)),
        "quat": random_quat(rng, (n,)),
        "v_com": rng.normal(size=(n, 3)),
        "omega": rng.normal(scale=3.0, size=(n, 3)),
        "com_b": rng.normal(scale=0.1, size=(n, 3)),
    }
    body_q = np.concatenate([data["pos"], data["quat"]], axis=-1).astype(np.float32)
    body_qd = np.concatenate([data["v_com"], data["omega"]], axis=-1).astype(np.float32)
    model = types.SimpleNamespace(device=wp.get_device(device),
                                  body_com=wp.array(data["com_b"].astype(np.float32), dtype=wp.vec3, device=device))
    state = types.SimpleNamespace(
        body_q=wp.array(body_q, dtype=wp.transform, device=device),
        body_qd=wp.array(body_qd, dtype=wp.spatial_vector, device=device),
        joint_q=wp.array(rng.normal(size=ENV_COUNT * COORD_COUNT).astype(np.float32), device=device),
        joint_qd=wp.array(rng.normal(size=ENV_COUNT * DOF_COUNT).astype(np.float32), device=device),
    )
    return model, state, {k: v.astype(np.float32).astype(np.float64) for k, v in data.items()}


def _run(model, state, device) -> RobotState:
    out = RobotState(ENV_COUNT, BODY_COUNT, device)
    update_robot_state(model, state, out)
    return out


def test_origin_velocity_from_com_velocity(device):
    """Write origin velocity v_com − ω × (R·com_b); pass positions, orientations and ω through unchanged."""
    model, state, data = _simulator_state(np.random.default_rng(0), device)
    out = _run(model, state, device)
    shape = (ENV_COUNT, BODY_COUNT)
    lever_w = quat_rotate(data["quat"], data["com_b"])
    v_origin = data["v_com"] - np.cross(data["omega"], lever_w)
    np.testing.assert_allclose(out.body_lin_vel_w.numpy(), v_origin.reshape(shape + (3,)), atol=TOLERANCE)
    np.testing.assert_allclose(out.body_ang_vel_w.numpy(), data["omega"].reshape(shape + (3,)), atol=TOLERANCE)
    np.testing.assert_allclose(out.body_pos_w.numpy(), data["pos"].reshape(shape + (3,)), atol=TOLERANCE)
    np.testing.assert_allclose(out.body_quat_w.numpy(), data["quat"].reshape(shape + (4,)), atol=TOLERANCE)


def test_origin_velocity_is_rigid_body_kinematics(device):
    """Check by finite differences: the origin moves at the reported velocity when the body turns about its COM."""
    rng = np.random.default_rng(1)
    model, state, data = _simulator_state(rng, device)
    out = _run(model, state, device)
    dt = 1e-6
    angle = np.linalg.norm(data["omega"], axis=-1, keepdims=True)
    axis = data["omega"] / angle
    # Over dt the COM moves by v_com·dt and the origin turns about the COM by the rotation ω·dt.
    c, s = np.cos(angle * dt), np.sin(angle * dt)
    r = -quat_rotate(data["quat"], data["com_b"])  # origin relative to the COM
    r_turned = r * c + np.cross(axis, r) * s + axis * np.sum(axis * r, -1, keepdims=True) * (1.0 - c)
    v_fd = (data["v_com"] * dt + r_turned - r) / dt
    np.testing.assert_allclose(out.body_lin_vel_w.numpy().reshape(-1, 3), v_fd, atol=FINITE_DIFFERENCE_TOLERANCE)


def test_finite_flag_marks_nonfinite_joint_state(device):
    """Flag envs with a NaN coordinate or an infinite velocity, only those, and still write their body state."""
    model, state, data = _simulator_state(np.random.default_rng(2), device)
    joint_q, joint_qd = state.joint_q.numpy(), state.joint_qd.numpy()
    joint_q[2 * COORD_COUNT + 11] = np.nan
    joint_qd[4 * DOF_COUNT + 3] = np.inf
    state.joint_q.assign(joint_q)
    state.joint_qd.assign(joint_qd)
    out = _run(model, state, device)
    np.testing.assert_array_equal(out.finite.numpy(), [True, True, False, True, False])
    np.testing.assert_allclose(out.body_pos_w.numpy()[2], data["pos"].reshape(ENV_COUNT, BODY_COUNT, 3)[2],
                               atol=TOLERANCE)


def test_finite_flag_recovers(device):
    """Set the flag again once the joint state is finite (no stale False)."""
    model, state, _ = _simulator_state(np.random.default_rng(3), device)
    out = RobotState(ENV_COUNT, BODY_COUNT, device)
    out.finite.zero_()
    update_robot_state(model, state, out)
    assert out.finite.numpy().all()


def test_masked_update_writes_only_masked_envs(device):
    """With a mask, masked envs get the unmasked result bit for bit; the other envs keep what they held."""
    model, state, _ = _simulator_state(np.random.default_rng(4), device)
    full = _run(model, state, device)
    selected = np.array([True, False, False, True, False])
    out = RobotState(ENV_COUNT, BODY_COUNT, device)
    out.body_quat_w.zero_()
    out.finite.fill_(False)
    update_robot_state(model, state, out, env_mask=wp.array(selected, dtype=wp.bool, device=device))
    for name in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "finite"):
        got, want = getattr(out, name).numpy(), getattr(full, name).numpy()
        np.testing.assert_array_equal(got[selected], want[selected], err_msg=name)
        np.testing.assert_array_equal(got[~selected], np.zeros_like(got[~selected]), err_msg=name)
