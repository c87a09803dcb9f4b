"""PPO with clipped surrogate and value losses, an entropy bonus and a KL-adaptive learning rate.

One iteration is :meth:`PPO.collect` (``steps_per_env`` env steps, returns by GAE, see :mod:`.storage`) then
:meth:`PPO.update` (``epoch_count`` passes over the rollout in ``mini_batch_count`` shuffled mini-batches). The
actor reads observation key ``actor_obs_key`` and the critic ``critic_obs_key``, each through its own running
normaliser. Per mini-batch, with ``m`` the valid samples of the mini-batch over all processes, ``rho =
exp(log pi(a|s) - log pi_old(a|s))`` and ``A`` the advantages (normalised over the valid samples of the rollout):

    L = (1 / |m|) · sum_m [ -min(rho · A, clip(rho, 1 - eps, 1 + eps) · A)
                            + c_v · max((V - R)², (V_old + clip(V - V_old, -eps_v, eps_v) - R)²)
                            - c_e · H(pi) ]

followed by gradient averaging over the processes, gradient-norm clipping (the critic's and the policy's parameters each
to their own norm) and an Adam step. With ``desired_kl`` set, the learning rate follows the mini-batch's mean
``KL(pi_old || pi)`` (averaged over the processes) before the step: divided by 1.5 above ``2 · desired_kl``, multiplied
by 1.5 below ``desired_kl / 2``, kept in ``[learning_rate_min, learning_rate_max]``.

Invalid transitions (``info["valid"]`` false) are excluded from every loss, count and statistic, and from the
normaliser; their stored inputs are replaced by neutral values before the forward pass, so whatever they hold (NaN
included) cannot reach a gradient through ``0 · NaN``. The normalisers are frozen during a rollout and folded forward
with its valid observations at the end of :meth:`PPO.update`, so the stored log-probabilities and values stay those of
the networks' actual inputs (the first rollout sees the empty normaliser: ``x / sqrt(1 + epsilon)``, clipped). Neither
the rollout loop nor the PPO epochs sync with the host: the learning rate is a tensor on the device, its schedule runs
there and the fused Adam step reads it there. :meth:`PPO.update` syncs once, at the end, for its statistics.

The update normalises (and gates) the rollout's actor and critic observations once, into buffers the mini-batches
gather from, instead of once per mini-batch and epoch: the normalisers are frozen until the epochs end, so the inputs
are the same bits. A rollout draws its exploration noise for all its steps at once.

On a CUDA device of a single process (``cuda_graph``) the work between the env's steps is replayed from CUDA graphs,
each captured once: per rollout step, the policy's (networks, sampling, storage) and the learner's side of the env's
outcome (time-out values, storage, episode sums); per mini-batch, the whole optimiser step (forward, backward,
clipping, KL schedule, Adam), its rows and count written into fixed buffers first. Each is tens to hundreds of small
kernels, whose launches would otherwise cost more than their GPU work. The first rollout and update run eagerly
(lazy initialisation; Adam creates its state); a rollout stage runs eagerly whenever the env's tensors it reads are
not where they were at its capture (the env contract is live views, which stay put); loading a state dict drops
the captured update. The graphs keep the matmul precision (TF32 or not) of their capture.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import nn

from unitracker.learn.distributed import DistributedContext
from unitracker.learn.models import gaussian_entropy, gaussian_kl, gaussian_log_prob
from unitracker.learn.normalizer import ObsNormalizer
from unitracker.learn.storage import EpisodeStatistics, RolloutStorage, mini_batch_order

__all__ = ["PPO", "PPOConfig", "Policy", "VecEnv"]

Obs = Mapping[str, torch.Tensor]


@dataclass(frozen=True)
class PPOConfig:
    """Rollout length, losses, optimiser and observation handling of PPO."""

    steps_per_env: int = 24
    """Control steps per env per rollout."""
    epoch_count: int = 5
    """Passes over each rollout."""
    mini_batch_count: int = 4
    """Mini-batches per pass (must divide ``steps_per_env · env_count``)."""
    gamma: float = 0.99
    """Discount per control step."""
    gae_lambda: float = 0.95
    """GAE trace decay."""
    clip_ratio: float = 0.2
    """Surrogate clip ``eps``: the probability ratio is clipped to ``[1 - eps, 1 + eps]``."""
    value_clip: float | None = 0.2
    """Value clip ``eps_v`` around the collection-time value; ``None``: plain squared error."""
    value_loss_coef: float = 1.0
    """Weight ``c_v`` of the value loss."""
    entropy_coef: float = 0.005
    """Weight ``c_e`` of the entropy bonus."""
    learning_rate: float = 1e-3
    """Initial Adam learning rate."""
    learning_rate_min: float = 1e-5
    """Lower bound of the adaptive learning rate."""
    learning_rate_max: float = 1e-2
    """Upper bound of the adaptive learning rate."""
    desired_kl: float | None = 0.01
    """Target mean KL per mini-batch of the adaptive learning rate; ``None``: fixed learning rate."""
    max_grad_norm: float = 1.0
    """Bound of the gradient L2 norm, applied to the policy's and the critic's parameters separately."""
    normalize_advantage: bool = True
    """Standardise the advantages over the rollout's valid samples (all processes) before the epochs."""
    normalize_obs: bool = True
    """Pass the actor and critic inputs through running normalisers."""
    obs_clip: float = 5.0
    """Bound of the normalised observations."""
    actor_obs_key: str = "teacher"
    """Observation key the actor reads."""
    critic_obs_key: str = "critic"
    """Observation key the critic reads."""
    seed: int = 0
    """Seed of the learner's generator (exploration noise, mini-batch order); rank ``r`` uses ``seed + r``."""
    cuda_graph: bool = True
    """Replay the rollout's per-step work and each mini-batch step from captured CUDA graphs (single-process runs on
    CUDA; eager otherwise)."""


class Policy(Protocol):
    """What PPO needs of a network (``ActorCritic`` is one; a residual policy may be another)."""

    actor_obs_dim: int
    critic_obs_dim: int
    action_dim: int

    def action_mean_std(self, actor_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Gaussian mean and std, each [N, action_dim], of normalised actor observations [N, actor_obs_dim]."""

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """Value [N] of normalised critic observations [N, critic_obs_dim]."""


class VecEnv(Protocol):
    """The env contract: tensors on the env's device, live views overwritten by the next step."""

    def step(self, actions: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor,
                                                   torch.Tensor, dict[str, Any]]:
        """``obs, reward [E], terminated [E], truncated [E], info`` with ``info["valid"]`` [E] bool and
        ``info["terminal_obs"]`` (pre-reset observations of the envs done this step)."""


_STAT_NAMES = ("loss_surrogate", "loss_value", "entropy", "kl", "clip_fraction")
# Sums over the env steps since the last update, then over the stored rollout.
_ROLLOUT_NAMES = (*EpisodeStatistics.NAMES, "transition_count", "stored_valid_count", "action_std_sum")


class PPO:
    """On-policy learner for one process of a data-parallel group.

    Attributes:
        actor_critic: The policy and value networks.
        config: PPO settings.
        env_count: Envs of this process.
        device: Device of the env tensors, networks and storage.
        distributed: This process's place in the data-parallel group.
        normalizers: Observation normaliser per key read (empty with ``normalize_obs`` off).
        storage: Rollout buffers.
        optimizer: Adam over the parameters of ``actor_critic``.
        generator: The learner's generator on ``device``.
        learning_rate: Current learning rate (a host copy of the device tensor the optimiser reads).
        update_count: Calls of :meth:`update` so far.
        episodes: Rewards and finished episodes since the last update.
    """

    name = "ppo"
    """Prefix of the learner's scalars (:class:`unitracker.learn.runner.Learner`)."""

    def __init__(self, actor_critic: nn.Module, env_count: int, config: PPOConfig = PPOConfig(), *,
                 device: torch.device | str, distributed: DistributedContext = DistributedContext()) -> None:
        """Set up storage, normalisers, optimiser and generator; parameters are broadcast from rank 0."""
        sample_count = config.steps_per_env * env_count
        if sample_count % config.mini_batch_count != 0:
            raise ValueError(f"mini_batch_count {config.mini_batch_count} does not divide the rollout's "
                             f"{sample_count} samples ({config.steps_per_env} steps x {env_count} envs)")
        obs_dims = {config.actor_obs_key: actor_critic.actor_obs_dim}
        if obs_dims.setdefault(config.critic_obs_key, actor_critic.critic_obs_dim) != actor_critic.critic_obs_dim:
            raise ValueError(f"actor and critic both read {config.critic_obs_key!r} but with different dims")
        self.actor_critic = actor_critic
        self.config = config
        self.env_count = env_count
        self.device = torch.device(device)
        self.distributed = distributed
        self.normalizers = nn.ModuleDict()
        if config.normalize_obs:
            for key, dim in obs_dims.items():
                self.normalizers[key] = ObsNormalizer(dim, clip=config.obs_clip, device=self.device)
        distributed.broadcast_module_(self.actor_critic)
        distributed.broadcast_module_(self.normalizers)
        self.storage = RolloutStorage(config.steps_per_env, env_count, obs_dims, actor_critic.action_dim,
                                      gamma=config.gamma, gae_lambda=config.gae_lambda, device=self.device)
        # A tensor learning rate (which Adam reads on the device only when fused) lets the KL schedule run without
        # a host round trip per mini-batch.
        self._graphed = config.cuda_graph and self.device.type == "cuda" and not distributed.is_distributed
        learning_rate = torch.tensor(config.learning_rate, dtype=torch.float32, device=self.device)
        self.optimizer = torch.optim.Adam(actor_critic.parameters(), lr=learning_rate, fused=True,
                                          capturable=self._graphed)
        self.generator = torch.Generator(device=self.device).manual_seed(distributed.seed(config.seed))
        self.update_count = 0
        # The update's fixed buffers: what a captured mini-batch step reads and accumulates into.
        self._inputs = {key: torch.zeros(sample_count, dim, device=self.device) for key, dim in obs_dims.items()}
        self._advantages = torch.zeros(sample_count, device=self.device)
        self._rows = torch.zeros(sample_count // config.mini_batch_count, dtype=torch.int64, device=self.device)
        self._count = torch.ones((), device=self.device)
        self._stat_sums = torch.zeros(len(_STAT_NAMES), device=self.device)
        self._grad_norm_sum = torch.zeros((), device=self.device)
        self._noise = torch.zeros(config.steps_per_env, env_count, actor_critic.action_dim, device=self.device)
        self._graph: torch.cuda.CUDAGraph | None = None
        self._rollout_graphs: dict[tuple[str, int], tuple] = {}
        self._capture_stream = torch.cuda.Stream(self.device) if self._graphed else None
        # The rollout's graphs share one memory pool: they replay in the order of their captures, never at once.
        self._rollout_pool = torch.cuda.graph_pool_handle() if self._graphed else None
        self.episodes = EpisodeStatistics(env_count, device=self.device)

    # Rollout ---------------------------------------------------------------------------------------------------

    def normalize(self, key: str, obs: torch.Tensor) -> torch.Tensor:
        """Observation ``obs`` [N, D] of key ``key`` as the networks read it."""
        return self.normalizers[key](obs) if key in self.normalizers else obs

    @torch.no_grad()
    def act(self, obs: Obs) -> torch.Tensor:
        """Sample actions [E, A] for ``obs`` and record the policy side of the step in the storage (the first step
        of a rollout draws the exploration noise of all its steps)."""
        if self.storage.step == 0:
            self._draw_noise()
        return self._act(obs)

    def _draw_noise(self) -> None:
        torch.randn(self._noise.shape, generator=self.generator, device=self.device, out=self._noise)

    def _act(self, obs: Obs) -> torch.Tensor:
        key_actor, key_critic = self.config.actor_obs_key, self.config.critic_obs_key
        mean, std = self.actor_critic.action_mean_std(self.normalize(key_actor, obs[key_actor]))
        actions = mean + std * self._noise[self.storage.step]
        values = self.actor_critic.value(self.normalize(key_critic, obs[key_critic]))
        self.storage.record_policy(obs, actions, mean, std, gaussian_log_prob(actions, mean, std), values)
        return actions

    @torch.no_grad()
    def act_inference(self, obs: Obs) -> torch.Tensor:
        """Deterministic actions (the policy mean) [E, A]; records nothing."""
        key = self.config.actor_obs_key
        return self.actor_critic.action_mean_std(self.normalize(key, obs[key]))[0]

    def evaluation_policies(self) -> dict[str, Callable[[Obs], torch.Tensor]]:
        """``{"eval": act_inference}``: what an evaluation of the run scores."""
        return {"eval": self.act_inference}

    @property
    def steps_per_env(self) -> int:
        return self.config.steps_per_env

    @torch.no_grad()
    def process_env_step(self, reward: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                         info: Mapping[str, Any]) -> None:
        """Record the env side of the step: rewards with time-out bootstrap, flags, episode statistics."""
        self._record_env(reward, terminated, truncated, info)
        self.storage.advance()

    def _record_env(self, reward: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                    info: Mapping[str, Any]) -> None:
        for name in ("valid", "terminal_obs"):
            if name not in info:
                raise KeyError(f"env info lacks {name!r}: the env contract requires info['valid'] [E] bool and "
                               f"info['terminal_obs'] (pre-reset observations, for time-out bootstrapping)")
        key = self.config.critic_obs_key
        valid = info["valid"]
        terminal_values = self.actor_critic.value(self.normalize(key, info["terminal_obs"][key]))
        self.storage.record_env(reward, terminated, truncated, valid, terminal_values)
        self.episodes.add(reward, terminated, truncated, valid)

    @torch.no_grad()
    def compute_returns(self, obs: Obs) -> None:
        """Fill advantages and returns, bootstrapping from ``obs``, the observation after the last step."""
        key = self.config.critic_obs_key
        self.storage.compute_returns(self.actor_critic.value(self.normalize(key, obs[key])))

    @torch.no_grad()
    def collect(self, env: VecEnv, obs: Obs, *, on_step: Callable[[dict], None] | None = None) -> Obs:
        """Run one rollout of ``steps_per_env`` steps from ``obs`` and compute its returns.

        Args:
            on_step: Called with each step's ``info`` (e.g. to tally reward terms and done reasons).

        Returns:
            The observation after the last step (the env's live views), to start the next rollout from.
        """
        self.storage.clear()
        self._draw_noise()
        for t in range(self.config.steps_per_env):
            actions = self._rollout_stage(("act", t), functools.partial(self._act, obs),
                                          [obs[key] for key in self.storage.obs])
            obs, reward, terminated, truncated, info = env.step(actions)
            read = [reward, terminated, truncated, info.get("valid"), info.get("terminal_obs", {}).get(
                self.config.critic_obs_key)]
            self._rollout_stage(("env", t), functools.partial(self._record_env, reward, terminated, truncated, info),
                                read)
            self.storage.advance()
            if on_step is not None:
                on_step(info)
        self.compute_returns(obs)
        return obs

    def _rollout_stage(self, key: tuple[str, int], stage: Callable[[], Any], reads: list) -> Any:
        """Run ``stage`` (one step's policy or env-side work, which must not sync), or replay its graph: captured at
        its first call after the first update, replayed while the env tensors in ``reads`` sit where they sat then."""
        if not self._graphed or self.update_count == 0 or any(not isinstance(x, torch.Tensor) for x in reads):
            return stage()
        addresses = tuple(x.data_ptr() for x in reads)
        if key not in self._rollout_graphs:
            # The first capture runs its stage once first (which only overwrites that stage's outputs).
            warm_up = stage if key == ("act", 0) else None
            self._rollout_graphs[key] = (addresses, *self._captured(stage, self._rollout_pool, warm_up))
        captured_at, graph, output = self._rollout_graphs[key]
        if captured_at != addresses:
            return stage()
        graph.replay()
        return output

    # Update ----------------------------------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        """PPO epochs over the collected rollout, then the normaliser update.

        Returns:
            Means over valid samples and mini-batches (all processes): ``loss_surrogate``, ``loss_value``,
            ``entropy``, ``kl``, ``clip_fraction`` (samples whose ratio left the clip range), ``grad_norm``
            (before clipping); ``learning_rate`` after the update; and over the rollout's valid transitions (all
            processes): ``reward_mean`` (before bootstrapping), ``invalid_fraction``, ``action_std_mean`` (at
            collection), ``episode_return_mean`` and ``episode_length_mean`` (undiscounted, of the valid episodes
            that ended during the rollouts since the last update; NaN if none).
        """
        cfg = self.config
        batch = self.storage.flat()
        valid = batch["valid"]
        with torch.no_grad():
            self._prepare_inputs(batch)
        order, counts = mini_batch_order(valid, cfg.epoch_count, cfg.mini_batch_count, generator=self.generator,
                                         reduce_sum=self.distributed.all_reduce_sum_)
        self._stat_sums.zero_()
        self._grad_norm_sum.zero_()
        if self._graphed and self._graph is None:
            self._capture(batch)
        step = functools.partial(self._mini_batch_step, batch) if self._graph is None else self._graph.replay
        for epoch in range(cfg.epoch_count):
            for batch_index in range(cfg.mini_batch_count):
                self._rows.copy_(order[epoch, batch_index])
                self._count.copy_(counts[epoch, batch_index])
                step()
        for key, normalizer in self.normalizers.items():
            normalizer.update(self.storage.obs[key], mask=self.storage.valid,
                              reduce_sum=self.distributed.all_reduce_sum_)
        self.update_count += 1
        return self._statistics(self._stat_sums, counts, self._grad_norm_sum, batch)

    def _prepare_inputs(self, batch: Mapping[str, torch.Tensor]) -> None:
        """Fill the update's buffers: the normalised observations (invalid rows as a zero observation normalised,
        so whatever they held cannot reach a gradient) and the advantages to use."""
        valid = batch["valid"].unsqueeze(-1)
        for key, inputs in self._inputs.items():
            inputs.copy_(self.normalize(key, torch.where(valid, batch[f"obs/{key}"], 0.0)))
        advantages = batch["advantages"]
        if self.config.normalize_advantage:
            advantages = self._normalized_advantages(advantages, batch["valid"])
        self._advantages.copy_(torch.where(batch["valid"], advantages, 0.0))

    def _mini_batch_step(self, batch: Mapping[str, torch.Tensor]) -> None:
        """One optimiser step on the mini-batch of rows :attr:`_rows` (valid over all processes: :attr:`_count`),
        its statistics added to :attr:`_stat_sums` and :attr:`_grad_norm_sum`. Syncs with nothing, so that it can
        be captured."""
        cfg = self.config
        loss, mini_sums = self._mini_batch_loss(batch, self._rows, self._count)
        if cfg.desired_kl is not None:
            kl_sum = mini_sums[_STAT_NAMES.index("kl")].clone()
            self.distributed.all_reduce_sum_(kl_sum)
            self._adapt_learning_rate(kl_sum / self._count)
        self.optimizer.zero_grad(set_to_none=False)
        loss.backward()
        self.distributed.all_reduce_gradients_(self.actor_critic.parameters())
        norms = [nn.utils.clip_grad_norm_(group, cfg.max_grad_norm) for group in self._gradient_groups]
        self._grad_norm_sum += torch.linalg.vector_norm(torch.stack(norms))
        self.optimizer.step()
        self._stat_sums += mini_sums

    def _capture(self, batch: Mapping[str, torch.Tensor]) -> None:
        """Capture :meth:`_mini_batch_step` as :attr:`_graph` (which does not run it); not while some parameter has
        no Adam state yet (its first step creates it, which a capture must not)."""
        if not all(p in self.optimizer.state for p in self.actor_critic.parameters() if p.requires_grad):
            return
        # The warm-up is a forward and backward, whose gradients the captured step zeroes.
        warm_up = lambda: self._mini_batch_loss(batch, self._rows, self._count)[0].backward()  # noqa: E731
        self._graph = self._captured(functools.partial(self._mini_batch_step, batch), None, warm_up)[0]

    def _captured(self, work: Callable[[], Any], pool: Any,
                  warm_up: Callable[[], Any] | None = None) -> tuple[torch.cuda.CUDAGraph, Any]:
        """``work`` captured as a CUDA graph (not run) on :attr:`_capture_stream` into memory pool ``pool`` (``None``:
        its own), and what it returned. ``warm_up`` runs on that stream first, after the work queued before on the
        current one (it sets cuBLAS up for the stream); the current stream then waits for both."""
        graph = torch.cuda.CUDAGraph()
        stream = self._capture_stream
        stream.wait_stream(torch.cuda.current_stream(self.device))
        if warm_up is not None:
            with torch.cuda.stream(stream):
                warm_up()
        with torch.cuda.graph(graph, pool=pool, stream=stream):
            output = work()
        torch.cuda.current_stream(self.device).wait_stream(stream)
        return graph, output

    @functools.cached_property
    def _gradient_groups(self) -> list[list[nn.Parameter]]:
        """The critic's parameters (names starting with ``critic``) and all others, clipped separately: on returns
        of hundreds the value gradient is thousands of times the policy's, and one global norm would shrink every
        policy step by that factor."""
        critic, actor = [], []
        for name, parameter in self.actor_critic.named_parameters():
            (critic if name.startswith("critic") else actor).append(parameter)
        return [group for group in (actor, critic) if group]

    def _mini_batch_loss(self, batch: Mapping[str, torch.Tensor], index: torch.Tensor,
                         count: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """This process's share of the mini-batch loss (gradients average to the global one) and its local sums.

        Args:
            batch: Flat rollout views, see :meth:`RolloutStorage.flat` (inputs and advantages are read from the
                buffers :meth:`_prepare_inputs` filled).
            index: Rows of the mini-batch, shape [B].
            count: Valid samples of the mini-batch over all processes, scalar.

        Returns:
            The loss, scaled by ``world_size / count``, and the sums over valid rows of ``_STAT_NAMES``, shape [5].
        """
        cfg = self.config
        mask = batch["valid"][index]

        def take(name: str, neutral: float = 0.0) -> torch.Tensor:
            # Gate every input: a NaN in a masked row would reach the weight gradients through 0 · NaN.
            rows = batch[name][index]
            return torch.where(mask.view(-1, *([1] * (rows.dim() - 1))), rows, neutral)

        mean, std = self.actor_critic.action_mean_std(self._inputs[cfg.actor_obs_key][index])
        log_probs = gaussian_log_prob(take("actions"), mean, std)
        # Gate before exp too: an overflowing ratio of a masked row would turn its zero gradient into NaN.
        ratio = torch.exp(torch.where(mask, log_probs - take("log_probs"), 0.0))
        advantage = self._advantages[index]
        surrogate = -torch.min(ratio * advantage, ratio.clamp(1.0 - cfg.clip_ratio, 1.0 + cfg.clip_ratio) * advantage)
        values = self.actor_critic.value(self._inputs[cfg.critic_obs_key][index])
        returns = take("returns")
        value_loss = (values - returns).square()
        if cfg.value_clip is not None:
            values_old = take("values")
            values_clipped = values_old + (values - values_old).clamp(-cfg.value_clip, cfg.value_clip)
            value_loss = torch.max(value_loss, (values_clipped - returns).square())
        entropy = gaussian_entropy(std)
        per_sample = surrogate + cfg.value_loss_coef * value_loss - cfg.entropy_coef * entropy
        loss = torch.where(mask, per_sample, 0.0).sum() * (self.distributed.world_size / count)
        with torch.no_grad():
            kl = gaussian_kl(take("action_mean"), take("action_std", 1.0), mean, std)
            clipped = ((ratio - 1.0).abs() > cfg.clip_ratio).float()
            terms = torch.stack([surrogate, value_loss, entropy, kl, clipped])
            mini_sums = torch.where(mask, terms, 0.0).sum(-1)
        return loss, mini_sums

    def _normalized_advantages(self, advantages: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """``(A - mean) / (std + 1e-8)`` over the valid samples of all processes (0 at invalid ones), shape [T·E]."""
        values = advantages.to(torch.float64)
        head = torch.stack([valid.sum().to(torch.float64), torch.where(valid, values, 0.0).sum()])
        self.distributed.all_reduce_sum_(head)
        mean = head[1] / head[0].clamp(min=1.0)
        square_sum = torch.where(valid, values - mean, 0.0).square().sum()
        self.distributed.all_reduce_sum_(square_sum)
        std = (square_sum / (head[0] - 1.0).clamp(min=1.0)).sqrt()
        return torch.where(valid, (values - mean) / (std + 1e-8), 0.0).to(advantages.dtype)

    @property
    def learning_rate(self) -> float:
        return float(self.optimizer.param_groups[0]["lr"])

    @learning_rate.setter
    def learning_rate(self, value: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"].fill_(value)

    def _adapt_learning_rate(self, kl: torch.Tensor | float) -> None:
        """The rsl_rl schedule, on the device: /1.5 above ``2 · desired_kl``, x1.5 below ``desired_kl / 2``, within
        the bounds."""
        cfg = self.config
        kl = torch.as_tensor(kl, dtype=torch.float32, device=self.device)
        for group in self.optimizer.param_groups:
            lr = group["lr"]
            lowered = (lr / 1.5).clamp(min=cfg.learning_rate_min)
            raised = (lr * 1.5).clamp(max=cfg.learning_rate_max)
            lr.copy_(torch.where(kl > 2.0 * cfg.desired_kl, lowered,
                                 torch.where((kl > 0.0) & (kl < 0.5 * cfg.desired_kl), raised, lr)))

    def _statistics(self, sums: torch.Tensor, counts: torch.Tensor, grad_norm_sum: torch.Tensor,
                    batch: Mapping[str, torch.Tensor]) -> dict[str, float]:
        """Reduce the update's and the rollout's sums over the processes and copy them to the host (one sync)."""
        valid = batch["valid"]
        std_sum = torch.where(valid.unsqueeze(-1), batch["action_std"], 0.0).sum(dtype=torch.float64)
        stored = torch.stack([torch.full((), float(valid.numel()), dtype=torch.float64, device=self.device),
                              valid.sum(dtype=torch.float64), std_sum / self.storage.action_dim])
        rollout = torch.cat([self.episodes.take(), stored])
        self.distributed.all_reduce_sum_(sums)
        self.distributed.all_reduce_sum_(rollout)
        means = sums.double() / counts.sum().double()
        learning_rate = self.optimizer.param_groups[0]["lr"].double().reshape(1)
        values = torch.cat([means, (grad_norm_sum.double() / counts.numel()).reshape(1), learning_rate,
                            rollout]).tolist()
        stats = dict(zip(_STAT_NAMES, values[:len(_STAT_NAMES)]))
        grad_norm_mean, learning_rate, *rollout_values = values[len(_STAT_NAMES):]
        totals = dict(zip(_ROLLOUT_NAMES, rollout_values))
        stats.update(grad_norm=grad_norm_mean, learning_rate=learning_rate,
                     **EpisodeStatistics.means(totals, valid_count=totals["stored_valid_count"],
                                               transition_count=totals["transition_count"]),
                     action_std_mean=totals["action_std_sum"] / max(totals["stored_valid_count"], 1.0))
        return stats

    # Checkpoint state ------------------------------------------------------------------------------------------

    def restart_episodes(self) -> None:
        """Forget the episodes in progress, whose envs have started afresh (a resume without the env state)."""
        self.episodes.restart()

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bitwise: networks, optimiser, normalisers, generator, schedule, episodes."""
        return {
            "actor_critic": self.actor_critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "normalizers": self.normalizers.state_dict(),
            "generator": self.generator.get_state(),
            "learning_rate": self.learning_rate,
            "update_count": self.update_count,
            "rollout_sums": self.episodes.sums.clone(),
            "episode_return": self.episodes.episode_return.clone(),
            "episode_length": self.episodes.episode_length.clone(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict` (tensors are moved to this learner's device); a captured mini-batch step,
        which read the optimiser's former tensors, is dropped and captured again at the next update."""
        self._graph = None
        self.actor_critic.load_state_dict(state["actor_critic"])
        self.optimizer.load_state_dict(_fused_adam_state(state["optimizer"], self.device, self._graphed))
        self.normalizers.load_state_dict(state["normalizers"])
        self.generator.set_state(state["generator"].cpu())
        self.learning_rate = float(state["learning_rate"])
        self.update_count = int(state["update_count"])
        self.episodes.load(state["rollout_sums"], state["episode_return"], state["episode_length"])


def _fused_adam_state(state: Mapping[str, Any], device: torch.device, capturable: bool) -> dict[str, Any]:
    """An Adam ``state_dict`` as this learner's fused optimiser loads it: checkpoints written before the learning
    rate moved to the device hold a float learning rate and a non-fused group, which would load as such; one
    written by a captured (or an eager) learner is loaded with this learner's ``capturable``."""
    groups = [dict(group, fused=True, foreach=None, capturable=capturable,
                   lr=torch.tensor(float(group["lr"]), dtype=torch.float32, device=device))
              for group in state["param_groups"]]
    return {"state": state["state"], "param_groups": groups}
