"""Domain randomisation with keyed per-env RNG: model fields at reset, perturbations inside the step.

Model fields (friction, link mass and inertia, torso COM, PD gains, torque limits) are drawn for the envs of a mask
from the *nominal* values (so re-drawing never accumulates) and written to the world's slice of the flat Newton
arrays; the caller then notifies the solver. Draw ``n`` of env ``e`` uses ``rng_state(seed, e, n, purpose)``:
the draws of one env never depend on the env count or on other envs.

Per step (captured): Gaussian feed-forward torque noise and periodic horizontal velocity pushes of the root.

The privileged summary written for the critic, per env (8): friction, mean link-mass scale, torso COM offset
(x, y, z) [m], mean kp scale, mean kd scale, action delay [steps].
"""

from __future__ import annotations

import warp as wp

from unitracker.kernels.math import rng_state

__all__ = ["PRIVILEGED_COUNT", "advance_draws", "draw_asset", "draw_dynamics", "perturb"]

PRIVILEGED_COUNT = 8
_ASSET_PURPOSE = 0xA55E
_FRICTION_PURPOSE = 0xF1C7
_COM_PURPOSE = 0xC0F0
_GAIN_PURPOSE = 0x6A17
_DELAY_PURPOSE = 0xDE1A
_PUSH_PURPOSE = 0x9054
_NOISE_PURPOSE = 0x7A0C


@wp.func
def _lerp(low: float, high: float, u: float):
    return low + (high - low) * u


@wp.kernel
def _draw_asset(
    # Model:
    seed: int,
    friction_range: wp.vec2,
    mass_scale_range: wp.vec2,
    com_offset_range: wp.vec2,
    torso_index: int,
    shape_world_start: wp.array[wp.int32],
    shape_count: int,
    base_mass: wp.array2d[float],
    base_inertia: wp.array2d[wp.mat33],
    base_com: wp.array2d[wp.vec3],
    # In:
    env_mask_in: wp.array[wp.bool],
    draw_count_in: wp.array[wp.int32],
    # Out:
    shape_mu_out: wp.array[float],
    body_mass_out: wp.array2d[float],
    body_inv_mass_out: wp.array2d[float],
    body_inertia_out: wp.array2d[wp.mat33],
    body_inv_inertia_out: wp.array2d[wp.mat33],
    body_com_out: wp.array2d[wp.vec3],
    privileged_out: wp.array2d[float],
    mass_scale_out: wp.array2d[float],
):
    env, b = wp.tid()
    if not env_mask_in[env]:
        return
    n = draw_count_in[env]
    rng = rng_state(seed, env, n, _ASSET_PURPOSE + b)
    s = _lerp(mass_scale_range[0], mass_scale_range[1], wp.randf(rng))
    mass = base_mass[env, b] * s
    inertia = base_inertia[env, b] * s
    body_mass_out[env, b] = mass
    body_inv_mass_out[env, b] = 1.0 / mass
    body_inertia_out[env, b] = inertia
    body_inv_inertia_out[env, b] = wp.inverse(inertia)
    mass_scale_out[env, b] = s
    com = base_com[env, b]
    if b == torso_index:
        crng = rng_state(seed, env, n, _COM_PURPOSE)
        offset = wp.vec3(_lerp(com_offset_range[0], com_offset_range[1], wp.randf(crng)),
                         _lerp(com_offset_range[0], com_offset_range[1], wp.randf(crng)),
                         _lerp(com_offset_range[0], com_offset_range[1], wp.randf(crng)))
        com = com + offset
        privileged_out[env, 2] = offset[0]
        privileged_out[env, 3] = offset[1]
        privileged_out[env, 4] = offset[2]
    body_com_out[env, b] = com
    if b == 0:
        frng = rng_state(seed, env, n, _FRICTION_PURPOSE)
        mu = _lerp(friction_range[0], friction_range[1], wp.randf(frng))
        start = shape_world_start[env]
        for k in range(shape_count):
            shape_mu_out[start + k] = mu
        privileged_out[env, 0] = mu


@wp.kernel
def _mean_mass_scale(
    # In:
    env_mask_in: wp.array[wp.bool],
    mass_scale_in: wp.array2d[float],
    # Out:
    privileged_out: wp.array2d[float],
):
    env = wp.tid()
    if not env_mask_in[env]:
        return
    total = float(0.0)
    for b in range(mass_scale_in.shape[1]):
        total += mass_scale_in[env, b]
    privileged_out[env, 1] = total / float(mass_scale_in.shape[1])


def draw_asset(config, torso_index: int, shape_count: int, nominal: dict, model, env_mask: wp.array,
               draw_count: wp.array, privileged: wp.array, mass_scale: wp.array) -> None:
    """Draw friction, link masses (inertia scaled alike) and the torso COM offset for the envs of ``env_mask``.

    Args:
        config: :class:`unitracker.env.config.RandomizationConfig`.
        torso_index: Body index of the torso (its COM is shifted).
        shape_count: Robot shapes per world (all of them get the drawn friction).
        nominal: Nominal per-world ``body_mass`` [E, 30], ``body_inertia`` [E, 30] and ``body_com`` [E, 30].
        model: The Newton model (its flat arrays are written in place).
        env_mask: Envs to draw for, [E]; draw_count: per-env draw counter, [E] (read; see :func:`advance_draws`).
        privileged: Out: per-env summary [E, 8]; mass_scale: Out: per-link mass scale [E, 30].
    """
    env_count, body_count = nominal["body_mass"].shape
    shape2 = (env_count, body_count)
    wp.launch(
        _draw_asset, dim=shape2,
        inputs=[config.seed, wp.vec2(*config.friction_range), wp.vec2(*config.mass_scale_range),
                wp.vec2(*config.com_offset_range), torso_index, model.shape_world_start, shape_count,
                nominal["body_mass"], nominal["body_inertia"], nominal["body_com"], env_mask, draw_count],
        outputs=[model.shape_material_mu, model.body_mass.reshape(shape2), model.body_inv_mass.reshape(shape2),
                 model.body_inertia.reshape(shape2), model.body_inv_inertia.reshape(shape2),
                 model.body_com.reshape(shape2), privileged, mass_scale],
        device=model.device,
    )
    wp.launch(_mean_mass_scale, dim=env_count, inputs=[env_mask, mass_scale], outputs=[privileged],
              device=model.device)


@wp.kernel
def _draw_dynamics(
    # Model:
    seed: int,
    gain_scale_range: wp.vec2,
    effort_scale_range: wp.vec2,
    max_delay: int,
    randomize_gains: bool,
    randomize_delay: bool,
    base_ke: wp.array2d[float],
    base_kd: wp.array2d[float],
    base_effort: wp.array2d[float],
    # In:
    env_mask_in: wp.array[wp.bool],
    draw_count_in: wp.array[wp.int32],
    # Out:
    joint_ke_out: wp.array2d[float],
    joint_kd_out: wp.array2d[float],
    joint_effort_out: wp.array2d[float],
    action_delay_out: wp.array[wp.int32],
    gain_scale_out: wp.array3d[float],
):
    env, j = wp.tid()
    if not env_mask_in[env]:
        return
    dof = 6 + j
    n = draw_count_in[env]
    kp, kd, effort = float(1.0), float(1.0), float(1.0)
    if randomize_gains:
        rng = rng_state(seed, env, n, _GAIN_PURPOSE + j)
        kp = _lerp(gain_scale_range[0], gain_scale_range[1], wp.randf(rng))
        kd = _lerp(gain_scale_range[0], gain_scale_range[1], wp.randf(rng))
        effort = _lerp(effort_scale_range[0], effort_scale_range[1], wp.randf(rng))
    joint_ke_out[env, dof] = base_ke[env, dof] * kp
    joint_kd_out[env, dof] = base_kd[env, dof] * kd
    joint_effort_out[env, dof] = base_effort[env, dof] * effort
    gain_scale_out[env, j, 0] = kp
    gain_scale_out[env, j, 1] = kd
    if j == 0:
        delay = int(0)
        if randomize_delay:
            drng = rng_state(seed, env, n, _DELAY_PURPOSE)
            delay = wp.min(int(wp.randf(drng) * float(max_delay + 1)), max_delay)
        action_delay_out[env] = delay


@wp.kernel
def _gain_summary(
    # In:
    env_mask_in: wp.array[wp.bool],
    gain_scale_in: wp.array3d[float],
    action_delay_in: wp.array[wp.int32],
    # Out:
    privileged_out: wp.array2d[float],
):
    env = wp.tid()
    if not env_mask_in[env]:
        return
    kp, kd = float(0.0), float(0.0)
    joint_count = gain_scale_in.shape[1]
    for j in range(joint_count):
        kp += gain_scale_in[env, j, 0]
        kd += gain_scale_in[env, j, 1]
    privileged_out[env, 5] = kp / float(joint_count)
    privileged_out[env, 6] = kd / float(joint_count)
    privileged_out[env, 7] = float(action_delay_in[env])


def draw_dynamics(config, max_delay: int, nominal: dict, model, env_mask: wp.array, draw_count: wp.array,
                  action_delay: wp.array, privileged: wp.array, gain_scale: wp.array) -> None:
    """Draw per-joint kp, kd and torque-limit scales and the per-env action delay for the envs of ``env_mask``.

    Gains are drawn when ``config.dynamics``, the delay when ``config.delay``; otherwise nominal values are
    restored. ``draw_count`` is read, not advanced (see :func:`advance_draws`).
    """
    env_count, joint_count = gain_scale.shape[0], gain_scale.shape[1]
    dof_shape = (env_count, -1)
    wp.launch(
        _draw_dynamics, dim=(env_count, joint_count),
        inputs=[config.seed, wp.vec2(*config.gain_scale_range), wp.vec2(*config.effort_scale_range), max_delay,
                config.dynamics, config.delay, nominal["joint_target_ke"], nominal["joint_target_kd"],
                nominal["joint_effort_limit"], env_mask, draw_count],
        outputs=[model.joint_target_ke.reshape(dof_shape), model.joint_target_kd.reshape(dof_shape),
                 model.joint_effort_limit.reshape(dof_shape), action_delay, gain_scale],
        device=model.device,
    )
    wp.launch(_gain_summary, dim=env_count, inputs=[env_mask, gain_scale, action_delay], outputs=[privileged],
              device=model.device)


@wp.kernel
def _advance_draws(
    # In:
    env_mask_in: wp.array[wp.bool],
    # Out:
    draw_count_out: wp.array[wp.int32],
):
    env = wp.tid()
    if env_mask_in[env]:
        draw_count_out[env] = draw_count_out[env] + 1


def advance_draws(env_mask: wp.array, draw_count: wp.array) -> None:
    """Count one randomisation draw for the envs of ``env_mask``, so their next draw uses fresh keys."""
    wp.launch(_advance_draws, dim=env_mask.shape[0], inputs=[env_mask], outputs=[draw_count], device=env_mask.device)


@wp.kernel
def _perturb(
    # Model:
    seed: int,
    torque_noise_std: float,
    push_interval: int,
    push_velocity: float,
    # In:
    step_count_in: wp.array[wp.int32],
    episode_step_in: wp.array[wp.int32],
    # Out:
    joint_f_out: wp.array2d[float],
    joint_qd_out: wp.array2d[float],
):
    env, j = wp.tid()
    step = step_count_in[0]
    rng = rng_state(seed, env, step, _NOISE_PURPOSE + j)
    joint_f_out[env, 6 + j] = torque_noise_std * wp.randn(rng)
    # Each env is pushed at its own phase so pushes do not synchronise across envs.
    if j == 0 and push_interval > 0 and (episode_step_in[env] + env * 7919) % push_interval == push_interval - 1:
        prng = rng_state(seed, env, step, _PUSH_PURPOSE)
        joint_qd_out[env, 0] = joint_qd_out[env, 0] + push_velocity * (2.0 * wp.randf(prng) - 1.0)
        joint_qd_out[env, 1] = joint_qd_out[env, 1] + push_velocity * (2.0 * wp.randf(prng) - 1.0)


def perturb(config, step_count: wp.array, episode_step: wp.array, joint_f: wp.array, joint_qd: wp.array) -> None:
    """Per step: Gaussian feed-forward torque noise on every hinge, and root velocity pushes at per-env phases.

    Args:
        config: :class:`unitracker.env.config.RandomizationConfig`.
        joint_f: Out: feed-forward joint forces, shape [E, 29] (hinge entries written).
        joint_qd: Out: joint velocities, shape [E, 29] (root linear velocity kicked on push steps).
    """
    env_count = episode_step.shape[0]
    joint_count = joint_f.shape[1] - 6
    wp.launch(
        _perturb, dim=(env_count, joint_count),
        inputs=[config.seed, config.torque_noise_std, config.push_interval_steps, config.push_velocity, step_count,
                episode_step],
        outputs=[joint_f, joint_qd], device=joint_f.device,
    )
