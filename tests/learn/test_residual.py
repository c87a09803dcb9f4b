"""The residual policy of fast adaptation: it starts as the student bitwise, the student stays frozen and receives
the raw observation, and PPO on the residual improves a biased student on one clip."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from unitracker import robot
from unitracker.env import EnvConfig
from unitracker.learn import PPOConfig
from unitracker.learn.cvae import CVAE, CVAEConfig
from unitracker.learn.normalizer import ObsNormalizer
from unitracker.learn.residual import (
    ResidualConfig,
    ResidualPolicy,
    residual_ppo,
    residual_update,
    student_digest,
    student_from_record,
    student_record,
)
from unitracker.learn.student import DeployableStudent, MLPStudent, MLPStudentConfig

LAYOUT = EnvConfig().obs_layout
ACTION_DIM = LAYOUT.joint_count
SMALL = ResidualConfig(hidden_dims=(32,), critic_hidden_dims=(32,))
PPO_CONFIG = PPOConfig(steps_per_env=4, epoch_count=2, mini_batch_count=2, actor_obs_key="student",
                       critic_obs_key="critic", normalize_obs=False)


def raw_obs(count: int, dim: int, seed: int) -> torch.Tensor:
    """Observations far from zero mean and unit scale (so normalising them changes them a lot)."""
    generator = torch.Generator().manual_seed(seed)
    return 3.0 * torch.randn(count, dim, generator=generator) + torch.linspace(-2.0, 2.0, dim)


def make_student(kind: str, *, seed: int = 0) -> DeployableStudent:
    """A random student of ``kind`` (``mlp`` or ``cvae``) whose normaliser holds statistics of raw observations."""
    generator = torch.Generator().manual_seed(seed)
    if kind == "mlp":
        network = MLPStudent(LAYOUT.teacher_size, LAYOUT.student_size, ACTION_DIM,
                             MLPStudentConfig(hidden_dims=(32,), output_gain=1.0), generator=generator)
    else:
        network = CVAE(LAYOUT.teacher_size, LAYOUT.student_size, LAYOUT.history_length * LAYOUT.proprio_size,
                       ACTION_DIM, CVAEConfig(latent_dim=8, encoder_hidden_dims=(16,), prior_hidden_dims=(16,),
                                              decoder_hidden_dims=(16,), action_output_gain=1.0),
                       generator=generator)
    normalizer = ObsNormalizer(LAYOUT.student_size)
    normalizer.update(raw_obs(64, LAYOUT.student_size, seed + 100))
    return DeployableStudent(network, normalizer).eval()


def make_policy(student: DeployableStudent | None, *, seed: int = 1) -> ResidualPolicy:
    policy = ResidualPolicy(student, LAYOUT.student_size, LAYOUT.critic_size, ACTION_DIM, SMALL,
                            generator=torch.Generator().manual_seed(seed))
    # Give the policy's own normalisers statistics unlike the student's: a student fed the policy's normalised
    # input (instead of the raw one through its own normaliser) would act differently.
    policy.update_normalizers(raw_obs(32, LAYOUT.student_size, 7) * 0.1 + 5.0, raw_obs(32, LAYOUT.critic_size, 8),
                              mask=torch.ones(32, dtype=torch.bool))
    return policy


@pytest.mark.parametrize("kind", ["mlp", "cvae"])
def test_at_zero_residual_the_adapted_policy_acts_as_the_student_bitwise(kind):
    student = make_student(kind)
    policy = make_policy(student)
    ppo = residual_ppo(policy, 4, PPO_CONFIG, device="cpu")
    obs = raw_obs(16, LAYOUT.student_size, 3)
    expected = student(obs)

    assert torch.count_nonzero(policy.residual_action(obs)) == 0
    mean, std = policy.action_mean_std(obs)
    assert torch.equal(mean, expected)
    assert torch.equal(policy(obs), expected)
    assert torch.equal(ppo.act_inference({"student": obs, "critic": raw_obs(16, LAYOUT.critic_size, 4)}), expected)
    assert torch.equal(std, torch.ones_like(std))  # the untrained student's std, the default exploration
    # The test can fail: the student on the policy's normalised input, or on un-normalised raw input, differs.
    assert not torch.allclose(student.network.deploy(policy.actor_normalizer(obs)), expected)
    assert not torch.allclose(student.network.deploy(obs), expected)


def test_the_mean_is_the_student_on_the_raw_obs_plus_the_residual_on_the_normalised_obs():
    student = make_student("mlp")
    policy = make_policy(student)
    with torch.no_grad():
        policy.residual[-1].weight.normal_(generator=torch.Generator().manual_seed(5))
        policy.residual[-1].bias.fill_(0.25)
    obs = raw_obs(8, LAYOUT.student_size, 6)
    residual = policy.residual(policy.actor_normalizer(obs))
    assert residual.abs().min() > 0.0
    assert torch.equal(policy(obs), student(obs) + residual)
    critic_obs = raw_obs(8, LAYOUT.critic_size, 9)
    assert torch.equal(policy.value(critic_obs), policy.critic(policy.critic_normalizer(critic_obs)).squeeze(-1))


def test_the_student_is_frozen_and_outside_the_optimiser_and_the_state():
    student = make_student("mlp")
    policy = make_policy(student)
    ppo = residual_ppo(policy, 4, PPO_CONFIG, device="cpu")
    policy.train()
    assert policy.student is student and not student.training and not student.normalizer.training
    assert not any(p.requires_grad for p in student.parameters())
    optimised = {id(p) for group in ppo.optimizer.param_groups for p in group["params"]}
    assert optimised == {id(p) for p in policy.parameters()}
    assert not optimised & {id(p) for p in student.parameters()}
    assert not any(key.startswith("student") for key in policy.state_dict())
    with pytest.raises(ValueError, match="normalize_obs"):
        residual_ppo(policy, 4, dataclasses.replace(PPO_CONFIG, normalize_obs=True), device="cpu")


def test_from_scratch_the_residual_acts_alone():
    policy = make_policy(None)
    obs = raw_obs(4, LAYOUT.student_size, 2)
    assert policy.student is None and torch.count_nonzero(policy(obs)) == 0
    with torch.no_grad():
        policy.residual[-1].bias.fill_(0.5)
    assert torch.equal(policy(obs), torch.full((4, ACTION_DIM), 0.5))


@pytest.mark.parametrize("kind", ["mlp", "cvae"])
def test_a_student_record_rebuilds_the_same_student(kind):
    student = make_student(kind)
    record = student_record(student, source="memory")
    rebuilt = student_from_record(record, LAYOUT, "cpu")
    obs = raw_obs(8, LAYOUT.student_size, 1)
    assert record["digest"] == student_digest(rebuilt)
    assert torch.equal(rebuilt(obs), student(obs)) and not rebuilt.training
    tampered = {**record, "state": {**record["state"], "normalizer.count": record["state"]["normalizer.count"] + 1}}
    with pytest.raises(ValueError, match="digest"):
        student_from_record(tampered, LAYOUT, "cpu")


def test_a_record_stores_float16_only_where_it_loses_nothing():
    student = make_student("cvae")
    with torch.no_grad():  # weights as a student shipped in float16 holds them
        for parameter in student.network.parameters():
            parameter.copy_(parameter.half().float())
    record = student_record(student, source="memory")
    dtypes = {name: tensor.dtype for name, tensor in record["state"].items()}
    weights = [name for name, _ in student.network.named_parameters() if not name.startswith("encoder.")]
    assert not any(name.startswith("network.encoder.") for name in dtypes)  # deployment does not use it
    assert all(dtypes[f"network.{name}"] == torch.float16 for name in weights)
    assert dtypes["normalizer.mean_running"] == torch.float64  # the normaliser's statistics keep their precision
    rebuilt = student_from_record(record, LAYOUT, "cpu")
    obs = raw_obs(8, LAYOUT.student_size, 1)
    assert torch.equal(rebuilt(obs), student(obs))
    with torch.no_grad():  # what the student acts with is unchanged, so its digest is the same
        student.network.encoder.mean.weight.add_(1.0)
    assert student_digest(student) == record["digest"]
    # Randomly initialised float32 weights stay float32.
    assert record_dtypes_of(make_student("cvae"))["network.decoder.0.weight"] == torch.float32


def record_dtypes_of(student: DeployableStudent) -> dict:
    return {name: tensor.dtype for name, tensor in student_record(student, source="memory")["state"].items()}


# Adaptation on the tracking env ------------------------------------------------------------------------------------

BIASED_JOINTS = ("left_hip_pitch_joint", "right_hip_pitch_joint")
BIAS = -1.5
"""Action offset of the biased student on both hip pitches: the robot folds and falls in about 20 steps."""


def biased_student(layout) -> DeployableStudent:
    network = MLPStudent(layout.teacher_size, layout.student_size, ACTION_DIM, MLPStudentConfig(hidden_dims=(32,)),
                         generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for joint in BIASED_JOINTS:
            network.mlp[-1].bias[robot.ACTUATED_JOINT_NAMES.index(joint)] = BIAS
    return DeployableStudent(network, None).eval()


def test_adaptation_improves_a_biased_student_on_one_clip(device, env_clips):
    """50 PPO updates of the residual on one 3 s clip: the frozen student is bitwise unchanged, and the return per
    step (mean reward of the rollouts, termination penalties included) and the episode length rise.

    The setting that makes this reliable on 8 CPU envs: deterministic dynamics (no randomisation: pushes and gain
    draws would bury the signal), a student whose offset makes the robot fall in about 20 steps, full-batch updates
    with a strong learning rate under the KL schedule. Over seeds 0-5 of this setting the last five iterations beat
    the first five by x1.19-2.1 in episode length and by +0.45-4.0 in return per step (seed 2, used here: x2.1 and
    +4.0); without learning the two drift by a few percent, and the return per step usually falls. (The undiscounted
    episode return is no measure here: a robot that falls later collects more negative per-step terms before paying
    the same -200.)
    """
    from unitracker.env import TrackingEnv, student_env_config
    from unitracker.env.config import RandomizationConfig
    from unitracker.motion.library import MotionLibrary

    env_count, seed = 8, 2
    library = MotionLibrary.from_clips(env_clips[:1], device=device)  # 3 s
    base = student_env_config(env_count)
    config = dataclasses.replace(base, sampler=dataclasses.replace(base.sampler, seed=seed),
                                 randomization=RandomizationConfig(seed=seed))
    env = TrackingEnv(config, library, device=device)
    student = biased_student(env.obs_layout)
    student_state = {name: value.clone() for name, value in student.state_dict().items()}
    policy = ResidualPolicy(student, env.obs_layout.student_size, env.obs_layout.critic_size, ACTION_DIM,
                            ResidualConfig(hidden_dims=(32,), critic_hidden_dims=(64,), init_std=0.5),
                            generator=torch.Generator().manual_seed(seed + 1))
    ppo = residual_ppo(policy, env_count, PPOConfig(
        steps_per_env=24, epoch_count=4, mini_batch_count=1, learning_rate=3e-3, desired_kl=0.02, value_clip=None,
        actor_obs_key="student", critic_obs_key="critic", normalize_obs=False, seed=seed), device=device)

    obs = env.obs
    history = []
    for _ in range(50):
        obs = ppo.collect(env, obs)
        history.append(residual_update(ppo))

    for name, value in student.state_dict().items():
        assert torch.equal(value, student_state[name]), name
    assert not any(p.requires_grad for p in student.parameters())
    assert policy.residual_action(obs["student"]).abs().max() > 0.0

    def mean(name: str, rows: list[dict]) -> float:
        return float(torch.tensor([row[name] for row in rows]).nanmean())

    first, last = history[:5], history[-5:]
    assert mean("episode_length_mean", last) > 1.15 * mean("episode_length_mean", first), \
        [row["episode_length_mean"] for row in history]
    assert mean("reward_mean", last) > mean("reward_mean", first) + 0.3, [row["reward_mean"] for row in history]
