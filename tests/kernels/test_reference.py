"""The reference window kernel and the math helpers against NumPy oracles (lerp, shortest-arc slerp)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from unitracker.kernels.math import gravity_projected, quat_angle_between, quat_heading, quat_log, quat_yaw
from unitracker.kernels.reference import (
    ReferenceBuffers,
    ReferenceConfig,
    advance_reference_time,
    measure_reference_throughput,
    update_reference,
)
from unitracker.motion.clip import MotionClip, quat_conjugate, quat_multiply
from unitracker.motion.library import MotionLibrary

TOLERANCE = 1e-5
UNIT_NORM_TOLERANCE = 1e-6
ANGLE_TOLERANCE = 1e-3  # float32 acos near 1 resolves angles to about sqrt(2 * 6e-8) rad
CLIP_SHAPES = ((5, 50.0), (1, 50.0), (7, 25.0))  # (frames, fps): one clip of a single frame, one at another rate
STEP_DT = 0.02
FUTURE_COUNT = 5


def _random_clip(name: str, frame_count: int, fps: float, rng: np.random.Generator, code: float) -> MotionClip:
    """Random frames whose joint 0 and body x positions encode ``code + frame`` (which clip, which frame)."""
    quat = rng.normal(size=(frame_count, 30, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)  # random signs: slerp must pick the short arc itself
    joint_pos = rng.normal(size=(frame_count, 29))
    body_pos = rng.normal(size=(frame_count, 30, 3))
    joint_pos[:, 0] = code + np.arange(frame_count)
    body_pos[:, :, 0] = (code + np.arange(frame_count))[:, None]
    return MotionClip(name=name, fps=fps, joint_pos=joint_pos, joint_vel=rng.normal(size=(frame_count, 29)),
                      body_pos_w=body_pos, body_quat_w=quat, body_lin_vel_w=rng.normal(size=(frame_count, 30, 3)),
                      body_ang_vel_w=rng.normal(size=(frame_count, 30, 3)))


@pytest.fixture(scope="module")
def clips() -> list[MotionClip]:
    rng = np.random.default_rng(7)
    return [_random_clip(f"clip{c}", n, fps, rng, 10.0 * c) for c, (n, fps) in enumerate(CLIP_SHAPES)]


@pytest.fixture(scope="module")
def library(clips, device) -> MotionLibrary:
    return MotionLibrary.from_clips(clips, device=device)


def _slerp(q0: np.ndarray, q1: np.ndarray, blend: np.ndarray) -> np.ndarray:
    """Shortest-arc slerp of (x, y, z, w) quaternions in float64."""
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0.0, -q1, q1)
    d = np.clip(np.abs(d), -1.0, 1.0)
    theta = np.arccos(d)
    small = theta < 1e-6
    sin_theta = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1.0 - blend, np.sin((1.0 - blend) * theta) / sin_theta)
    w1 = np.where(small, blend, np.sin(blend * theta) / sin_theta)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _oracle(library: MotionLibrary, clip_id: np.ndarray, time: np.ndarray, future_count: int) -> dict:
    """The window by NumPy from the library's own float32 frames (linear interpolation, clamped)."""
    frames = {name: getattr(library, name).numpy().astype(np.float64) for name in
              ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")}
    start, count = library.clip_start.numpy()[clip_id], library.clip_frame_count.numpy()[clip_id]
    fps = library.clip_fps.numpy().astype(np.float64)[clip_id]
    t = time[:, None] + np.arange(future_count + 1)[None, :] * STEP_DT
    phase = np.clip(t * fps[:, None], 0.0, (count - 1)[:, None])
    local0 = np.minimum(np.floor(phase).astype(int), (count - 1)[:, None])
    local1 = np.minimum(local0 + 1, (count - 1)[:, None])
    blend = phase - local0
    g0, g1 = start[:, None] + local0, start[:, None] + local1
    out = {}
    for name, value in frames.items():
        a = blend.reshape(blend.shape + (1,) * (value.ndim - 1))
        if name == "body_quat_w":
            out[name] = _slerp(value[g0], value[g1], a)
        else:
            out[name] = (1.0 - a) * value[g0] + a * value[g1]
    duration = (count - 1) / fps
    out["time_left"] = duration - time
    out["done"] = time * fps >= count - 1 - 1e-6
    return out


def _run_window(library, device, clip_id, time, future_count=FUTURE_COUNT) -> ReferenceBuffers:
    buffers = ReferenceBuffers(len(clip_id), config=ReferenceConfig(future_count, STEP_DT), device=device)
    buffers.ref_clip_id.assign(np.asarray(clip_id, dtype=np.int32))
    buffers.ref_time.assign(np.asarray(time, dtype=np.float64))
    update_reference(library, buffers)
    return buffers


_OUTPUTS = {"body_pos_w": "ref_body_pos_w", "body_quat_w": "ref_body_quat_w", "body_lin_vel_w": "ref_body_lin_vel_w",
            "body_ang_vel_w": "ref_body_ang_vel_w", "joint_pos": "ref_joint_pos", "joint_vel": "ref_joint_vel"}


def _assert_matches_oracle(library, buffers, clip_id, time) -> None:
    expected = _oracle(library, clip_id, time, buffers.config.future_count)
    for name, ref_name in _OUTPUTS.items():
        got = getattr(buffers, ref_name).numpy()
        want = expected[name]
        if name == "body_quat_w":  # q and -q are one rotation; the kernel keeps the first frame's sign
            want = want * np.sign(np.sum(want * got, axis=-1, keepdims=True))
        np.testing.assert_allclose(got, want, atol=TOLERANCE, rtol=0, err_msg=name)
    np.testing.assert_allclose(buffers.ref_time_left.numpy(), expected["time_left"], atol=TOLERANCE, rtol=0)
    np.testing.assert_array_equal(buffers.ref_done.numpy(), expected["done"])


def test_window_matches_numpy_oracle(library, device):
    """Random times on 3 clips (5, 1 and 7 frames, 50/50/25 Hz), plus the last frame of clip 0: equal the oracle."""
    rng = np.random.default_rng(1)
    env_count = 48
    clip_id = rng.integers(0, 3, env_count)
    durations = library.clip_duration.numpy().astype(np.float64)
    time = rng.uniform(-0.05, 1.3, env_count) * np.maximum(durations[clip_id], STEP_DT)
    clip_id[:3], time[:3] = 0, [durations[0], durations[0] - 0.5 * STEP_DT, 0.0]
    buffers = _run_window(library, device, clip_id, time)
    assert buffers.ref_body_pos_w.shape == (env_count, FUTURE_COUNT + 1, 30)
    assert buffers.ref_joint_pos.shape == (env_count, FUTURE_COUNT + 1, 29)
    _assert_matches_oracle(library, buffers, clip_id, time)


def test_masked_window_writes_only_masked_envs(library, device):
    """With a mask, masked envs get the unmasked window bit for bit and the other envs keep what they held."""
    rng = np.random.default_rng(3)
    env_count = 12
    clip_id = rng.integers(0, 3, env_count)
    time = rng.uniform(0.0, 0.2, env_count)
    full = _run_window(library, device, clip_id, time)
    masked = _run_window(library, device, np.zeros(env_count), np.zeros(env_count))
    held = {name: getattr(masked, name).numpy().copy() for name in (*_OUTPUTS.values(), "ref_time_left", "ref_done")}
    selected = rng.random(env_count) < 0.5
    masked.ref_clip_id.assign(clip_id.astype(np.int32))
    masked.ref_time.assign(time)
    update_reference(library, masked, env_mask=wp.array(selected, dtype=wp.bool, device=device))
    for name in held:
        got = getattr(masked, name).numpy()
        np.testing.assert_array_equal(got[selected], getattr(full, name).numpy()[selected], err_msg=name)
        np.testing.assert_array_equal(got[~selected], held[name][~selected], err_msg=name)


def test_each_env_reads_only_its_own_clip(library, device):
    """For every (clip, t) across and beyond each clip, the encoded values stay inside that clip's frame range."""
    counts = library.clip_frame_count.numpy()
    durations = library.clip_duration.numpy().astype(np.float64)
    clip_id = np.repeat(np.arange(3), 40)
    time = np.concatenate([np.linspace(-0.1, durations[c] + 0.3, 40) for c in range(3)])
    buffers = _run_window(library, device, clip_id, time)
    code = 10.0 * clip_id[:, None]
    last = (counts[clip_id] - 1)[:, None]
    # Body positions are stored relative to each clip's anchor (its first root position): add it back.
    body_x = buffers.ref_body_pos_w.numpy()[..., 0, 0] + library.clip_anchor[clip_id, 0][:, None]
    for values in (buffers.ref_joint_pos.numpy()[..., 0], body_x):
        assert np.all(values >= code - TOLERANCE) and np.all(values <= code + last + TOLERANCE)
    single = clip_id == 1  # one frame: every window frame is that frame
    only_frame = library.joint_pos.numpy()[library.clip_start.numpy()[1]]
    np.testing.assert_array_equal(buffers.ref_joint_pos.numpy()[single],
                                  np.broadcast_to(only_frame, (single.sum(), FUTURE_COUNT + 1, 29)))
    _assert_matches_oracle(library, buffers, clip_id, time)


def test_frame_times_read_frames_bitwise(library, device):
    """Times k / fps of every frame: the window's frame 0 equals the stored frame exactly (blend 0)."""
    counts, fps = library.clip_frame_count.numpy(), library.clip_fps.numpy().astype(np.float64)
    clip_id = np.concatenate([np.full(n, c) for c, n in enumerate(counts)])
    local = np.concatenate([np.arange(n) for n in counts])
    buffers = _run_window(library, device, clip_id, local / fps[clip_id])
    global_frame = library.clip_start.numpy()[clip_id] + local
    for name, ref_name in _OUTPUTS.items():
        np.testing.assert_array_equal(getattr(buffers, ref_name).numpy()[:, 0],
                                      getattr(library, name).numpy()[global_frame], err_msg=name)
    np.testing.assert_array_equal(buffers.ref_done.numpy(), local == counts[clip_id] - 1)


def test_advanced_times_stay_on_frames(device):
    """From frame-aligned starts, 600 replayed advances at dt = 1 / fps read frame ``start + step`` bitwise."""
    clip = _random_clip("long", 700, 50.0, np.random.default_rng(4), 0.0)
    library = MotionLibrary.from_clips([clip], device=device)
    start = np.array([0, 1, 33])
    buffers = _run_window(library, device, np.zeros(3), start / 50.0, future_count=1)
    with wp.ScopedCapture(device=device) as capture:
        advance_reference_time(buffers)
        update_reference(library, buffers)
    joint_pos, body_quat = library.joint_pos.numpy(), library.body_quat_w.numpy()
    for step in range(1, 601):
        wp.capture_launch(capture.graph)
        np.testing.assert_array_equal(buffers.ref_joint_pos.numpy()[:, 0], joint_pos[start + step], err_msg=str(step))
        np.testing.assert_array_equal(buffers.ref_body_quat_w.numpy()[:, 1], body_quat[start + step + 1])


def test_overshoot_clamps_to_last_frame(library, device):
    """Times past each clip's end read its last frame bitwise, with ref_done set and negative time left."""
    durations = library.clip_duration.numpy().astype(np.float64)
    clip_id = np.arange(3)
    buffers = _run_window(library, device, clip_id, durations + 0.37)
    last = library.clip_start.numpy() + library.clip_frame_count.numpy() - 1
    for name, ref_name in _OUTPUTS.items():
        got = getattr(buffers, ref_name).numpy()
        want = getattr(library, name).numpy()[last]
        np.testing.assert_array_equal(got, np.broadcast_to(want[:, None], got.shape), err_msg=name)
    assert buffers.ref_done.numpy().all()
    np.testing.assert_allclose(buffers.ref_time_left.numpy(), -0.37, atol=TOLERANCE)


def test_slerp_outputs_are_unit_norm(library, device):
    """Off-frame times with random-sign neighbouring quaternions: every window quaternion has unit norm."""
    rng = np.random.default_rng(2)
    clip_id = np.array([0, 2] * 32)
    time = rng.uniform(0.0, 1.0, clip_id.size) * library.clip_duration.numpy()[clip_id]
    norm = np.linalg.norm(_run_window(library, device, clip_id, time).ref_body_quat_w.numpy(), axis=-1)
    np.testing.assert_allclose(norm, 1.0, atol=UNIT_NORM_TOLERANCE, rtol=0)


def test_captured_step_advances_time_and_window(library, device):
    """Record advance + window as a graph, replay it 3 times: times move by 3 dt and the window follows."""
    clip_id, time = np.array([0, 1, 2, 2]), np.array([0.013, 0.0, 0.05, 0.2])
    buffers = _run_window(library, device, clip_id, time, future_count=2)
    with wp.ScopedCapture(device=device) as capture:
        advance_reference_time(buffers)
        update_reference(library, buffers)
    for _ in range(3):
        wp.capture_launch(capture.graph)
    expected_time = time + STEP_DT + STEP_DT + STEP_DT
    np.testing.assert_array_equal(buffers.ref_time.numpy(), expected_time)
    _assert_matches_oracle(library, buffers, clip_id, expected_time)


@wp.kernel
def _math_helpers(
    # In:
    a_in: wp.array[wp.quat],
    b_in: wp.array[wp.quat],
    # Out:
    log_out: wp.array[wp.vec3],
    angle_out: wp.array[float],
    yaw_out: wp.array[float],
    heading_out: wp.array[wp.quat],
    gravity_out: wp.array[wp.vec3],
):
    i = wp.tid()
    a = a_in[i]
    log_out[i] = quat_log(a)
    angle_out[i] = quat_angle_between(a, b_in[i])
    yaw_out[i] = quat_yaw(a)
    heading_out[i] = quat_heading(a)
    gravity_out[i] = gravity_projected(a)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    qv = np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)
    return quat_multiply(quat_multiply(q, qv), quat_conjugate(q))[..., :3]


def test_math_helpers_match_numpy(device):
    """quat_log, quat_angle_between, quat_yaw, quat_heading and gravity_projected on random quaternions."""
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2, 64, 4))
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    a[0] = [0.0, 0.0, 1e-8, -1.0]  # near identity, negative hemisphere
    outs = [wp.zeros(64, dtype=t, device=device) for t in (wp.vec3, float, float, wp.quat, wp.vec3)]
    wp.launch(_math_helpers, dim=64, inputs=[wp.array(a, dtype=wp.quat, device=device),
                                             wp.array(b, dtype=wp.quat, device=device)], outputs=outs, device=device)
    log, angle, yaw, heading, gravity = (o.numpy() for o in outs)

    canonical = np.where(a[:, 3:] < 0.0, -a, a)
    half = np.arctan2(np.linalg.norm(canonical[:, :3], axis=-1), canonical[:, 3])
    axis = canonical[:, :3] / np.maximum(np.linalg.norm(canonical[:, :3], axis=-1, keepdims=True), 1e-30)
    np.testing.assert_allclose(log, axis * 2.0 * half[:, None], atol=TOLERANCE)
    relative = quat_multiply(a, quat_conjugate(b))
    np.testing.assert_allclose(angle, 2.0 * np.arccos(np.clip(np.abs(relative[:, 3]), 0.0, 1.0)), atol=ANGLE_TOLERANCE)
    x_w = _rotate(a, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(yaw, np.arctan2(x_w[:, 1], x_w[:, 0]), atol=TOLERANCE)
    want_heading = np.stack([np.zeros(64), np.zeros(64), np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)
    np.testing.assert_allclose(heading, want_heading, atol=TOLERANCE)
    np.testing.assert_allclose(gravity, _rotate(quat_conjugate(a), np.array([0.0, 0.0, -1.0])), atol=TOLERANCE)


def test_measure_reference_throughput_reports_counts(library, device):
    """A tiny CPU measurement returns positive rates consistent with its own counts."""
    result = measure_reference_throughput(library, 8, 3, device, 4)
    assert result["env_count"] == 8 and result["future_count"] == 3 and result["steps"] == 4
    assert result["samples_per_s"] == pytest.approx(4 * result["env_steps_per_s"])
    assert result["seconds"] > 0.0 and result["buffer_bytes"] > 8 * 4 * 30 * 12
