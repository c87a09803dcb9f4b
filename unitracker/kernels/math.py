"""Device helpers (``@wp.func``) shared by the kernels of every stage.

Conventions:

* quaternions are (x, y, z, w), as ``wp.quat`` stores them, and rotate body-frame vectors into the world frame;
* the *heading frame* (suffix ``_h``) of an orientation is its yaw-only part: z up (world z), x along the
  body x axis projected onto the ground plane;
* motion time is float64 seconds, so that thousands of ``+= dt`` steps stay on the frame grid (float32 drifts
  by a tenth of a frame within a minute of motion time); everything derived from it is float32.
"""

from __future__ import annotations

import warp as wp

__all__ = [
    "FRAME_SNAP",
    "frame_blend",
    "gravity_projected",
    "quat_angle_between",
    "quat_canonical",
    "quat_heading",
    "quat_log",
    "quat_slerp",
    "quat_yaw",
    "rng_state",
]

FRAME_SNAP = 1.0e-6
"""Distance [frames] below which a motion time counts as lying exactly on a frame (blend 0): float64 rounding of
``k / fps`` or of a sum of steps is far below it, so frame times read their frame bitwise."""

_SMALL_ANGLE_SIN = 1.0e-6  # below this |sin(θ/2)| the rotation vector is 2·xyz to float32 precision
_SLERP_NLERP_DOT = 0.9995  # above this cosine, slerp's sin(θ) denominator loses precision; nlerp is exact enough


@wp.func
def frame_blend(time: wp.float64, fps: float, frame_count: int):
    """Clip-local frames around a motion time and the blend between them.

    Args:
        time: Motion time [s] from the clip's first frame; values before 0 or past the last frame clamp to it.
        fps: Frame rate of the clip [Hz].
        frame_count: Frames of the clip (at least 1).

    Returns:
        ``(frame0, frame1, blend)``: the value at ``time`` is ``(1 - blend)·f[frame0] + blend·f[frame1]``, with
        ``0 <= blend < 1``; ``blend == 0`` and ``frame1 == frame0`` at a frame (within :data:`FRAME_SNAP`) and at
        the clamped ends.
    """
    last = frame_count - 1
    phase = time * wp.float64(fps)
    snap = wp.float64(FRAME_SNAP)
    if phase <= snap:
        return 0, 0, 0.0
    if phase >= wp.float64(last) - snap:
        return last, last, 0.0
    base = wp.floor(phase)
    frac = phase - base
    frame0 = int(base)
    if frac < snap:
        return frame0, frame0, 0.0
    if frac > wp.float64(1.0) - snap:
        return frame0 + 1, frame0 + 1, 0.0
    return frame0, frame0 + 1, float(frac)


@wp.func
def quat_slerp(q0: wp.quat, q1: wp.quat, blend: float):
    """Spherical interpolation along the shortest arc, unit norm; returns ``q0`` unchanged at ``blend == 0``.

    ``q1`` is flipped into ``q0``'s hemisphere first, so clips need not be sign-continuous. Nearly equal
    orientations use normalised lerp, which equals slerp there to float32 precision. Kept instead of
    ``wp.quat_slerp`` because the MuJoCo deploy-observation builder (:mod:`unitracker.eval.mujoco_obs`) repeats these
    exact branches, so that no sim-to-sim gap comes from interpolation.
    """
    if blend == 0.0:
        return q0
    d = wp.dot(q0, q1)
    target = q1
    if d < 0.0:
        target = -q1
        d = -d
    if d > _SLERP_NLERP_DOT:
        return wp.normalize(q0 + blend * (target - q0))
    theta = wp.acos(d)
    sin_theta = wp.sin(theta)
    w0 = wp.sin((1.0 - blend) * theta) / sin_theta
    w1 = wp.sin(blend * theta) / sin_theta
    return wp.normalize(w0 * q0 + w1 * target)


@wp.func
def quat_canonical(q: wp.quat):
    """The same rotation with ``w >= 0`` (the hemisphere of the identity)."""
    if q[3] < 0.0:
        return -q
    return q


@wp.func
def quat_log(q: wp.quat):
    """Rotation vector [rad] of a unit quaternion: axis times angle, angle in [0, π] (shortest arc).

    The world-frame orientation error of a body is ``quat_log(q_ref * wp.quat_inverse(q))``.
    """
    c = quat_canonical(q)
    v = wp.vec3(c[0], c[1], c[2])
    s = wp.length(v)
    if s < _SMALL_ANGLE_SIN:
        return 2.0 * v
    return v * (2.0 * wp.atan2(s, c[3]) / s)


@wp.func
def quat_angle_between(a: wp.quat, b: wp.quat):
    """Angle [rad] in [0, π] of the rotation taking orientation ``b`` to ``a`` (of ``a ⊗ b⁻¹``)."""
    d = wp.abs(wp.dot(a, b))
    return 2.0 * wp.acos(wp.min(d, 1.0))


@wp.func
def quat_yaw(q: wp.quat):
    """Heading angle [rad] in (-π, π]: the world yaw of the body x axis projected onto the ground plane."""
    x_w = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    return wp.atan2(x_w[1], x_w[0])


@wp.func
def quat_heading(q: wp.quat):
    """The heading frame of an orientation: the rotation by :func:`quat_yaw` about world z.

    A world vector in the heading frame is ``wp.quat_rotate_inv(quat_heading(q), v_w)``.
    """
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), quat_yaw(q))


@wp.func
def gravity_projected(q: wp.quat):
    """Unit gravity direction (world ``-z``) in the body frame of orientation ``q``."""
    return wp.quat_rotate_inv(q, wp.vec3(0.0, 0.0, -1.0))


@wp.func
def rng_state(seed: int, env: int, counter: int, purpose: int):
    """Counter-based random state keyed by ``(seed, env, counter, purpose)``, for ``wp.randf(state)`` and friends.

    Each key is hashed in its own stage (PCG), so keys differing in any component give unrelated streams and no
    two components can trade off against each other (as they would in ``seed + offset``). Draws depend on the env
    index and on that env's own counter only, never on the env count or on other envs' draws.

    Args:
        seed: The run's seed.
        env: Env (world) index.
        counter: A per-env (or per-step) counter held in a device array and advanced on the device, so that each
            replay of a captured graph draws afresh.
        purpose: A constant distinct for every draw site (each module names its own).
    """
    state = wp.rand_init(seed, purpose)
    state = wp.rand_init(wp.int32(state), env)
    return wp.rand_init(wp.int32(state), counter)
