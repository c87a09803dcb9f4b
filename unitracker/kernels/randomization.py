"""Domain randomisation with keyed per-env RNG: model fields at reset, perturbations inside the step.

Model fields (friction, link mass and inertia, torso COM, PD gains, torque limits) are drawn for the envs of a mask.
Each draw starts from the *nominal* values, so re-drawing never accumulates, and is written to the world's slice of
the flat Newton arrays; the caller then notifies the solver. Draw ``n`` of env ``e`` uses
``rng_state(seed, e, n, purpose)``: the draws of one env never depend on the env count or on other envs.

Per step (captured): Gaussian feed-forward torque noise, and periodic horizontal velocity pushes of the root.

The draws also write their summary to the privileged vector of the critic
(:data:`unitracker.layout.PRIVILEGED_SIZE` entries, named there).
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from unitracker import robot
from unitracker.layout import (
    PRIVILEGED_ACTION_DELAY,
    PRIVILEGED_COM_OFFSET,
    PRIVILEGED_FRICTION,
    PRIVILEGED_KD_SCALE,
    PRIVILEGED_KP_SCALE,
    PRIVILEGED_MASS_SCALE,
    ROOT_DOF_COUNT,
    ROOT_LIN_VEL,
)
from unitracker.kernels.math import rng_state
from unitracker.kernels.types import TrackingData

__all__ = ["NominalModel", "advance_draws", "draw_asset", "draw_dynamics", "perturb"]

TORSO_INDEX = robot.BODY_NAMES.index("torso_link")
"""Body index of the torso, whose centre of mass is shifted."""
_ASSET_PURPOSE = 0xA55E
_FRICTION_PURPOSE = 0xF1C7
_COM_PURPOSE = 0xC0F0
_GAIN_PURPOSE = 0x6A17
_DELAY_PURPOSE = 0xDE1A
_PUSH_PURPOSE = 0x9054
_NOISE_PURPOSE = 0x7A0C


@dataclass(frozen=True)
class NominalModel:
    """The nominal per-world model fields that the draws scale, and the robot's shapes per world.

    Copies taken once from the Newton model before any draw, so that every draw starts from them.
    """

    shape_count: int
    """Robot shapes per world (all of them get the drawn friction)."""
    body_mass: wp.array2d[float]
    """Link masses [kg], shape [E, 30]."""
    body_inertia: wp.array2d[wp.mat33]
    """Link inertias [kg·m²] about the COM, link frame, shape [E, 30]."""
    body_com: wp.array2d[wp.vec3]
    """Link centres of mass [m], link frame, shape [E, 30]."""
    joint_target_ke: wp.array2d[float]
    """PD stiffness per DoF [N·m/rad], shape [E, 29]."""
    joint_target_kd: wp.array2d[float]
    """PD damping per DoF [N·m·s/rad], shape [E, 29]."""
    joint_effort_limit: wp.array2d[float]
    """Torque limit per DoF [N·m], shape [E, 29]."""

    @classmethod
    def copy_of(cls, model, env_count: int, shape_count: int) -> NominalModel:
        """Copies of the per-world fields of the Newton model ``model`` of ``env_count`` worlds."""
        per_world = (env_count, -1)
        return cls(
            shape_count=shape_count,
            body_mass=wp.clone(model.body_mass).reshape(per_world),
            body_inertia=wp.clone(model.body_inertia).reshape(per_world),
            body_com=wp.clone(model.body_com).reshape(per_world),
            joint_target_ke=wp.clone(model.joint_target_ke).reshape(per_world),
            joint_target_kd=wp.clone(model.joint_target_kd).reshape(per_world),
            joint_effort_limit=wp.clone(model.joint_effort_limit).reshape(per_world),
        )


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
    if b == TORSO_INDEX:
        crng = rng_state(seed, env, n, _COM_PURPOSE)
        offset = wp.vec3(_lerp(com_offset_range[0], com_offset_range[1], wp.randf(crng)),
                         _lerp(com_offset_range[0], com_offset_range[1], wp.randf(crng)),
                         _lerp(com_offset_range[0], com_offset_range[1], wp.randf(crng)))
        com = com + offset
        for k in range(3):
            privileged_out[env, PRIVILEGED_COM_OFFSET + k] = offset[k]
    body_com_out[env, b] = com
    if b == 0:
        frng = rng_state(seed, env, n, _FRICTION_PURPOSE)
        mu = _lerp(friction_range[0], friction_range[1], wp.randf(frng))
        start = shape_world_start[env]
        for k in range(shape_count):
            shape_mu_out[start + k] = mu
        privileged_out[env, PRIVILEGED_FRICTION] = mu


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
    privileged_out[env, PRIVILEGED_MASS_SCALE] = total / float(mass_scale_in.shape[1])


def draw_asset(config, nominal: NominalModel, model, d: TrackingData,
               env_mask: wp.array) -> None:
    """Draw friction, link masses (inertia scaled alike) and the torso COM offset for the envs of ``env_mask``.

    Writes the Newton ``model``'s flat arrays in place (shape friction, mass, inertia, their inverses, COM),
    ``d.mass_scale`` and the asset part of ``d.privileged``. Reads ``d.draw_count``, the per-env draw counter
    (:func:`advance_draws` advances it).
    """
    env_count, body_count = nominal.body_mass.shape
    shape2 = (env_count, body_count)
    wp.launch(
        _draw_asset, dim=shape2,
        inputs=[config.seed, wp.vec2(*config.friction_range), wp.vec2(*config.mass_scale_range),
                wp.vec2(*config.com_offset_range), model.shape_world_start, nominal.shape_count, nominal.body_mass,
                nominal.body_inertia, nominal.body_com, env_mask, d.draw_count],
        outputs=[model.shape_material_mu, model.body_mass.reshape(shape2), model.body_inv_mass.reshape(shape2),
                 model.body_inertia.reshape(shape2), model.body_inv_inertia.reshape(shape2),
                 model.body_com.reshape(shape2), d.privileged, d.mass_scale],
        device=model.device,
    )
    wp.launch(_mean_mass_scale, dim=env_count, inputs=[env_mask, d.mass_scale], outputs=[d.privileged],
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
    dof = ROOT_DOF_COUNT + j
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
    privileged_out[env, PRIVILEGED_KP_SCALE] = kp / float(joint_count)
    privileged_out[env, PRIVILEGED_KD_SCALE] = kd / float(joint_count)
    privileged_out[env, PRIVILEGED_ACTION_DELAY] = float(action_delay_in[env])


def draw_dynamics(config, nominal: NominalModel, model, d: TrackingData,
                  env_mask: wp.array) -> None:
    """Draw per-joint kp, kd and torque-limit scales and the per-env action delay for the envs of ``env_mask``.

    Gains are drawn when ``config.dynamics``, the delay (up to the length of ``d.action_line`` less one) when
    ``config.delay``; otherwise nominal values are restored. Writes the Newton ``model``'s gains and limits,
    ``d.action_delay``, ``d.gain_scale`` and the dynamics part of ``d.privileged``. ``d.draw_count`` is read, not
    advanced (see :func:`advance_draws`).
    """
    env_count, joint_count = d.gain_scale.shape[0], d.gain_scale.shape[1]
    max_delay = d.action_line.shape[1] - 1
    dof_shape = (env_count, -1)
    wp.launch(
        _draw_dynamics, dim=(env_count, joint_count),
        inputs=[config.seed, wp.vec2(*config.gain_scale_range), wp.vec2(*config.effort_scale_range), max_delay,
                config.dynamics, config.delay, nominal.joint_target_ke, nominal.joint_target_kd,
                nominal.joint_effort_limit, env_mask, d.draw_count],
        outputs=[model.joint_target_ke.reshape(dof_shape), model.joint_target_kd.reshape(dof_shape),
                 model.joint_effort_limit.reshape(dof_shape), d.action_delay, d.gain_scale],
        device=model.device,
    )
    wp.launch(_gain_summary, dim=env_count, inputs=[env_mask, d.gain_scale, d.action_delay], outputs=[d.privileged],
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
    joint_f_out[env, ROOT_DOF_COUNT + j] = torque_noise_std * wp.randn(rng)
    # Each env is pushed at its own phase so pushes do not synchronise across envs.
    if j == 0 and push_interval > 0 and (episode_step_in[env] + env * 7919) % push_interval == push_interval - 1:
        prng = rng_state(seed, env, step, _PUSH_PURPOSE)
        for k in range(2):
            v = ROOT_LIN_VEL + k
            joint_qd_out[env, v] = joint_qd_out[env, v] + push_velocity * (2.0 * wp.randf(prng) - 1.0)


def perturb(config, d: TrackingData) -> None:
    """Per step: Gaussian feed-forward torque noise on every hinge of ``d.joint_f``, and root velocity pushes of
    ``d.joint_qd`` at per-env phases.

    Keyed by ``(config.seed, env, d.step_count)``; the push phase follows ``d.episode_step``.
    """
    env_count = d.episode_step.shape[0]
    joint_count = d.joint_f.shape[1] - ROOT_DOF_COUNT
    wp.launch(
        _perturb, dim=(env_count, joint_count),
        inputs=[config.seed, config.torque_noise_std, config.push_interval_steps, config.push_velocity, d.step_count,
                d.episode_step],
        outputs=[d.joint_f, d.joint_qd], device=d.joint_f.device,
    )
