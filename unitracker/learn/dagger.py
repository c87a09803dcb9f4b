"""Online DAgger: the student acts in the env, the frozen teacher labels every visited state.

One iteration is :meth:`DAgger.collect` (``steps_per_env`` env steps) then :meth:`DAgger.update`
(``epoch_count`` passes over the rollout in ``mini_batch_count`` shuffled mini-batches, Adam, global gradient-norm
clipping). At every step the teacher's action ``a_T = teacher(obs)`` (e.g. ``PPO.act_inference``, which reads
``obs["teacher"]`` through the teacher's own normaliser) is stored with the oracle and deployable observations.
The env executes the student's action (:meth:`StudentNetwork.rollout_action`, by default the deployed one), except
that with teacher mixing each env, independently at each step, executes ``a_T`` instead with probability
``beta_k = teacher_mix_start · teacher_mix_decay^k`` in iteration ``k`` (per env and per step: the DAgger mixture
policy ``beta_k · pi_teacher + (1 - beta_k) · pi_student`` at every state).

Per mini-batch, with ``m`` its valid samples over all processes, ``A`` the action dimensions, ``mu`` the student's
action mean on the training path, ``mu_0`` its deployed action (:meth:`StudentNetwork.deploy`), ``beta`` the
network's ``kl_weight``, ``lambda`` its ``kl_free_nats`` and ``w`` its ``prior_action_weight``::

    L = (1 / |m|) · sum_m [ (||mu - a_T||² + beta · max(KL(encoder || prior), lambda) + w · ||mu_0 - a_T||²) / A
                            + (1 / A) · sum_a ( (a_T - sg(mu))² / (2 sigma_a²) + log sigma_a ) ]

The first term is the paper's ``L_action + beta · L_KL`` divided by ``A`` (so ``loss_action`` is the mean squared
error per action entry and ``beta`` keeps the paper's weight relative to the squared norm; the KL is summed over the
latent entries; with ``lambda = 0``, the default, the max is the KL itself, and the logged ``kl`` is always the
unclamped one; ``w = 0``, the default, drops the deployed-path term, which is not the paper's). The second fits the
state-independent action std ``sigma`` (``network.log_std``) by maximum likelihood around the *detached* mean
``sg(mu)``: it moves ``sigma`` only, so every other parameter sees exactly the first term; ``sigma`` ends as the
per-joint RMS distillation error (a diagnostic, and an exploration scale for a later PPO stage). The MLP student has
no KL.

Invalid transitions (``info["valid"]`` false for the step that followed an observation) are excluded from every
loss, count and statistic, and from the normalisers; their stored rows are zeroed when recorded, so whatever they
held (NaN included) cannot reach a gradient through ``0 · NaN``. The observation normalisers (oracle obs for the
encoder, deployable obs for the prior/decoder or MLP) belong to the learner: frozen during a rollout, folded forward
with the rollout's valid observations at the start of :meth:`DAgger.update`. With several processes the gradients
are averaged and every count, statistic and normaliser batch is summed over them (as in
:mod:`unitracker.learn.ppo`), so an update equals one over the union of the ranks' data.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from unitracker.learn.average import WeightAverage
from unitracker.learn.distributed import DistributedContext
from unitracker.learn.normalizer import ObsNormalizer
from unitracker.learn.ppo import VecEnv
from unitracker.learn.storage import DistillationStorage, EpisodeStatistics, mini_batch_order
from unitracker.learn.student import DeployableStudent

__all__ = ["DAgger", "DAggerConfig"]

Obs = Mapping[str, torch.Tensor]
Teacher = Callable[[Obs], torch.Tensor]
"""Maps the env's observation dict to the teacher's actions [E, A] (no gradient)."""


@dataclass(frozen=True)
class DAggerConfig:
    """Rollout length, teacher mixing, optimiser and observation handling of DAgger."""

    steps_per_env: int = 24
    """Control steps per env per rollout."""
    epoch_count: int = 5
    """Passes over each rollout."""
    mini_batch_count: int = 4
    """Mini-batches per pass (must divide ``steps_per_env · env_count``)."""
    learning_rate: float = 5e-4
    """Adam learning rate."""
    max_grad_norm: float = 1.0
    """Bound of the global gradient L2 norm."""
    teacher_mix_start: float = 0.0
    """``beta_0``: probability that an env's step executes the teacher's action (0: the student always acts)."""
    teacher_mix_decay: float = 0.95
    """Factor on the teacher-mixing probability per iteration."""
    normalize_obs: bool = True
    """Pass the student's inputs through running normalisers."""
    obs_clip: float = 5.0
    """Bound of the normalised observations."""
    teacher_obs_key: str = "teacher"
    """Observation key of the oracle observation (the CVAE encoder's input)."""
    student_obs_key: str = "student"
    """Observation key of the deployable observation."""
    seed: int = 0
    """Seed of the learner's generator (mixing draws, latent noise, mini-batch order); rank ``r`` uses ``seed + r``."""
    ema_decay: float = 0.0
    """Decay per iteration of a moving average of the network's weights kept beside them (0: none; see
    :mod:`unitracker.learn.average`). It never acts in training; ``DAgger.ema_deployed`` and ``train/ship.py --ema``
    deploy it."""


_BASE_STAT_NAMES = ("loss", "loss_action", "kl")
# Sums over the env steps since the last update, then over the stored rollout.
_ROLLOUT_NAMES = (*EpisodeStatistics.NAMES, "transition_count", "stored_valid", "error_sum", "mixed_count")


class DAgger:
    """Online distillation learner for one process of a data-parallel group.

    Attributes:
        network: The student (:class:`unitracker.learn.student.StudentNetwork`).
        teacher: The frozen teacher, observation dict -> actions [E, A].
        config: DAgger settings.
        env_count: Envs of this process.
        device: Device of the env tensors, networks and storage.
        distributed: This process's place in the data-parallel group.
        normalizers: Observation normaliser per key the student reads (empty with ``normalize_obs`` off).
        storage: Rollout buffers.
        optimizer: Adam over the parameters of ``network``.
        generator: The learner's generator on ``device``.
        update_count: Calls of :meth:`update` so far (the iteration ``k`` of the mixing schedule).
        ema: With ``ema_decay`` set, the moving average of the network's weights, else ``None``. Its ``count`` is
            the updates averaged (fewer than :attr:`update_count` when it was switched on at a resume).
        episodes: Rewards and finished episodes since the last update.
    """

    name = "dagger"
    """Prefix of the learner's scalars (:class:`unitracker.learn.runner.Learner`)."""

    def __init__(self, network: nn.Module, teacher: Teacher, env_count: int, config: DAggerConfig = DAggerConfig(),
                 *, device: torch.device | str, distributed: DistributedContext = DistributedContext()) -> None:
        """Set up storage, normalisers, optimiser and generator; parameters are broadcast from rank 0."""
        sample_count = config.steps_per_env * env_count
        if sample_count % config.mini_batch_count != 0:
            raise ValueError(f"mini_batch_count {config.mini_batch_count} does not divide the rollout's "
                             f"{sample_count} samples ({config.steps_per_env} steps x {env_count} envs)")
        if not 0.0 <= config.teacher_mix_start <= 1.0:
            raise ValueError(f"teacher_mix_start must be a probability, got {config.teacher_mix_start}")
        if not 0.0 <= config.ema_decay < 1.0:
            raise ValueError(f"ema_decay must lie in [0, 1), got {config.ema_decay}")
        self.network = network
        self.teacher = teacher
        self.config = config
        self.env_count = env_count
        self.device = torch.device(device)
        self.distributed = distributed
        obs_dims = {config.student_obs_key: network.student_obs_dim}
        if network.reads_teacher_obs:
            obs_dims[config.teacher_obs_key] = network.teacher_obs_dim
        self.normalizers = nn.ModuleDict()
        if config.normalize_obs:
            for key, dim in obs_dims.items():
                self.normalizers[key] = ObsNormalizer(dim, clip=config.obs_clip, device=self.device)
        distributed.broadcast_module_(self.network)
        distributed.broadcast_module_(self.normalizers)
        self.storage = DistillationStorage(config.steps_per_env, env_count, obs_dims, network.action_dim,
                                           device=self.device)
        self.optimizer = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
        self.generator = torch.Generator(device=self.device).manual_seed(distributed.seed(config.seed))
        self.update_count = 0
        self.ema = WeightAverage(network, config.ema_decay) if config.ema_decay > 0.0 else None
        self.episodes = EpisodeStatistics(env_count, device=self.device)

    # Rollout ---------------------------------------------------------------------------------------------------

    @property
    def teacher_mix(self) -> float:
        """``beta_k``: probability that a step of this iteration executes the teacher's action."""
        return self.config.teacher_mix_start * self.config.teacher_mix_decay ** self.update_count

    def normalize(self, key: str, obs: torch.Tensor) -> torch.Tensor:
        """Observation ``obs`` [N, D] of key ``key`` as the student reads it."""
        return self.normalizers[key](obs) if key in self.normalizers else obs

    def _inputs(self, obs: Obs) -> tuple[torch.Tensor | None, torch.Tensor]:
        cfg = self.config
        teacher_obs = self.normalize(cfg.teacher_obs_key, obs[cfg.teacher_obs_key]) \
            if self.network.reads_teacher_obs else None
        return teacher_obs, self.normalize(cfg.student_obs_key, obs[cfg.student_obs_key])

    @torch.no_grad()
    def act(self, obs: Obs) -> torch.Tensor:
        """The actions [E, A] to execute for ``obs``; records the teacher's labels and the observations."""
        teacher_actions = self.teacher(obs)
        student_actions = self.network.rollout_action(*self._inputs(obs), generator=self.generator)
        mix = self.teacher_mix
        if mix > 0.0:
            mixed = torch.rand(self.env_count, generator=self.generator, device=self.device) < mix
            actions = torch.where(mixed.unsqueeze(-1), teacher_actions, student_actions)
        else:
            mixed = torch.zeros(self.env_count, dtype=torch.bool, device=self.device)
            actions = student_actions
        self.storage.record_policy(obs, teacher_actions, student_actions, mixed)
        return actions

    @torch.no_grad()
    def act_inference(self, obs: Obs) -> torch.Tensor:
        """The deployed student's actions [E, A]: deployable observation only, prior mean; records nothing."""
        key = self.config.student_obs_key
        return self.network.deploy(self.normalize(key, obs[key]))

    def evaluation_policies(self) -> dict[str, Callable[[Obs], torch.Tensor]]:
        """What an evaluation of the run scores: the deployed student (``eval``) and, if one is kept, the moving
        average of its weights (``eval_ema``, a copy taken now)."""
        policies = {"eval": self.act_inference}
        if self.ema is not None:
            averaged, key = self.ema_deployed(), self.config.student_obs_key
            policies["eval_ema"] = lambda obs: averaged(obs[key])
        return policies

    @property
    def steps_per_env(self) -> int:
        return self.config.steps_per_env

    def deployed(self) -> DeployableStudent:
        """The deployable student (normaliser + network), sharing this learner's modules."""
        return DeployableStudent(self.network, self._student_normalizer())

    def ema_deployed(self) -> DeployableStudent:
        """The deployable student with the moving average's weights: a copy of the network (frozen at the call) and
        this learner's normaliser (shared)."""
        if self.ema is None:
            raise RuntimeError("this learner keeps no moving average (DAggerConfig.ema_decay is 0)")
        return DeployableStudent(self.ema.averaged_copy(self.network), self._student_normalizer())

    def _student_normalizer(self) -> ObsNormalizer | None:
        key = self.config.student_obs_key
        return self.normalizers[key] if key in self.normalizers else None

    @torch.no_grad()
    def process_env_step(self, reward: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                         info: Mapping[str, Any]) -> None:
        """Record the env side of the step: validity, episode statistics."""
        if "valid" not in info:
            raise KeyError("env info lacks 'valid': the env contract requires info['valid'] [E] bool")
        valid = info["valid"]
        self.storage.record_env(valid)
        self.episodes.add(reward, terminated, truncated, valid)

    def collect(self, env: VecEnv, obs: Obs, *, on_step: Callable[[dict], None] | None = None) -> Obs:
        """Run one rollout of ``steps_per_env`` steps from ``obs``; returns the observation after the last step.

        Args:
            on_step: Called with each step's ``info`` (e.g. to tally reward terms and done reasons).
        """
        self.storage.clear()
        for _ in range(self.config.steps_per_env):
            obs, reward, terminated, truncated, info = env.step(self.act(obs))
            self.process_env_step(reward, terminated, truncated, info)
            if on_step is not None:
                on_step(info)
        return obs

    # Update ----------------------------------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        """Fold the rollout into the normalisers, then the epochs of mini-batch updates.

        Returns:
            Means over valid samples and mini-batches (all processes): ``loss`` (the first term of the module
            docstring's ``L``), ``loss_action`` (squared error per action entry), ``kl`` (summed over the latent),
            the network's diagnostics (CVAE: ``prior_std``, ``posterior_std``, ``residual_rms``), ``grad_norm``
            (before clipping); over the rollout's valid samples: ``rollout_action_error`` (squared error per action
            entry of the student's rollout actions against the teacher's), ``teacher_step_fraction`` (steps that
            executed the teacher's action); ``teacher_mix`` (``beta_k`` of the rollout), ``action_std_mean``
            (``sigma`` after the update), ``reward_mean``, ``invalid_fraction``, ``episode_return_mean`` and
            ``episode_length_mean`` (valid episodes that ended since the last update; NaN if none).
        """
        cfg = self.config
        if self.storage.step != self.storage.step_count:
            raise RuntimeError(f"update needs a full rollout, have {self.storage.step} of {self.storage.step_count}")
        batch = self.storage.flat()
        valid = batch["valid"]
        for key, normalizer in self.normalizers.items():
            normalizer.update(batch[f"obs/{key}"], mask=valid, reduce_sum=self.distributed.all_reduce_sum_)
        teacher_mix = self.teacher_mix
        order, counts = mini_batch_order(valid, cfg.epoch_count, cfg.mini_batch_count, generator=self.generator,
                                         reduce_sum=self.distributed.all_reduce_sum_)
        params = list(self.network.parameters())
        sums, term_names = None, ()
        grad_norm_sum = torch.zeros((), device=self.device)
        for epoch in range(cfg.epoch_count):
            for batch_index in range(cfg.mini_batch_count):
                loss, mini_sums, term_names = self._mini_batch_loss(batch, order[epoch, batch_index],
                                                                    counts[epoch, batch_index], self.generator)
                self.optimizer.zero_grad(set_to_none=False)
                loss.backward()
                self.distributed.all_reduce_gradients_(params)
                grad_norm_sum += nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()
                sums = mini_sums if sums is None else sums + mini_sums
        self.update_count += 1
        if self.ema is not None:
            self.ema.update(self.network)
        return self._statistics(sums, counts, grad_norm_sum, batch, (*_BASE_STAT_NAMES, *term_names), teacher_mix)

    @torch.no_grad()
    def evaluate(self, batch: Mapping[str, torch.Tensor], *, seed: int = 0) -> dict[str, float]:
        """The loss terms on a stored batch without training (e.g. a held-out rollout), this process's data only.

        Args:
            batch: A :meth:`DistillationStorage.flat` of a full rollout (clone it: the next collection overwrites
                the storage).
            seed: Seed of the latent noise (a generator of its own: the learner's is not advanced).

        Returns:
            Means over the valid samples of ``loss``, ``loss_action``, ``kl`` and the network's diagnostics.
        """
        index = torch.arange(batch["valid"].numel(), device=self.device)
        count = batch["valid"].sum(dtype=torch.float32).clamp(min=1.0)
        generator = torch.Generator(device=self.device).manual_seed(seed)
        _, sums, names = self._mini_batch_loss(batch, index, count, generator)
        return dict(zip((*_BASE_STAT_NAMES, *names), (sums.double() / count.double()).tolist()))

    def _mini_batch_loss(self, batch: Mapping[str, torch.Tensor], index: torch.Tensor, count: torch.Tensor,
                         generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, tuple[str, ...]]:
        """This process's share of the mini-batch loss (gradients average to the global one) and its local sums.

        Args:
            batch: Flat rollout views, see :meth:`DistillationStorage.flat`.
            index: Rows of the mini-batch, shape [B].
            count: Valid samples of the mini-batch over all processes, scalar.
            generator: Source of the latent noise.

        Returns:
            The loss scaled by ``world_size / count``; the sums over valid rows of ``loss``, ``loss_action``,
            ``kl`` and the network's diagnostics, shape [3 + terms]; the diagnostics' names.
        """
        cfg = self.config
        mask = batch["valid"][index]

        def take(name: str) -> torch.Tensor:
            # Gate every input: a NaN in a masked row would reach the weight gradients through 0 · NaN.
            return torch.where(mask.unsqueeze(-1), batch[name][index], 0.0)

        teacher_obs = None
        if self.network.reads_teacher_obs:
            teacher_obs = self.normalize(cfg.teacher_obs_key, take(f"obs/{cfg.teacher_obs_key}"))
        student_obs = self.normalize(cfg.student_obs_key, take(f"obs/{cfg.student_obs_key}"))
        target = take("teacher_actions")
        mean, kl, terms, deployed = self.network.distill(teacher_obs, student_obs, generator=generator)
        action_dim = mean.shape[-1]
        kl_term = kl.clamp(min=self.network.kl_free_nats)
        summed = (mean - target).square().sum(-1) + self.network.kl_weight * kl_term
        if deployed is not None:
            summed = summed + self.network.prior_action_weight * (deployed - target).square().sum(-1)
        objective = summed / action_dim
        log_std = self.network.log_std
        std_fit = (0.5 * ((target - mean.detach()) * torch.exp(-log_std)).square() + log_std).mean(-1)
        loss = torch.where(mask, objective + std_fit, 0.0).sum() * (self.distributed.world_size / count)
        with torch.no_grad():
            rows = torch.stack([objective, (mean - target).square().mean(-1), kl, *terms.values()])
            mini_sums = torch.where(mask, rows, 0.0).sum(-1)
        return loss, mini_sums, tuple(terms)

    def _statistics(self, sums: torch.Tensor, counts: torch.Tensor, grad_norm_sum: torch.Tensor,
                    batch: Mapping[str, torch.Tensor], names: tuple[str, ...], teacher_mix: float) -> dict[str, float]:
        """Reduce the update's and the rollout's sums over the processes and copy them to the host (one sync)."""
        valid = batch["valid"]
        error = (batch["student_actions"] - batch["teacher_actions"]).square().mean(-1)
        stored = torch.stack([torch.full((), float(valid.numel()), dtype=torch.float64, device=self.device),
                              valid.sum(dtype=torch.float64), torch.where(valid, error, 0.0).sum(dtype=torch.float64),
                              (batch["mixed"] & valid).sum(dtype=torch.float64)])
        rollout = torch.cat([self.episodes.take(), stored])
        self.distributed.all_reduce_sum_(sums)
        self.distributed.all_reduce_sum_(rollout)
        means = sums.double() / counts.sum().double()
        values = torch.cat([means, (grad_norm_sum.double() / counts.numel()).reshape(1), rollout,
                            self.network.log_std.detach().exp().mean().double().reshape(1)]).tolist()
        stats = dict(zip(names, values[:len(names)]))
        grad_norm, *rollout_values, action_std = values[len(names):]
        totals = dict(zip(_ROLLOUT_NAMES, rollout_values))
        stored_valid = max(totals["stored_valid"], 1.0)
        stats.update(grad_norm=grad_norm, rollout_action_error=totals["error_sum"] / stored_valid,
                     teacher_step_fraction=totals["mixed_count"] / stored_valid, teacher_mix=teacher_mix,
                     action_std_mean=action_std, **EpisodeStatistics.means(
                         totals, valid_count=totals["valid_count"], transition_count=totals["transition_count"]))
        return stats

    # Checkpoint state ------------------------------------------------------------------------------------------

    def restart_episodes(self) -> None:
        """Forget the episodes in progress, whose envs have started afresh (a resume without the env state)."""
        self.episodes.restart()

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bitwise: network, optimiser, normalisers, generator, schedule, episodes, and
        the moving average if one is kept (``ema``: ``weights``, ``count``, ``decay``)."""
        state = {
            "network": self.network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "normalizers": self.normalizers.state_dict(),
            "generator": self.generator.get_state(),
            "update_count": self.update_count,
            "step_sums": self.episodes.sums.clone(),
            "episode_return": self.episodes.episode_return.clone(),
            "episode_length": self.episodes.episode_length.clone(),
        }
        if self.ema is not None:
            state["ema"] = self.ema.state_dict()
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict` (tensors are moved to this learner's device). A moving average in ``state``
        is restored if this learner keeps one (whatever its decay, which is this learner's); one this learner keeps
        and ``state`` lacks starts over from the loaded weights at the next update."""
        self.network.load_state_dict(state["network"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.normalizers.load_state_dict(state["normalizers"])
        self.generator.set_state(state["generator"].cpu())
        self.update_count = int(state["update_count"])
        self.episodes.load(state["step_sums"], state["episode_return"], state["episode_length"])
        if self.ema is not None:
            self.ema.load_state_dict(state.get("ema"), self.network)
