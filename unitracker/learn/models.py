"""Actor-critic networks: ELU MLPs, a Gaussian policy with a state-independent learned log-std.

Initialisation is orthogonal (hidden layers gain sqrt(2), policy output gain 0.01, value output gain 1, biases 0),
drawn from a caller-owned ``torch.Generator`` on the CPU and then moved to the target device, so the same seed
gives the same network on every device and the global torch RNG is never touched. The Gaussian helpers are
written out by hand (no ``torch.distributions``): they launch no argument validation, hence no host syncs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

__all__ = [
    "ActorCritic",
    "ActorCriticConfig",
    "AlignedLinear",
    "build_mlp",
    "gaussian_entropy",
    "gaussian_kl",
    "gaussian_log_prob",
]

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True)
class ActorCriticConfig:
    """Sizes and initialisation of the actor and critic MLPs."""

    actor_hidden_dims: tuple[int, ...] = (512, 256, 128)
    """Hidden layer widths of the policy MLP (ELU after each)."""
    critic_hidden_dims: tuple[int, ...] = (512, 256, 128)
    """Hidden layer widths of the value MLP (ELU after each)."""
    init_std: float = 1.0
    """Initial action standard deviation (the learned log-std starts at log(init_std)), in action units."""
    hidden_gain: float = math.sqrt(2.0)
    """Orthogonal-init gain of the hidden layers."""
    actor_output_gain: float = 0.01
    """Orthogonal-init gain of the policy's output layer (small: initial actions near the default pose)."""
    critic_output_gain: float = 1.0
    """Orthogonal-init gain of the value output layer."""


class AlignedLinear(nn.Linear):
    """``nn.Linear`` whose CUDA matmuls read rows of a whole number of 16 bytes.

    cuBLAS multiplies a float32 matrix whose rows are not a multiple of 16 bytes long (the 1,263 features of the
    teacher's observation) with slow fallback kernels, in the forward pass and in the weight gradient alike. On CUDA
    the input and the weight are zero-padded to a multiple of four features first: the zero columns add nothing to
    the output, and the gradient of the weight's padding is dropped. The parameters, state dict and CPU path are
    those of ``nn.Linear``.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pad = -self.in_features % 4
        if pad == 0 or not x.is_cuda:
            return super().forward(x)
        return F.linear(F.pad(x, (0, pad)), F.pad(self.weight, (0, pad)), self.bias)


def build_mlp(input_dim: int, hidden_dims: Sequence[int], output_dim: int, *, hidden_gain: float,
              output_gain: float, generator: torch.Generator) -> nn.Sequential:
    """An MLP ``input_dim -> hidden_dims... -> output_dim`` of :class:`AlignedLinear` layers with ELU between them,
    orthogonally initialised.

    Args:
        input_dim: Input features.
        hidden_dims: Hidden layer widths (may be empty: a linear map).
        output_dim: Output features.
        hidden_gain: Orthogonal gain of every hidden layer.
        output_gain: Orthogonal gain of the last layer.
        generator: CPU generator the weights are drawn from.

    Returns:
        The network on the CPU, mapping [N, input_dim] to [N, output_dim].
    """
    dims = [input_dim, *hidden_dims, output_dim]
    layers: list[nn.Module] = []
    for i, (dim_in, dim_out) in enumerate(zip(dims[:-1], dims[1:])):
        # skip_init: the default Kaiming init would draw from the global RNG only to be overwritten.
        linear = torch.nn.utils.skip_init(AlignedLinear, dim_in, dim_out)
        is_output = i == len(dims) - 2
        with torch.no_grad():
            nn.init.orthogonal_(linear.weight, gain=output_gain if is_output else hidden_gain, generator=generator)
            linear.bias.zero_()
        layers.append(linear)
        if not is_output:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Gaussian policy ``N(mu(actor_obs), diag(exp(log_std))^2)`` and value function ``V(critic_obs)``.

    Inputs are expected already normalised (the learner owns the observation normalisers).

    Attributes:
        actor_obs_dim: Features of the policy input.
        critic_obs_dim: Features of the value input.
        action_dim: Action dimensions.
        config: Network sizes and initialisation.
        actor: Policy mean MLP, [N, actor_obs_dim] -> [N, action_dim].
        critic: Value MLP, [N, critic_obs_dim] -> [N, 1].
        log_std: Learned state-independent log standard deviation, shape [action_dim].
    """

    def __init__(self, actor_obs_dim: int, critic_obs_dim: int, action_dim: int,
                 config: ActorCriticConfig = ActorCriticConfig(), *, generator: torch.Generator,
                 device: torch.device | str = "cpu") -> None:
        """Build both networks from ``generator`` (a CPU generator) and move them to ``device``."""
        super().__init__()
        if generator.device.type != "cpu":
            raise ValueError(f"ActorCritic initialisation needs a CPU generator, got one on {generator.device}")
        if config.init_std <= 0.0:
            raise ValueError(f"init_std must be positive, got {config.init_std}")
        self.actor_obs_dim = actor_obs_dim
        self.critic_obs_dim = critic_obs_dim
        self.action_dim = action_dim
        self.config = config
        self.actor = build_mlp(actor_obs_dim, config.actor_hidden_dims, action_dim, hidden_gain=config.hidden_gain,
                               output_gain=config.actor_output_gain, generator=generator)
        self.critic = build_mlp(critic_obs_dim, config.critic_hidden_dims, 1, hidden_gain=config.hidden_gain,
                                output_gain=config.critic_output_gain, generator=generator)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(config.init_std)))
        self.to(device)

    def action_mean_std(self, actor_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Policy mean and standard deviation, each shape [N, action_dim] (the std is an expanded view)."""
        mean = self.actor(actor_obs)
        return mean, self.log_std.exp().expand_as(mean)

    def act_deterministic(self, actor_obs: torch.Tensor) -> torch.Tensor:
        """The policy mean, shape [N, action_dim] (evaluation and export)."""
        return self.actor(actor_obs)

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """State value, shape [N]."""
        return self.critic(critic_obs).squeeze(-1)


def gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Log-density of ``actions`` under a diagonal Gaussian, summed over the last axis: [N, A] -> [N]."""
    z = (actions - mean) / std
    return (-0.5 * z.square() - std.log() - _LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, summed over the last axis: [N, A] -> [N]."""
    return (0.5 + _LOG_SQRT_2PI + std.log()).sum(-1)


def gaussian_kl(mean_old: torch.Tensor, std_old: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """``KL(N(mean_old, std_old) || N(mean, std))`` of diagonal Gaussians, summed over the last axis: [N, A] -> [N]."""
    return (torch.log(std / std_old) + (std_old.square() + (mean_old - mean).square()) / (2.0 * std.square())
            - 0.5).sum(-1)
