"""Each domain randomisation changes the physics (or, for observation noise, only what the student sees)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from unitracker.env import TrackingEnv, teacher_env_config
from unitracker.env.config import RandomizationConfig
from unitracker.layout import PRIVILEGED_ACTION_DELAY
from unitracker.motion.library import MotionLibrary

ENV_COUNT = 4
STEPS = 40
OFF = RandomizationConfig(asset=False, dynamics=False, delay=False)
QUIET_DYNAMICS = dataclasses.replace(OFF, gain_scale_range=(1.0, 1.0), effort_scale_range=(1.0, 1.0),
                                     torque_noise_std=0.0, push_interval_steps=0)
"""Dynamics randomisation switched on with every effect at its neutral value."""
UNIT_ASSET = dataclasses.replace(OFF, friction_range=(1.0, 1.0), mass_scale_range=(1.0, 1.0),
                                 com_offset_range=(0.0, 0.0))


def rollout(env_clips, device, randomization, *, gain_scale=1.0, noise_level=0, max_delay=2, action_std=0.5):
    base = teacher_env_config(ENV_COUNT, gain_scale=gain_scale)
    config = dataclasses.replace(
        base, randomization=randomization, termination=dataclasses.replace(base.termination, early_termination=False),
        obs=dataclasses.replace(base.obs, noise_level=noise_level),
        action=dataclasses.replace(base.action, max_delay_steps=max_delay))
    env = TrackingEnv(config, MotionLibrary.from_clips(env_clips, device=device), device=device)
    joint_q, feet_z, student, teacher = [], [], [], []
    for step in range(STEPS):
        actions = action_std * torch.randn(ENV_COUNT, 23, generator=torch.Generator().manual_seed(step))
        env.step(actions)
        joint_q.append(env.sim.state.joint_q.numpy().reshape(ENV_COUNT, -1).copy())
        feet_z.append(env.sim.torch_views().feet_force[..., 2].sum(dim=1).numpy().copy())
        student.append(env.obs["student"].numpy().copy())
        teacher.append(env.obs["teacher"].numpy().copy())
    return {"joint_q": np.stack(joint_q), "feet_z": np.stack(feet_z), "student": np.stack(student),
            "teacher": np.stack(teacher), "env": env}


@pytest.fixture(scope="module")
def nominal(env_clips, device):
    return rollout(env_clips, device, OFF)


def assert_physics_differs(a, b, what: str) -> None:
    gap = np.max(np.abs(a["joint_q"] - b["joint_q"]))
    assert gap > 1e-3, f"{what} left the joint trajectory unchanged (max gap {gap:g})"


def test_neutral_randomisation_equals_nominal(env_clips, device, nominal):
    """Switch asset and dynamics randomisation on at neutral values: the rollout equals the nominal one."""
    neutral = rollout(env_clips, device, dataclasses.replace(QUIET_DYNAMICS, asset=True, friction_range=(1.0, 1.0),
                                                             mass_scale_range=(1.0, 1.0), com_offset_range=(0.0, 0.0),
                                                             dynamics=True))
    np.testing.assert_allclose(neutral["joint_q"], nominal["joint_q"], atol=1e-5)


@pytest.mark.parametrize("what, randomization", [
    ("friction", dataclasses.replace(UNIT_ASSET, asset=True, friction_range=(0.05, 0.05))),
    ("torso COM", dataclasses.replace(UNIT_ASSET, asset=True, com_offset_range=(0.05, 0.05))),
    ("PD gains", dataclasses.replace(QUIET_DYNAMICS, dynamics=True, gain_scale_range=(0.5, 0.5))),
    ("torque limits", dataclasses.replace(QUIET_DYNAMICS, dynamics=True, effort_scale_range=(0.1, 0.1))),
    ("torque noise", dataclasses.replace(QUIET_DYNAMICS, dynamics=True, torque_noise_std=3.0)),
    ("pushes", dataclasses.replace(QUIET_DYNAMICS, dynamics=True, push_interval_steps=10, push_velocity=1.0)),
    ("action delay", dataclasses.replace(OFF, delay=True)),
])
def test_each_randomisation_changes_the_physics(env_clips, device, nominal, what, randomization):
    """Randomise one thing at a clearly non-nominal value: the joint trajectory departs from the nominal one."""
    assert_physics_differs(rollout(env_clips, device, randomization), nominal, what)


def test_link_mass_scales_the_ground_reaction(env_clips, device):
    """Scale every link mass by 1.2 on stiff-gain robots holding their pose: the feet carry 1.2 times the force
    (±3 %)."""
    heavy = rollout(env_clips, device, dataclasses.replace(UNIT_ASSET, asset=True, mass_scale_range=(1.2, 1.2)),
                    gain_scale=10.0, action_std=0.0)
    env = heavy["env"]
    mass = env.sim.model.body_mass.numpy().reshape(ENV_COUNT, -1)
    nominal_mass = env.nominal.body_mass.numpy()
    np.testing.assert_allclose(mass, 1.2 * nominal_mass, rtol=1e-6)
    weight = 1.2 * nominal_mass.sum(axis=1) * 9.81
    np.testing.assert_allclose(np.median(heavy["feet_z"][-10:], axis=0), weight, rtol=0.03)


def test_delays_vary_across_envs_and_stay_in_range(env_clips, device):
    """Draw action delays for 16 envs: all in [0, max], at least two distinct values, reported to the critic."""
    base = teacher_env_config(16)
    config = dataclasses.replace(base, randomization=dataclasses.replace(OFF, delay=True))
    env = TrackingEnv(config, MotionLibrary.from_clips(env_clips, device=device), device=device)
    delay = env.data.action_delay.numpy()
    assert delay.min() >= 0 and delay.max() <= config.action.max_delay_steps
    assert len(np.unique(delay)) >= 2
    np.testing.assert_array_equal(env.data.privileged.numpy()[:, PRIVILEGED_ACTION_DELAY], delay)


def test_observation_noise_changes_only_the_student_view(env_clips, device, nominal):
    """Noise level 1: the student observation differs, the teacher's and the physics do not."""
    noisy = rollout(env_clips, device, OFF, noise_level=1)
    np.testing.assert_array_equal(noisy["joint_q"], nominal["joint_q"])
    np.testing.assert_array_equal(noisy["teacher"], nominal["teacher"])
    assert np.max(np.abs(noisy["student"] - nominal["student"])) > 1e-3
