"""The CVAE student: KL, the residual encoder and its sigma convention, the decoder's inputs, deployment."""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest
import torch

from unitracker.learn.cvae import CVAE, CVAEConfig
from unitracker.learn.models import gaussian_kl
from unitracker.learn.normalizer import ObsNormalizer
from unitracker.learn.student import DeployableStudent, MLPStudent, MLPStudentConfig, StudentArch, build_student_network

TEACHER_DIM, PROPRIO_DIM, FUTURE_DIM, ACTION_DIM = 12, 10, 6, 4
STUDENT_DIM = PROPRIO_DIM + FUTURE_DIM
SMALL = CVAEConfig(latent_dim=8, encoder_hidden_dims=(32, 16), prior_hidden_dims=(32, 16), decoder_hidden_dims=(32,),
                   latent_output_gain=1.0, action_output_gain=1.0)


def make_cvae(config: CVAEConfig = SMALL, seed: int = 0) -> CVAE:
    generator = torch.Generator().manual_seed(seed)
    return CVAE(TEACHER_DIM, STUDENT_DIM, PROPRIO_DIM, ACTION_DIM, config, generator=generator)


def inputs(count: int = 16, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(count, TEACHER_DIM, generator=generator), torch.randn(count, STUDENT_DIM, generator=generator)


def set_head(linear: torch.nn.Linear, bias: float) -> None:
    """A constant head: zero weights, the given bias."""
    with torch.no_grad():
        linear.weight.zero_()
        linear.bias.fill_(bias)


def test_kl_of_identical_gaussians_is_zero():
    generator = torch.Generator().manual_seed(0)
    mean = torch.randn(5, 7, generator=generator)
    std = torch.rand(5, 7, generator=generator) + 0.1
    kl = gaussian_kl(mean, std, mean.clone(), std.clone())
    assert kl.shape == (5,)
    assert torch.all(kl.abs() < 1e-6)
    # And not zero when they differ.
    assert torch.all(gaussian_kl(mean, std, mean + 0.3, std) > 0.0)


def test_kl_matches_a_hand_computation():
    # KL(N(m1, s1²) || N(m2, s2²)) = log(s2 / s1) + (s1² + (m1 - m2)²) / (2 s2²) - 1/2, per entry, summed:
    # entry 0: N(1, 2²) vs N(0, 1): log(1/2) + (4 + 1) / 2 - 1/2 = 2 - log 2;
    # entry 1: N(0, 0.5²) vs N(0.5, 1): log 2 + (0.25 + 0.25) / 2 - 1/2 = log 2 - 1/4.
    kl = gaussian_kl(torch.tensor([[1.0, 0.0]]), torch.tensor([[2.0, 0.5]]), torch.tensor([[0.0, 0.5]]),
                     torch.tensor([[1.0, 1.0]]))
    assert kl.item() == pytest.approx((2.0 - math.log(2.0)) + (math.log(2.0) - 0.25), rel=1e-6)


def test_zero_residual_puts_the_encoder_mean_on_the_prior_mean_with_its_own_std():
    cvae = make_cvae()
    set_head(cvae.encoder.mean, 0.0)
    teacher_obs, student_obs = inputs()
    prior_mean, prior_std = cvae.prior_distribution(student_obs)
    mean, std, residual = cvae.posterior_distribution(teacher_obs, prior_mean)
    assert torch.equal(residual, torch.zeros_like(residual))
    assert torch.equal(mean, prior_mean)
    # Sigma convention: the encoder's std is its own function of the oracle observation, not the prior's std.
    assert not torch.allclose(std, prior_std)
    other_student_obs = student_obs + 1.0
    other_prior_mean, other_prior_std = cvae.prior_distribution(other_student_obs)
    _, std_again, _ = cvae.posterior_distribution(teacher_obs, other_prior_mean)
    assert torch.equal(std_again, std) and not torch.allclose(other_prior_std, prior_std)
    _, std_other_teacher, _ = cvae.posterior_distribution(teacher_obs + 1.0, prior_mean)
    assert not torch.allclose(std_other_teacher, std)


def test_zero_residual_and_equal_stds_give_zero_kl():
    cvae = make_cvae()
    set_head(cvae.encoder.mean, 0.0)
    for network in (cvae.encoder, cvae.prior):
        set_head(network.log_std, -0.4)
    teacher_obs, student_obs = inputs()
    _, kl, terms, _ = cvae.distill(teacher_obs, student_obs, generator=torch.Generator().manual_seed(0))
    assert torch.all(kl.abs() < 1e-6)
    assert torch.allclose(terms["prior_std"], torch.full_like(terms["prior_std"], math.exp(-0.4)))


def test_distill_kl_matches_a_hand_computation_of_the_residual_encoder():
    """Residual 1, encoder std 2, prior std 1 on every latent entry: KL = latent_dim · (2 - log 2)."""
    cvae = make_cvae()
    set_head(cvae.encoder.mean, 1.0)
    set_head(cvae.encoder.log_std, math.log(2.0))
    set_head(cvae.prior.log_std, 0.0)
    teacher_obs, student_obs = inputs()
    _, kl, terms, _ = cvae.distill(teacher_obs, student_obs, generator=torch.Generator().manual_seed(0))
    expected = SMALL.latent_dim * (2.0 - math.log(2.0))
    torch.testing.assert_close(kl, torch.full_like(kl, expected), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(terms["residual_rms"], torch.ones_like(kl))


def test_the_kl_gives_the_prior_mean_no_gradient():
    """The residual encoder's KL depends on the residual, not on the prior's mean (the module docstring)."""
    cvae = make_cvae()
    teacher_obs, student_obs = inputs()
    _, kl, _, _ = cvae.distill(teacher_obs, student_obs, generator=torch.Generator().manual_seed(0))
    kl.sum().backward()
    for name, parameter in cvae.prior.mean.named_parameters():
        assert torch.count_nonzero(parameter.grad) == 0, name
    assert torch.count_nonzero(cvae.prior.log_std.weight.grad) > 0
    assert torch.count_nonzero(cvae.encoder.mean.weight.grad) > 0


@pytest.mark.parametrize("field", ["kl_weight", "kl_free_nats", "prior_action_weight"])
def test_negative_loss_weights_are_refused(field):
    with pytest.raises(ValueError, match=field):
        make_cvae(dataclasses.replace(SMALL, **{field: -0.1}))


def test_latent_log_std_is_clamped():
    cvae = make_cvae(dataclasses.replace(SMALL, latent_log_std_min=-2.0, latent_log_std_max=0.5))
    set_head(cvae.prior.log_std, 10.0)
    set_head(cvae.encoder.log_std, -10.0)
    teacher_obs, student_obs = inputs()
    prior_mean, prior_std = cvae.prior_distribution(student_obs)
    _, std, _ = cvae.posterior_distribution(teacher_obs, prior_mean)
    torch.testing.assert_close(prior_std, torch.full_like(prior_std, math.exp(0.5)))
    torch.testing.assert_close(std, torch.full_like(std, math.exp(-2.0)))


def test_decoder_reads_the_proprio_history_and_z_only():
    cvae = make_cvae()
    _, student_obs = inputs()
    z = torch.randn(student_obs.shape[0], SMALL.latent_dim, generator=torch.Generator().manual_seed(3))
    future_changed = student_obs.clone()
    future_changed[:, PROPRIO_DIM:] += 5.0
    assert torch.equal(cvae.decode(student_obs, z), cvae.decode(future_changed, z))
    proprio_changed = student_obs.clone()
    proprio_changed[:, 0] += 1.0
    assert not torch.allclose(cvae.decode(student_obs, z), cvae.decode(proprio_changed, z))
    assert not torch.allclose(cvae.decode(student_obs, z), cvae.decode(student_obs, z + 1.0))
    # The deployed action does see the future frames: through the prior.
    assert not torch.allclose(cvae.deploy(student_obs), cvae.deploy(future_changed))


def test_deploy_uses_the_prior_mean_and_samples_only_with_explicit_noise():
    cvae = make_cvae()
    _, student_obs = inputs()
    prior_mean, prior_std = cvae.prior_distribution(student_obs)
    assert torch.equal(cvae.deploy(student_obs), cvae.decode(student_obs, prior_mean))
    assert torch.equal(cvae.deploy(student_obs), cvae.deploy(student_obs))
    noise = torch.randn(prior_mean.shape, generator=torch.Generator().manual_seed(4))
    sampled = cvae.decode(student_obs, prior_mean + prior_std * noise)
    assert torch.equal(cvae.deploy(student_obs, latent_noise=noise), sampled)


def test_initialisation_is_seeded_and_leaves_the_global_rng_alone():
    state = torch.get_rng_state()
    a, b, c = make_cvae(seed=0), make_cvae(seed=0), make_cvae(seed=1)
    assert torch.equal(torch.get_rng_state(), state)
    for (name, pa), pb, pc in zip(a.named_parameters(), b.parameters(), c.parameters()):
        assert torch.equal(pa, pb), name
    assert not torch.equal(a.decoder[0].weight, c.decoder[0].weight)
    # Small default output gains: the initial residual is near zero and the latent std near one.
    default = make_cvae(CVAEConfig(latent_dim=8, encoder_hidden_dims=(32,), prior_hidden_dims=(32,),
                                   decoder_hidden_dims=(32,)))
    teacher_obs, student_obs = inputs()
    prior_mean, prior_std = default.prior_distribution(student_obs)
    _, std, residual = default.posterior_distribution(teacher_obs, prior_mean)
    assert residual.abs().max() < 0.1 and (std - 1.0).abs().max() < 0.1 and (prior_std - 1.0).abs().max() < 0.1


def test_deployable_student_normalises_raw_observations_and_loads_a_learner_state():
    cvae = make_cvae()
    normalizer = ObsNormalizer(STUDENT_DIM)
    _, student_obs = inputs(count=64)
    normalizer.update(3.0 * student_obs + 1.0)
    student = DeployableStudent(cvae, normalizer)
    raw = 3.0 * student_obs[:8] + 1.0
    assert torch.equal(student(raw), cvae.deploy(normalizer(raw)))
    assert student.student_obs_dim == STUDENT_DIM and student.action_dim == ACTION_DIM

    fresh = DeployableStudent(make_cvae(seed=5), ObsNormalizer(STUDENT_DIM))
    assert not torch.equal(fresh(raw), student(raw))
    teacher_normalizer = ObsNormalizer(TEACHER_DIM)
    learner_state = {"network": copy.deepcopy(cvae.state_dict()),
                     "normalizers": {**{f"student.{k}": v for k, v in normalizer.state_dict().items()},
                                     **{f"teacher.{k}": v for k, v in teacher_normalizer.state_dict().items()}}}
    fresh.load_learner_state(learner_state)
    assert torch.equal(fresh(raw), student(raw))
    with pytest.raises(ValueError, match="normaliser"):
        DeployableStudent(make_cvae(), None).load_learner_state(learner_state)


def test_deployable_student_exports_to_a_graph_of_the_deployable_observation_only():
    """``torch.export`` of ``forward(student_obs)``: one input, any batch size, the module's deterministic actions."""
    normalizer = ObsNormalizer(STUDENT_DIM)
    _, student_obs = inputs(count=32)
    normalizer.update(student_obs)
    student = copy.deepcopy(DeployableStudent(make_cvae(), normalizer)).eval()
    exported = torch.export.export(student, (student_obs[:2],), dynamic_shapes=({0: torch.export.Dim("batch")},))
    assert exported.graph_signature.user_inputs == ("student_obs",)
    assert torch.equal(exported.module()(student_obs), student(student_obs))


@pytest.mark.parametrize("arch", list(StudentArch))
def test_build_student_network_builds_each_architecture(arch):
    network = build_student_network(arch, teacher_obs_dim=TEACHER_DIM, student_obs_dim=STUDENT_DIM,
                                    proprio_dim=PROPRIO_DIM, action_dim=ACTION_DIM, cvae=SMALL,
                                    mlp=MLPStudentConfig(hidden_dims=(8,)), generator=torch.Generator().manual_seed(0))
    assert isinstance(network, CVAE if arch == StudentArch.CVAE else MLPStudent)
    assert network.reads_teacher_obs == (arch == StudentArch.CVAE)
    _, student_obs = inputs()
    assert network.deploy(student_obs).shape == (16, ACTION_DIM)


def test_mlp_student_reads_the_whole_deployable_observation_and_has_no_latent():
    mlp = MLPStudent(TEACHER_DIM, STUDENT_DIM, ACTION_DIM, MLPStudentConfig(hidden_dims=(32,), output_gain=1.0),
                     generator=torch.Generator().manual_seed(0))
    _, student_obs = inputs()
    future_changed = student_obs.clone()
    future_changed[:, PROPRIO_DIM:] += 1.0
    assert not torch.allclose(mlp.deploy(student_obs), mlp.deploy(future_changed))
    mean, kl, terms, deployed = mlp.distill(None, student_obs, generator=torch.Generator())
    assert torch.equal(mean, mlp.deploy(student_obs)) and torch.equal(kl, torch.zeros(16)) and terms == {}
    assert deployed is None
    with pytest.raises(ValueError, match="no latent"):
        mlp.deploy(student_obs, latent_noise=torch.zeros(16, 8))
