"""The paper's deployable student: a conditional VAE with a learned prior and a residual encoder.

Three diagonal Gaussians over a latent ``z`` of ``latent_dim`` entries, and a decoder:

* prior ``rho(z | s_deploy) = N(mu_rho(s_deploy), sigma_rho(s_deploy))`` on the whole deployable observation
  (proprio history and future reference frames);
* encoder ``eps(z | s_oracle) = N(mu_rho(s_deploy) + mu_eps(s_oracle), sigma_eps(s_oracle))``: the encoder MLP
  reads the teacher's oracle observation only and outputs a *residual* on the prior's mean plus its *own* standard
  deviation (not a correction of the prior's), as in the paper's equation;
* decoder ``D(a | s_proprio, z) = N(mu_D(s_proprio, z), sigma_D)`` on the proprioceptive history part of the
  deployable observation and ``z`` only: the paper's ablation shows that an explicit reference in the decoder input
  makes ``z`` useless. ``sigma_D`` is a learned *state-independent* log-std (one per action dimension); the
  distillation loss uses the decoder mean only (see :mod:`unitracker.learn.dagger` for how ``sigma_D`` is fitted).

Training (:meth:`CVAE.distill`): ``z = mu_post + sigma_eps · n`` with ``n ~ N(0, I)`` from the learner's generator
(reparameterised), the decoder mean at ``z``, and ``KL(eps || rho)`` summed over the latent entries. With the
residual encoder the KL's mean term is ``||mu_eps||² / (2 sigma_rho²)``: it does not depend on ``mu_rho``, so the
KL gives the prior's mean no gradient. ``mu_rho`` learns only through the decoder, as one summand of the training
path's latent, and nothing in the paper's loss scores the decoder at the deployed latent ``mu_rho`` alone;
``prior_action_weight`` (not the paper's) adds that term (see :mod:`unitracker.learn.dagger`). Deployment
(:meth:`CVAE.deploy`): ``z = mu_rho(s_deploy)``, the prior mean, deterministic; optionally ``z = mu_rho + sigma_rho ·
n`` with caller-supplied noise ``n`` (an explicit input keeps an exported graph free of random ops). The log-stds of
the latent heads are clamped to ``[latent_log_std_min, latent_log_std_max]``.

Inputs are expected already normalised (the learner owns the observation normalisers). The student observation is
``history_length`` proprio steps followed by the future frames (:mod:`unitracker.kernels.observations`); the
decoder reads its first ``proprio_dim = history_length · proprio_size`` entries.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from unitracker.learn.models import build_mlp, gaussian_kl

__all__ = ["CVAE", "CVAEConfig", "LatentSource"]


class LatentSource(enum.Enum):
    """Where the latent of the student's rollout actions comes from."""

    PRIOR_MEAN = "prior-mean"
    """``z = mu_rho``: the deployed policy (DAgger visits the states the deployed student reaches)."""
    PRIOR_SAMPLE = "prior-sample"
    """``z ~ rho``: the deployed policy with a sampled latent."""
    POSTERIOR_SAMPLE = "posterior-sample"
    """``z ~ eps``: the training path (reads the oracle observation; not deployable)."""


@dataclass(frozen=True)
class CVAEConfig:
    """Sizes, objective weight and initialisation of the CVAE student."""

    latent_dim: int = 64
    """Entries of the latent ``z`` (the paper's 64; its ablation tries 32, 128, 256)."""
    kl_weight: float = 0.1
    """Weight ``beta`` of ``KL(encoder || prior)`` in the distillation loss (the paper's 0.1)."""
    kl_free_nats: float = 0.0
    """Free nats ``lambda``: the loss's KL term is ``max(KL, lambda)`` per sample, so a sample's KL below ``lambda``
    costs nothing and the encoder is not pulled all the way onto the prior (a remedy for posterior collapse, not in
    the paper; 0 is the paper's plain KL)."""
    prior_action_weight: float = 0.0
    """Weight ``w`` of a second action loss, at the deployed latent: ``w · ||D(s_proprio, mu_rho) - a_T||²`` beside
    the training path's, so the prior and the decoder are also fitted on the path deployment runs (not in the paper;
    0 is the paper's loss)."""
    encoder_hidden_dims: tuple[int, ...] = (512, 256, 128)
    """Hidden widths of the encoder MLP (oracle observation -> residual mean and log-std), ELU after each."""
    prior_hidden_dims: tuple[int, ...] = (512, 256, 128)
    """Hidden widths of the prior MLP (deployable observation -> mean and log-std)."""
    decoder_hidden_dims: tuple[int, ...] = (512, 256, 128)
    """Hidden widths of the decoder MLP (proprio history and ``z`` -> action mean)."""
    latent_log_std_min: float = -5.0
    """Lower clamp of the encoder's and the prior's log-std."""
    latent_log_std_max: float = 2.0
    """Upper clamp of the encoder's and the prior's log-std."""
    rollout_latent: LatentSource = LatentSource.PRIOR_MEAN
    """Latent of the student's actions during DAgger rollouts."""
    action_std_init: float = 1.0
    """Initial decoder standard deviation ``sigma_D`` [action units]."""
    hidden_gain: float = math.sqrt(2.0)
    """Orthogonal-init gain of the hidden layers."""
    latent_output_gain: float = 0.01
    """Orthogonal-init gain of the latent mean and log-std heads (small: the initial residual is near 0 and the
    initial latent std near 1)."""
    action_output_gain: float = 0.01
    """Orthogonal-init gain of the decoder's output layer (small: initial actions near the default pose)."""


def _linear(input_dim: int, output_dim: int, *, gain: float, generator: torch.Generator) -> nn.Linear:
    linear = torch.nn.utils.skip_init(nn.Linear, input_dim, output_dim)
    with torch.no_grad():
        nn.init.orthogonal_(linear.weight, gain=gain, generator=generator)
        linear.bias.zero_()
    return linear


class GaussianMLP(nn.Module):
    """An ELU trunk with two linear heads: a mean and a clamped log-std, each [N, output_dim].

    Attributes:
        trunk: [N, input_dim] -> [N, hidden_dims[-1]] (ELU after every layer).
        mean: Mean head.
        log_std: Log-std head (clamped to ``log_std_bounds`` in :meth:`forward`).
        log_std_bounds: ``(min, max)`` of the log-std.
    """

    def __init__(self, input_dim: int, hidden_dims: Sequence[int], output_dim: int, *, hidden_gain: float,
                 output_gain: float, log_std_bounds: tuple[float, float], generator: torch.Generator) -> None:
        super().__init__()
        if not hidden_dims:
            raise ValueError("a Gaussian MLP needs at least one hidden layer")
        self.trunk = nn.Sequential(build_mlp(input_dim, hidden_dims[:-1], hidden_dims[-1], hidden_gain=hidden_gain,
                                             output_gain=hidden_gain, generator=generator), nn.ELU())
        self.mean = _linear(hidden_dims[-1], output_dim, gain=output_gain, generator=generator)
        self.log_std = _linear(hidden_dims[-1], output_dim, gain=output_gain, generator=generator)
        self.log_std_bounds = log_std_bounds

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and standard deviation, each [N, output_dim], of ``x`` [N, input_dim]."""
        features = self.trunk(x)
        return self.mean(features), self.log_std(features).clamp(*self.log_std_bounds).exp()


class CVAE(nn.Module):
    """Residual-encoder CVAE student (see the module docstring).

    Attributes:
        teacher_obs_dim: Features of the oracle observation the encoder reads.
        student_obs_dim: Features of the deployable observation the prior reads.
        proprio_dim: Leading features of the deployable observation the decoder reads (the proprio history).
        action_dim: Action dimensions.
        config: Sizes and initialisation.
        reads_teacher_obs: True: training needs the oracle observation.
        training_only: Parameter-name prefixes deployment does not use (the encoder): a deployable checkpoint
            may leave them out.
        encoder: Oracle obs [N, teacher_obs_dim] -> residual mean and std, each [N, latent_dim].
        prior: Deployable obs [N, student_obs_dim] -> mean and std, each [N, latent_dim].
        decoder: [N, proprio_dim + latent_dim] -> action mean [N, action_dim].
        log_std: Decoder log-std ``log sigma_D``, shape [action_dim] (state-independent).
    """

    reads_teacher_obs = True
    training_only = ("encoder.",)

    def __init__(self, teacher_obs_dim: int, student_obs_dim: int, proprio_dim: int, action_dim: int,
                 config: CVAEConfig = CVAEConfig(), *, generator: torch.Generator,
                 device: torch.device | str = "cpu") -> None:
        """Build the three networks from ``generator`` (a CPU generator) and move them to ``device``."""
        super().__init__()
        if generator.device.type != "cpu":
            raise ValueError(f"CVAE initialisation needs a CPU generator, got one on {generator.device}")
        if not 0 < proprio_dim <= student_obs_dim:
            raise ValueError(f"proprio_dim {proprio_dim} must be in (0, student_obs_dim = {student_obs_dim}]")
        if (config.latent_dim < 1 or min(config.kl_weight, config.kl_free_nats, config.prior_action_weight) < 0.0
                or config.action_std_init <= 0.0):
            raise ValueError("need latent_dim >= 1, kl_weight, kl_free_nats and prior_action_weight >= 0 and "
                             f"action_std_init > 0, got {config}")
        self.teacher_obs_dim = teacher_obs_dim
        self.student_obs_dim = student_obs_dim
        self.proprio_dim = proprio_dim
        self.action_dim = action_dim
        self.config = config
        bounds = (config.latent_log_std_min, config.latent_log_std_max)
        latent = config.latent_dim
        self.encoder = GaussianMLP(teacher_obs_dim, config.encoder_hidden_dims, latent, hidden_gain=config.hidden_gain,
                                   output_gain=config.latent_output_gain, log_std_bounds=bounds, generator=generator)
        self.prior = GaussianMLP(student_obs_dim, config.prior_hidden_dims, latent, hidden_gain=config.hidden_gain,
                                 output_gain=config.latent_output_gain, log_std_bounds=bounds, generator=generator)
        self.decoder = build_mlp(proprio_dim + latent, config.decoder_hidden_dims, action_dim,
                                 hidden_gain=config.hidden_gain, output_gain=config.action_output_gain,
                                 generator=generator)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(config.action_std_init)))
        self.to(device)

    @property
    def kl_weight(self) -> float:
        """Weight ``beta`` of the KL term."""
        return self.config.kl_weight

    @property
    def kl_free_nats(self) -> float:
        """KL [nats] below which a sample's KL term costs nothing."""
        return self.config.kl_free_nats

    @property
    def prior_action_weight(self) -> float:
        """Weight of the action loss at the deployed latent (0: the paper's loss)."""
        return self.config.prior_action_weight

    def prior_distribution(self, student_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Prior mean and std, each [N, latent_dim], of normalised deployable observations [N, student_obs_dim]."""
        return self.prior(student_obs)

    def posterior_distribution(self, teacher_obs: torch.Tensor, prior_mean: torch.Tensor
                               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Encoder distribution on normalised oracle observations [N, teacher_obs_dim].

        Returns:
            ``(mean, std, residual)``, each [N, latent_dim]: ``mean = prior_mean + residual``, ``std`` the
            encoder's own.
        """
        residual, std = self.encoder(teacher_obs)
        return prior_mean + residual, std, residual

    def decode(self, student_obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Decoder mean [N, action_dim] from the proprio part of ``student_obs`` [N, student_obs_dim] and ``z``."""
        return self.decoder(torch.cat([student_obs[..., :self.proprio_dim], z], dim=-1))

    def distill(self, teacher_obs: torch.Tensor, student_obs: torch.Tensor, *, generator: torch.Generator
                ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor], torch.Tensor | None]:
        """The training path: decoder mean at a reparameterised posterior sample, and ``KL(eps || rho)``.

        Args:
            teacher_obs: Normalised oracle observations, [N, teacher_obs_dim].
            student_obs: Normalised deployable observations, [N, student_obs_dim].
            generator: Source of the latent noise (on the tensors' device).

        Returns:
            ``(action_mean [N, action_dim], kl [N], terms, deployed)`` with per-sample diagnostics ``terms``, each
            [N]: ``prior_std`` and ``posterior_std`` (means over latent entries), ``residual_rms`` (root mean square
            of the encoder's residual); ``deployed``, where ``prior_action_weight > 0``, the decoder mean at the
            prior mean [N, action_dim] (:meth:`deploy`'s action, from the same prior pass), else ``None``.
        """
        prior_mean, prior_std = self.prior_distribution(student_obs)
        mean, std, residual = self.posterior_distribution(teacher_obs, prior_mean)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        action_mean = self.decode(student_obs, mean + std * noise)
        kl = gaussian_kl(mean, std, prior_mean, prior_std)
        with torch.no_grad():
            terms = {"prior_std": prior_std.mean(-1), "posterior_std": std.mean(-1),
                     "residual_rms": residual.square().mean(-1).sqrt()}
        deployed = self.decode(student_obs, prior_mean) if self.prior_action_weight > 0.0 else None
        return action_mean, kl, terms, deployed

    def rollout_action(self, teacher_obs: torch.Tensor | None, student_obs: torch.Tensor, *,
                       generator: torch.Generator) -> torch.Tensor:
        """The student's action [N, action_dim] during a DAgger rollout, with the latent of ``rollout_latent``."""
        source = self.config.rollout_latent
        if source == LatentSource.PRIOR_MEAN:
            return self.deploy(student_obs)
        prior_mean, prior_std = self.prior_distribution(student_obs)
        if source == LatentSource.PRIOR_SAMPLE:
            mean, std = prior_mean, prior_std
        else:
            mean, std, _ = self.posterior_distribution(teacher_obs, prior_mean)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return self.decode(student_obs, mean + std * noise)

    def deploy(self, student_obs: torch.Tensor, *, latent_noise: torch.Tensor | None = None) -> torch.Tensor:
        """The deployed action [N, action_dim] from normalised deployable observations only.

        Args:
            student_obs: [N, student_obs_dim].
            latent_noise: ``None``: ``z`` is the prior mean (deterministic, the default); else standard normal
                noise [N, latent_dim] and ``z = mu_rho + sigma_rho · latent_noise``.
        """
        prior_mean, prior_std = self.prior_distribution(student_obs)
        z = prior_mean if latent_noise is None else prior_mean + prior_std * latent_noise
        return self.decode(student_obs, z)
