"""Configuration of the tracking environment: observations, rewards, terminations, randomisation.

Frozen dataclasses, one docstring per field. Stage variants are functions returning ``dataclasses.replace``d
copies (:func:`teacher_env_config`, :func:`student_env_config`); nothing rewrites a field after construction.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from unitracker.env.sampler import SamplerConfig
from unitracker.layout import ObsLayout
from unitracker.kernels.reference import ReferenceConfig
from unitracker.sim.builder import SimConfig

__all__ = [
    "NOISE_LEVELS",
    "ActionConfig",
    "EnvConfig",
    "ObsConfig",
    "RandomizationConfig",
    "RewardConfig",
    "TerminationConfig",
    "student_env_config",
    "teacher_env_config",
]


@dataclass(frozen=True)
class ActionConfig:
    """Policy output -> PD targets: ``target = default_pos + scale * clip(action, -clip, clip)``."""

    clip: float = 10.0
    """Bound on each action entry (in action units, before scaling)."""
    scale_multiplier: float = 1.0
    """Multiplier on :data:`unitracker.robot.ACTION_SCALE` (0.25 · effort / kp per joint)."""
    max_delay_steps: int = 2
    """Length of the action delay line [control steps]; the per-env delay is drawn in [0, this] when randomised."""


NOISE_LEVELS = (0, 1, 2)
"""The student observation noise levels of the paper (:attr:`ObsConfig.noise_level`); the scripts accept these."""


@dataclass(frozen=True)
class ObsConfig:
    """Observation windows and noise."""

    history_length: int = 25
    """Steps of proprioceptive history in the student observation (the paper's 25)."""
    noise_level: int = 0
    """Student observation noise level, one of :data:`NOISE_LEVELS`: 0 none, 1 and 2 scale :attr:`noise_scales` by 1
    and 2."""
    noise_scales: tuple[float, float, float, float, float] = (0.01, 0.15, 0.2, 0.05, 0.0)
    """Uniform noise half-widths per noise level 1 of the student's proprioception, in order: joint position
    [rad], joint velocity [rad/s], root angular velocity [rad/s], projected gravity [1], previous action [1]."""


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward table: weights and kernel widths.

    Tracking terms are ``exp(-e / sigma²)`` with ``e`` a mean squared error, in [0, 1]; penalties are raw
    magnitudes with negative weights. Regularisation and penalty weights (action rate, torque, slippage) are
    multiplied by the curriculum scale; the termination penalty is not (not falling is the task).
    """

    keypoint_weight: float = 1.6
    keypoint_sigma: float = 0.3
    """[m] over the mean squared keypoint position error (world frame)."""
    feet_weight: float = 2.1
    feet_sigma: float = 0.15
    """[m] over the mean squared feet position error (world frame)."""
    body_rot_weight: float = 0.5
    body_rot_sigma: float = 0.4
    """[rad] over the mean squared rotation angle between each body and its reference."""
    joint_pos_weight: float = 0.75
    joint_pos_sigma: float = 0.5
    """[rad] over the mean squared joint position error (23 actuated joints)."""
    joint_vel_weight: float = 0.5
    joint_vel_sigma: float = 3.0
    """[rad/s] over the mean squared joint velocity error."""
    body_lin_vel_weight: float = 0.5
    body_lin_vel_sigma: float = 1.0
    """[m/s] over the mean squared link-origin linear velocity error (world frame)."""
    body_ang_vel_weight: float = 0.5
    body_ang_vel_sigma: float = 3.14
    """[rad/s] over the mean squared angular velocity error (world frame)."""
    action_rate_weight: float = -0.5
    """Times ``||a_t - a_{t-1}||²``."""
    torque_weight: float = -1e-6
    """Times ``Σ τ²`` [N²·m²] of the PD torques (clamped to the effort limits) at the end of the step."""
    slippage_weight: float = -1.0
    """Times ``Σ_feet ||v_xy|| · [F_z > contact_force_threshold]`` [m/s]: speed of feet in contact."""
    contact_force_threshold: float = 1.0
    """[N] of vertical foot force above which a foot counts as in contact."""
    termination_weight: float = -200.0
    """Paid once when an episode ends by a failure (not a time-out)."""


@dataclass(frozen=True)
class TerminationConfig:
    """Early termination (the paper's two conditions) and episode limits."""

    early_termination: bool = True
    """Apply the orientation and tracking-tolerance conditions (off: only time-outs and guards end episodes)."""
    gravity_xy_limit: float = 0.8
    """Fall when ``|g_x|`` or ``|g_y|`` of the root-frame projected gravity exceeds this."""
    keypoint_distance_limit: float = 0.5
    """[m]: end when the mean keypoint distance to the reference exceeds this."""
    max_episode_steps: int = 500
    """Time limit [control steps] (10 s at 50 Hz); a time-out, not a failure."""


@dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomisation, drawn per env with keyed RNG.

    Asset properties (stage 1) and dynamics (stage 2) are switched separately, as the paper decouples them.
    Model-field randomisation (friction, mass, COM, gains, effort) is re-drawn for envs that were reset, at
    :meth:`unitracker.env.TrackingEnv.apply_randomization` (once per rollout, outside the captured step, because
    the solver must be notified of model changes); the rest acts inside the step.
    """

    seed: int = 0
    """Seed of every randomisation draw."""
    asset: bool = False
    """Randomise friction, link masses and the torso's centre of mass."""
    friction_range: tuple[float, float] = (0.4, 1.2)
    """Sliding friction of the robot's shapes."""
    mass_scale_range: tuple[float, float] = (0.9, 1.1)
    """Per-link mass (and inertia) multiplier."""
    com_offset_range: tuple[float, float] = (-0.03, 0.03)
    """[m] per axis, added to the torso's centre of mass (body frame)."""
    dynamics: bool = False
    """Randomise PD gains, torque limits and noise, pushes and action delay."""
    gain_scale_range: tuple[float, float] = (0.85, 1.15)
    """Per-joint multiplier on kp and on kd (drawn separately)."""
    effort_scale_range: tuple[float, float] = (0.85, 1.0)
    """Per-joint multiplier on the torque limit."""
    torque_noise_std: float = 0.5
    """[N·m] Gaussian feed-forward torque noise per joint and step."""
    push_interval_steps: int = 250
    """Control steps between pushes (each env pushed at a per-env phase)."""
    push_velocity: float = 0.5
    """[m/s] maximum horizontal root velocity kick of a push."""
    delay: bool = False
    """Draw a per-env action delay in [0, ActionConfig.max_delay_steps] (part of the dynamics when on)."""


@dataclass(frozen=True)
class EnvConfig:
    """The whole tracking environment."""

    sim: SimConfig = SimConfig()
    reference: ReferenceConfig = ReferenceConfig()
    sampler: SamplerConfig = SamplerConfig()
    action: ActionConfig = ActionConfig()
    obs: ObsConfig = ObsConfig()
    reward: RewardConfig = RewardConfig()
    termination: TerminationConfig = TerminationConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    reset_height_offset: float = 0.0
    """[m] added to the reference root height at reference state initialisation."""
    penalty_scale: float = 1.0
    """Initial curriculum scale of the regularisation and penalty rewards (the learner changes it at run time)."""
    auto_reset: bool = True
    """Reset done envs inside the step (training). Off for evaluation: a done env keeps running (its reference
    clamped at the clip's end) and the evaluator stops reading it."""

    @property
    def env_count(self) -> int:
        """Number of envs (one G1 world each)."""
        return self.sim.world_count

    @property
    def obs_layout(self) -> ObsLayout:
        """Sizes of the observations this env builds, for this config's history and future windows."""
        return ObsLayout(self.obs.history_length, self.reference.future_count)


def teacher_env_config(env_count: int, **sim_overrides) -> EnvConfig:
    """Stage 1: oracle observations, early termination, RSI, asset randomisation only."""
    base = EnvConfig()
    return dataclasses.replace(
        base,
        sim=dataclasses.replace(base.sim, world_count=env_count, **sim_overrides),
        randomization=dataclasses.replace(base.randomization, asset=True),
        penalty_scale=0.1,
    )


def student_env_config(env_count: int, *, noise_level: int = 0, **sim_overrides) -> EnvConfig:
    """Stage 2: the teacher's env plus dynamics randomisation (gains, torques, pushes, delay) and observation noise."""
    base = teacher_env_config(env_count, **sim_overrides)
    return dataclasses.replace(
        base,
        obs=dataclasses.replace(base.obs, noise_level=noise_level),
        randomization=dataclasses.replace(base.randomization, dynamics=True, delay=True),
        penalty_scale=1.0,
    )
