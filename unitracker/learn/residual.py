"""Stage 3, fast adaptation: a residual decoder on top of the frozen deployable student, trained by PPO.

The paper's residual decoder ``D(ã | s_p-deploy, s_g-deploy)`` reads what the CVAE prior reads, the whole deployable
observation (proprio history *and* the explicit future reference frames: out-of-distribution motions may not be
captured by the prior's latent, and the aim is to overfit a few clips), and its output is added to the frozen
student's action::

    a_final = a + ã,    a = student(s_deploy) (frozen),    ã = D(normalize(s_deploy))

The decoder's last layer starts at zero (weights and bias), so ``ã = 0`` exactly and the adapted policy starts as
the student, bitwise. Without a student (``student=None``, the paper's from-scratch baseline) the same network acts
alone: ``a_final = ã``. PPO explores with a learned state-independent log-std around ``a_final``; the value
function is an MLP on the privileged critic observation.

Observation handling (the design choice): :class:`ResidualPolicy` takes the **raw** observations and owns its
normalisers. The frozen student has its own deployable-observation normaliser (frozen with it) and must see the raw
observation through it; PPO's normalisers would hand the policy already normalised (and clipped) inputs, from which
the raw observation cannot be recovered exactly. So the PPO learner runs with ``normalize_obs=False``
(:func:`residual_ppo` refuses anything else) and :func:`residual_update` folds the rollout into the policy's
normalisers after each PPO update, exactly when PPO would fold its own (so the stored log-probabilities and values
stay those of the networks' actual inputs).

The frozen student is held outside the module tree: it is in no ``parameters()`` (hence in no optimiser and no
gradient reduction), in no ``state_dict()`` (a checkpoint stores it once, as :func:`student_record`), and
``train()`` and ``to()`` do not reach it (build it on the policy's device); it stays in eval mode with
``requires_grad`` off.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from unitracker.learn.average import WeightAverage
from unitracker.learn.checkpoint import from_plain, plain
from unitracker.learn.cvae import CVAE, CVAEConfig
from unitracker.learn.distributed import DistributedContext
from unitracker.learn.models import build_mlp
from unitracker.learn.normalizer import ObsNormalizer
from unitracker.learn.ppo import PPO, PPOConfig
from unitracker.learn.student import DeployableStudent, MLPStudent, MLPStudentConfig, StudentArch, build_student_network

__all__ = [
    "ResidualConfig",
    "ResidualLearner",
    "ResidualPolicy",
    "residual_ppo",
    "residual_update",
    "student_digest",
    "student_from_record",
    "student_record",
]


@dataclass(frozen=True)
class ResidualConfig:
    """Sizes, initialisation and input normalisation of the residual decoder and its critic."""

    hidden_dims: tuple[int, ...] = (256, 128)
    """Hidden widths of the residual decoder (ELU after each); lightweight next to the student."""
    critic_hidden_dims: tuple[int, ...] = (512, 256, 128)
    """Hidden widths of the value MLP on the critic observation."""
    init_std: float | None = None
    """Initial exploration std [action units]; ``None``: the student's learned per-joint std (the RMS distillation
    error DAgger fitted), or 1 without a student."""
    hidden_gain: float = math.sqrt(2.0)
    """Orthogonal-init gain of the hidden layers (the output layer of the decoder starts at exactly zero)."""
    critic_output_gain: float = 1.0
    """Orthogonal-init gain of the value output layer."""
    normalize_obs: bool = True
    """Pass the decoder's and the critic's raw inputs through the policy's running normalisers."""
    obs_clip: float = 5.0
    """Bound of the normalised observations."""


class ResidualPolicy(nn.Module):
    """PPO :class:`~unitracker.learn.ppo.Policy` ``N(student(s) + D(norm(s)), diag(exp(log_std))²)`` on raw inputs.

    Attributes:
        student: The frozen deployable student, raw deployable obs [N, actor_obs_dim] -> action [N, action_dim]
            (``None``: from scratch). Not a registered submodule (see the module docstring).
        actor_obs_dim: Features of the deployable observation (decoder and student input).
        critic_obs_dim: Features of the critic observation.
        action_dim: Action dimensions.
        config: Sizes and initialisation.
        residual: Decoder MLP, normalised deployable obs [N, actor_obs_dim] -> ã [N, action_dim].
        critic: Value MLP, normalised critic obs [N, critic_obs_dim] -> [N, 1].
        log_std: Learned state-independent log-std of the exploration, shape [action_dim].
        actor_normalizer: Normaliser of the decoder's input (identity with ``normalize_obs`` off).
        critic_normalizer: Normaliser of the critic's input (identity with ``normalize_obs`` off).
    """

    def __init__(self, student: DeployableStudent | None, actor_obs_dim: int, critic_obs_dim: int, action_dim: int,
                 config: ResidualConfig = ResidualConfig(), *, generator: torch.Generator,
                 device: torch.device | str = "cpu") -> None:
        """Freeze ``student`` (eval mode, no gradients) and build the decoder and critic from ``generator`` (CPU)."""
        super().__init__()
        if generator.device.type != "cpu":
            raise ValueError(f"ResidualPolicy initialisation needs a CPU generator, got one on {generator.device}")
        if student is not None and (student.student_obs_dim, student.action_dim) != (actor_obs_dim, action_dim):
            raise ValueError(f"the student maps {student.student_obs_dim} -> {student.action_dim} features, the "
                             f"policy {actor_obs_dim} -> {action_dim}")
        if config.init_std is not None and config.init_std <= 0.0:
            raise ValueError(f"init_std must be positive, got {config.init_std}")
        self.actor_obs_dim = actor_obs_dim
        self.critic_obs_dim = critic_obs_dim
        self.action_dim = action_dim
        self.config = config
        self.residual = build_mlp(actor_obs_dim, config.hidden_dims, action_dim, hidden_gain=config.hidden_gain,
                                  output_gain=0.0, generator=generator)
        self.critic = build_mlp(critic_obs_dim, config.critic_hidden_dims, 1, hidden_gain=config.hidden_gain,
                                output_gain=config.critic_output_gain, generator=generator)
        with torch.no_grad():
            self.residual[-1].weight.zero_()  # orthogonal with gain 0 is zero already; say it outright
        if config.init_std is not None:
            log_std = torch.full((action_dim,), math.log(config.init_std))
        elif student is not None:
            log_std = student.network.log_std.detach().cpu().clone()
        else:
            log_std = torch.zeros(action_dim)
        self.log_std = nn.Parameter(log_std)
        clip = config.obs_clip
        self.actor_normalizer = ObsNormalizer(actor_obs_dim, clip=clip) if config.normalize_obs else nn.Identity()
        self.critic_normalizer = ObsNormalizer(critic_obs_dim, clip=clip) if config.normalize_obs else nn.Identity()
        self.to(device)
        if student is not None:
            student.eval().requires_grad_(False)
        # Bypass nn.Module.__setattr__: a registered student would join parameters(), state_dict() and train().
        self.__dict__["student"] = student

    def student_action(self, actor_obs: torch.Tensor) -> torch.Tensor | None:
        """The frozen student's action [N, action_dim] of raw deployable observations (``None`` without one)."""
        if self.student is None:
            return None
        with torch.no_grad():
            return self.student(actor_obs)

    def residual_action(self, actor_obs: torch.Tensor) -> torch.Tensor:
        """The residual ``ã`` [N, action_dim] of raw deployable observations [N, actor_obs_dim]."""
        return self.residual(self.actor_normalizer(actor_obs))

    def action_mean_std(self, actor_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean ``a + ã`` (``ã`` alone from scratch) and std, each [N, action_dim], of **raw** observations."""
        mean = self.residual_action(actor_obs)
        student_action = self.student_action(actor_obs)
        if student_action is not None:
            mean = student_action + mean
        return mean, self.log_std.exp().expand_as(mean)

    def forward(self, actor_obs: torch.Tensor) -> torch.Tensor:
        """The deployed action ``a_final`` [N, action_dim] of raw deployable observations (deterministic)."""
        return self.action_mean_std(actor_obs)[0]

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """State value [N] of **raw** critic observations [N, critic_obs_dim]."""
        return self.critic(self.critic_normalizer(critic_obs)).squeeze(-1)

    @torch.no_grad()
    def update_normalizers(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor, *, mask: torch.Tensor,
                           reduce_sum: Callable[[torch.Tensor], None] | None = None) -> None:
        """Fold raw observations ([..., actor_obs_dim] and [..., critic_obs_dim], rows ``mask``) into the
        normalisers (no-op with ``normalize_obs`` off or in eval mode)."""
        if isinstance(self.actor_normalizer, ObsNormalizer):
            self.actor_normalizer.update(actor_obs, mask=mask, reduce_sum=reduce_sum)
            self.critic_normalizer.update(critic_obs, mask=mask, reduce_sum=reduce_sum)


def residual_ppo(policy: ResidualPolicy, env_count: int, config: PPOConfig, *, device: torch.device | str,
                 distributed: DistributedContext = DistributedContext()) -> PPO:
    """A PPO learner for ``policy``; its optimiser holds the decoder, critic and log-std only.

    Raises:
        ValueError: if ``config.normalize_obs`` is on (the policy must receive raw observations).
    """
    if config.normalize_obs:
        raise ValueError("the residual policy reads raw observations and normalises them itself: build its PPO "
                         "with normalize_obs=False (ResidualConfig.normalize_obs switches the policy's normalisers)")
    return PPO(policy, env_count, config, device=device, distributed=distributed)


def residual_update(ppo: PPO) -> dict[str, float]:
    """:meth:`PPO.update`, then the policy's normalisers folded forward with the rollout's valid observations."""
    stats = ppo.update()
    storage, cfg = ppo.storage, ppo.config
    ppo.actor_critic.update_normalizers(storage.obs[cfg.actor_obs_key], storage.obs[cfg.critic_obs_key],
                                        mask=storage.valid, reduce_sum=ppo.distributed.all_reduce_sum_)
    return stats


class ResidualLearner:
    """PPO on a :class:`ResidualPolicy`, its normalisers folded forward after each update (:func:`residual_update`),
    and optionally a moving average of the decoder's weights (:class:`~unitracker.learn.average.WeightAverage`):
    the adaptation's :class:`~unitracker.learn.runner.Learner`.

    Attributes:
        policy: The adapted policy.
        ppo: Its PPO learner (:func:`residual_ppo`).
        ema: The moving average of the decoder's weights (``residual.*``), or ``None``. It never acts in training.
    """

    name = "ppo"
    """Prefix of the learner's scalars."""

    def __init__(self, policy: ResidualPolicy, env_count: int, config: PPOConfig, *, ema_decay: float = 0.0,
                 device: torch.device | str, distributed: DistributedContext = DistributedContext()) -> None:
        self.policy = policy
        self.ppo = residual_ppo(policy, env_count, config, device=device, distributed=distributed)
        self.ema = WeightAverage(policy, ema_decay, prefix="residual.") if ema_decay != 0.0 else None

    @property
    def steps_per_env(self) -> int:
        return self.ppo.config.steps_per_env

    def collect(self, env, obs, *, on_step: Callable[[dict], None] | None = None):
        """:meth:`PPO.collect`."""
        return self.ppo.collect(env, obs, on_step=on_step)

    def update(self) -> dict[str, float]:
        """:func:`residual_update`, then the moving average moves."""
        stats = residual_update(self.ppo)
        if self.ema is not None:
            self.ema.update(self.policy)
        return stats

    def evaluation_policies(self) -> dict[str, Callable]:
        """The adapted policy ``a_final`` (``eval``) and, if one is kept, the moving average of its decoder
        (``eval_ema``, a copy taken now); both read the raw deployable observation."""
        key = self.ppo.config.actor_obs_key
        policies = {"eval": lambda obs: self.policy(obs[key])}
        if self.ema is not None:
            averaged = self.ema.averaged_copy(self.policy)
            policies["eval_ema"] = lambda obs: averaged(obs[key])
        return policies

    @torch.no_grad()
    def residual_rms(self) -> float:
        """Root mean square of ``ã`` over the last rollout's valid states (this process), with the updated
        decoder."""
        storage = self.ppo.storage
        residual = self.policy.residual_action(storage.obs[self.ppo.config.actor_obs_key][storage.valid])
        return float(residual.square().mean().sqrt()) if residual.numel() else 0.0

    def restart_episodes(self) -> None:
        self.ppo.restart_episodes()

    def state_dict(self) -> dict[str, Any]:
        """:meth:`PPO.state_dict`, and the moving average (``ema``) if one is kept."""
        return self.ppo.state_dict() | ({} if self.ema is None else {"ema": self.ema.state_dict()})

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`; a moving average this learner keeps and ``state`` lacks starts over."""
        self.ppo.load_state_dict(state)
        if self.ema is not None:
            self.ema.load_state_dict(state.get("ema"), self.policy)


# The frozen student in checkpoints ---------------------------------------------------------------------------------


def _acting_state(student: DeployableStudent) -> dict[str, torch.Tensor]:
    """The student's ``state_dict()`` less the parameters deployment does not use (a CVAE's encoder)."""
    unused = tuple(f"network.{prefix}" for prefix in student.network.training_only)
    return {name: tensor for name, tensor in student.state_dict().items() if not (unused and name.startswith(unused))}


def student_digest(student: DeployableStudent) -> str:
    """SHA-256 hex digest of the weights the student acts with and its normaliser statistics."""
    digest = hashlib.sha256()
    for name, tensor in sorted(_acting_state(student).items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def student_record(student: DeployableStudent, *, source: str) -> dict[str, Any]:
    """What rebuilds the frozen student without its checkpoint (an adapted checkpoint is self-contained).

    Returns:
        ``{"arch", "network_config", "obs_clip", "state", "digest", "source"}``: architecture, network config as
        plain data, normaliser clip (``None``: no normaliser), the ``state_dict()`` entries it acts with (a CVAE's
        encoder is left out) on the CPU, :func:`student_digest`, and where it was loaded from (information only).
        A float32 tensor whose every value float16 holds exactly (a student shipped with float16 weights) is
        stored as float16: ``load_state_dict`` restores the same float32 values, so the digest still matches.
    """
    if isinstance(student.network, CVAE):
        arch = StudentArch.CVAE
    elif isinstance(student.network, MLPStudent):
        arch = StudentArch.MLP
    else:
        raise TypeError(f"unknown student network {type(student.network).__name__}")
    normalizer = student.normalizer
    return {"arch": arch.value, "network_config": plain(student.network.config),
            "obs_clip": normalizer.clip if isinstance(normalizer, ObsNormalizer) else None,
            "state": {name: _compact(tensor) for name, tensor in _acting_state(student).items()},
            "digest": student_digest(student), "source": source}


def _compact(tensor: torch.Tensor) -> torch.Tensor:
    """A CPU copy of ``tensor``, as float16 when that loses nothing."""
    tensor = tensor.detach().cpu()
    if tensor.dtype == torch.float32:
        half = tensor.half()
        if torch.equal(half.float(), tensor):
            return half
    return tensor.clone()


def student_from_record(record: Mapping[str, Any], obs_layout, device: torch.device | str) -> DeployableStudent:
    """The frozen student of a :func:`student_record` (eval mode, ``requires_grad`` off).

    Raises:
        KeyError: if the record lacks a tensor the student acts with, or holds one it does not have.
        ValueError: if the rebuilt student's digest differs from the recorded one.
    """
    arch = StudentArch(record["arch"])
    config_type = CVAEConfig if arch == StudentArch.CVAE else MLPStudentConfig
    network_config = from_plain(config_type, record["network_config"])
    network = build_student_network(
        arch, teacher_obs_dim=obs_layout.teacher_size, student_obs_dim=obs_layout.student_size,
        proprio_dim=obs_layout.history_length * obs_layout.proprio_size, action_dim=obs_layout.joint_count,
        **({"cvae": network_config} if arch == StudentArch.CVAE else {"mlp": network_config}),
        generator=torch.Generator(), device=device)
    normalizer = None if record["obs_clip"] is None else ObsNormalizer(obs_layout.student_size,
                                                                       clip=record["obs_clip"], device=device)
    student = DeployableStudent(network, normalizer)
    missing, unexpected = student.load_state_dict(record["state"], strict=False)
    absent = set(missing) & set(_acting_state(student))
    if absent or unexpected:
        raise KeyError(f"student record: missing {sorted(absent)}, unexpected {list(unexpected)}")
    if student_digest(student) != record["digest"]:
        raise ValueError("the rebuilt student's weights differ from the recorded digest")
    return student.eval().requires_grad_(False)
