"""Student networks for DAgger and the deployable student: observation normaliser + network, deployable inputs only.

Two students share one interface (:class:`StudentNetwork`): the CVAE (:class:`unitracker.learn.cvae.CVAE`) and
the MLP baseline (:class:`MLPStudent`, the paper's "DAgger without CVAE": an MLP on the whole deployable observation,
history and future frames, with the same loss minus the KL). :class:`DeployableStudent` is what runs on the robot
and what ONNX export traces: ``forward(student_obs) -> action``, the raw deployable observation in, the action out,
the normaliser inside; it never sees the oracle observation.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import nn

from unitracker.learn.cvae import CVAE, CVAEConfig
from unitracker.learn.models import build_mlp
from unitracker.learn.normalizer import ObsNormalizer

__all__ = [
    "DeployableStudent",
    "MLPStudent",
    "MLPStudentConfig",
    "StudentArch",
    "StudentNetwork",
    "build_student_network",
]


class StudentNetwork(Protocol):
    """What DAgger needs of a student (inputs already normalised; ``N`` samples)."""

    teacher_obs_dim: int
    student_obs_dim: int
    action_dim: int
    reads_teacher_obs: bool
    """Whether :meth:`distill` and :meth:`rollout_action` read the oracle observation (else they get ``None``)."""
    training_only: tuple[str, ...]
    """Parameter-name prefixes :meth:`deploy` does not use; a deployable checkpoint may leave them out."""
    kl_weight: float
    """Weight of the KL term of the loss (0 for students without a latent)."""
    kl_free_nats: float
    """KL [nats] below which a sample's KL term costs nothing (0: the plain KL)."""
    prior_action_weight: float
    """Weight of the action loss of :meth:`deploy` beside the training path's (0: none; students whose training path
    is the deployed one need none)."""
    log_std: nn.Parameter
    """State-independent action log-std [action_dim]."""

    def distill(self, teacher_obs: torch.Tensor | None, student_obs: torch.Tensor, *, generator: torch.Generator
                ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor], torch.Tensor | None]:
        """Training path: ``(action_mean [N, A], kl [N], per-sample diagnostics {name: [N]}, deployed)`` with
        ``deployed`` the :meth:`deploy` action [N, A] of the same observations where ``prior_action_weight > 0``
        (computed with the training path's shared work), else ``None``."""

    def rollout_action(self, teacher_obs: torch.Tensor | None, student_obs: torch.Tensor, *,
                       generator: torch.Generator) -> torch.Tensor:
        """The student's action [N, A] during a rollout."""

    def deploy(self, student_obs: torch.Tensor, *, latent_noise: torch.Tensor | None = None) -> torch.Tensor:
        """The deployed action [N, A] from the deployable observation only."""


class StudentArch(enum.Enum):
    """Student architectures."""

    CVAE = "cvae"
    """The paper's CVAE: residual encoder on oracle obs, learned prior, decoder on proprio + z."""
    MLP = "mlp"
    """The baseline: an MLP on the whole deployable observation."""


@dataclass(frozen=True)
class MLPStudentConfig:
    """Sizes and initialisation of the MLP baseline student."""

    hidden_dims: tuple[int, ...] = (512, 256, 128)
    """Hidden layer widths (ELU after each)."""
    action_std_init: float = 1.0
    """Initial state-independent action standard deviation [action units]."""
    hidden_gain: float = math.sqrt(2.0)
    """Orthogonal-init gain of the hidden layers."""
    output_gain: float = 0.01
    """Orthogonal-init gain of the output layer."""


class MLPStudent(nn.Module):
    """``a = mlp(student_obs)`` on the whole deployable observation (proprio history and future frames).

    Attributes:
        teacher_obs_dim: Features of the oracle observation (unused; kept for the interface).
        student_obs_dim: Features of the deployable observation.
        action_dim: Action dimensions.
        config: Sizes and initialisation.
        mlp: [N, student_obs_dim] -> [N, action_dim].
        log_std: State-independent action log-std, shape [action_dim].
    """

    reads_teacher_obs = False
    training_only = ()
    kl_weight = 0.0
    kl_free_nats = 0.0
    prior_action_weight = 0.0

    def __init__(self, teacher_obs_dim: int, student_obs_dim: int, action_dim: int,
                 config: MLPStudentConfig = MLPStudentConfig(), *, generator: torch.Generator,
                 device: torch.device | str = "cpu") -> None:
        """Build the MLP from ``generator`` (a CPU generator) and move it to ``device``."""
        super().__init__()
        if generator.device.type != "cpu":
            raise ValueError(f"MLPStudent initialisation needs a CPU generator, got one on {generator.device}")
        if config.action_std_init <= 0.0:
            raise ValueError(f"action_std_init must be positive, got {config.action_std_init}")
        self.teacher_obs_dim = teacher_obs_dim
        self.student_obs_dim = student_obs_dim
        self.action_dim = action_dim
        self.config = config
        self.mlp = build_mlp(student_obs_dim, config.hidden_dims, action_dim, hidden_gain=config.hidden_gain,
                             output_gain=config.output_gain, generator=generator)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(config.action_std_init)))
        self.to(device)

    def distill(self, teacher_obs: torch.Tensor | None, student_obs: torch.Tensor, *, generator: torch.Generator
                ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor], None]:
        """``(mlp(student_obs) [N, A], zeros [N], {}, None)``: no latent, no KL, the training path deployed."""
        action_mean = self.mlp(student_obs)
        return action_mean, action_mean.new_zeros(action_mean.shape[0]), {}, None

    def rollout_action(self, teacher_obs: torch.Tensor | None, student_obs: torch.Tensor, *,
                       generator: torch.Generator) -> torch.Tensor:
        """The deployed action (the MLP mean), [N, A]."""
        return self.mlp(student_obs)

    def deploy(self, student_obs: torch.Tensor, *, latent_noise: torch.Tensor | None = None) -> torch.Tensor:
        """The MLP mean [N, A] (``latent_noise`` must be ``None``: there is no latent)."""
        if latent_noise is not None:
            raise ValueError("the MLP student has no latent to sample")
        return self.mlp(student_obs)


def build_student_network(arch: StudentArch, *, teacher_obs_dim: int, student_obs_dim: int, proprio_dim: int,
                          action_dim: int, cvae: CVAEConfig = CVAEConfig(), mlp: MLPStudentConfig = MLPStudentConfig(),
                          generator: torch.Generator, device: torch.device | str = "cpu") -> nn.Module:
    """The student network of ``arch`` (``cvae`` or ``mlp`` configures it; the other config is ignored).

    Args:
        arch: Which student.
        teacher_obs_dim: Features of the oracle observation.
        student_obs_dim: Features of the deployable observation.
        proprio_dim: Leading features of the deployable observation that are the proprio history.
        action_dim: Action dimensions.
        cvae: CVAE sizes (``arch`` CVAE).
        mlp: MLP sizes (``arch`` MLP).
        generator: CPU generator of the initial weights.
        device: Device of the network.
    """
    if arch == StudentArch.CVAE:
        return CVAE(teacher_obs_dim, student_obs_dim, proprio_dim, action_dim, cvae, generator=generator,
                    device=device)
    return MLPStudent(teacher_obs_dim, student_obs_dim, action_dim, mlp, generator=generator, device=device)


class DeployableStudent(nn.Module):
    """``action = network.deploy(normalizer(student_obs))``: the raw deployable observation in, the action out.

    The modules are shared, not copied: a wrapper made from a learner follows its training (``copy.deepcopy`` it to
    freeze one, e.g. for export). The normaliser's forward pass never updates its statistics.

    Attributes:
        network: The student network (:class:`StudentNetwork`).
        normalizer: Normaliser of the deployable observation (identity when the learner does not normalise).
        student_obs_dim: Features of the deployable observation.
        action_dim: Action dimensions.
    """

    def __init__(self, network: nn.Module, normalizer: ObsNormalizer | None) -> None:
        super().__init__()
        self.network = network
        self.normalizer = nn.Identity() if normalizer is None else normalizer
        self.student_obs_dim = network.student_obs_dim
        self.action_dim = network.action_dim

    def forward(self, student_obs: torch.Tensor, latent_noise: torch.Tensor | None = None) -> torch.Tensor:
        """Actions [N, action_dim] of raw deployable observations [N, student_obs_dim].

        Args:
            student_obs: The env's ``obs["student"]`` (or the robot's equivalent).
            latent_noise: CVAE only: standard normal noise [N, latent_dim] to sample the prior; ``None`` (default):
                the prior mean, deterministic.
        """
        return self.network.deploy(self.normalizer(student_obs), latent_noise=latent_noise)

    def load_learner_state(self, state: Mapping[str, Any], *, student_obs_key: str = "student") -> None:
        """Load the network and the deployable-observation normaliser from a DAgger ``state_dict()``.

        Raises:
            ValueError: if the state has a normaliser for ``student_obs_key`` and this wrapper none, or the reverse.
            KeyError: if the network state lacks a parameter deployment uses, or has one the network does not.
        """
        prefix = f"{student_obs_key}."
        normalizer_state = {key[len(prefix):]: value for key, value in state["normalizers"].items()
                            if key.startswith(prefix)}
        if bool(normalizer_state) != isinstance(self.normalizer, ObsNormalizer):
            raise ValueError(f"the learner state {'has' if normalizer_state else 'lacks'} a normaliser of "
                             f"{student_obs_key!r} and this student {'lacks' if normalizer_state else 'has'} one")
        missing, unexpected = self.network.load_state_dict(state["network"], strict=False)
        absent = [key for key in missing if not key.startswith(tuple(self.network.training_only))]
        if absent or unexpected:
            raise KeyError(f"student network state: missing {absent}, unexpected {list(unexpected)}")
        if normalizer_state:
            self.normalizer.load_state_dict(normalizer_state)
