"""What the learners share of a rollout: preallocated storage (PPO's with time-out bootstrapping and GAE(lambda),
DAgger's with the teacher's labels), episode statistics and the mini-batch order.

One rollout is ``step_count`` control steps of ``env_count`` envs. Step ``t`` holds the observation the policy saw,
its action, log-probability, value and Gaussian parameters, then the env's reward, ``terminated`` (a failure),
``truncated`` (a time-out) and ``valid`` flags of the transition that followed. Observations are copied in: the env's
tensors are live views that the next step overwrites.

Returns, for a transition ``t`` of one env (``V_t`` its stored value, ``V_T`` the value of the observation after
the last step):

* time-out bootstrapping: ``r_t ← r_t + gamma · V(terminal_obs_t)`` when ``truncated_t and not terminated_t``
  (``V(terminal_obs_t)`` is the value of the pre-reset observation, passed in by the learner);
* ``done_t = terminated_t or truncated_t or not valid_t`` cuts the trace (an invalid env is reset alone);
* ``delta_t = r_t + gamma · (1 - done_t) · V_{t+1} - V_t``,
  ``A_t = delta_t + gamma · lambda · (1 - done_t) · A_{t+1}``;
* ``R_t = A_t + V_t`` (the value target).

An invalid transition (non-finite state, capacity overflow) has ``A_t = 0`` and ``R_t = 0``; its observations,
actions, Gaussian parameters, log-probability, reward and (after :meth:`RolloutStorage.compute_returns`) value are
zeroed (the std set to 1), so no NaN reaches a loss or its gradient; the
learner also masks it out of every loss and statistic. All gating is ``torch.where``, so NaN in a masked entry never
leaks into another one, and nothing here syncs with the host.

:class:`EpisodeStatistics` sums rewards and finished episodes over the env steps between two updates, and
:func:`mini_batch_order` draws the shuffled mini-batches of an update; PPO and DAgger use both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import torch

__all__ = ["DistillationStorage", "EpisodeStatistics", "RolloutStorage", "mini_batch_order"]


class RolloutStorage:
    """Rollout buffers of shape [step_count, env_count, ...] on one device.

    Attributes:
        step_count: Control steps per rollout (T).
        env_count: Envs of this process (E).
        action_dim: Action dimensions (A).
        gamma: Discount per control step.
        gae_lambda: GAE trace decay.
        device: Device of every buffer.
        obs: Observations the policy saw, one buffer per key, shape [T, E, D_key].
        actions: Actions taken, shape [T, E, A].
        action_mean: Policy mean at collection, shape [T, E, A].
        action_std: Policy std at collection, shape [T, E, A].
        log_probs: Log-probability of the action at collection, shape [T, E].
        values: Value of the observation at collection, shape [T, E].
        rewards: Rewards, time-out bootstrap included, shape [T, E].
        terminated: Failure terminations, bool, shape [T, E].
        truncated: Time-outs, bool, shape [T, E].
        valid: Transitions fit for learning, bool, shape [T, E].
        advantages: GAE advantages (after :meth:`compute_returns`), shape [T, E].
        returns: Value targets (after :meth:`compute_returns`), shape [T, E].
        step: Steps recorded so far in this rollout.
    """

    def __init__(self, step_count: int, env_count: int, obs_dims: Mapping[str, int], action_dim: int, *,
                 gamma: float, gae_lambda: float, device: torch.device | str) -> None:
        """Allocate every buffer once.

        Args:
            step_count: Control steps per rollout.
            env_count: Envs of this process.
            obs_dims: Features of each stored observation key.
            action_dim: Action dimensions.
            gamma: Discount per control step, in [0, 1].
            gae_lambda: GAE trace decay, in [0, 1].
            device: Device of the buffers (the env's).
        """
        if step_count < 1 or env_count < 1:
            raise ValueError(f"step_count and env_count must be positive, got {step_count} and {env_count}")
        self.step_count = step_count
        self.env_count = env_count
        self.action_dim = action_dim
        self.gamma = gamma
        self.gae_lambda = gae_lambda
        self.device = torch.device(device)
        shape = (step_count, env_count)

        def zeros(*tail: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros(*shape, *tail, dtype=dtype, device=self.device)

        self.obs = {key: zeros(dim) for key, dim in obs_dims.items()}
        self.actions = zeros(action_dim)
        self.action_mean = zeros(action_dim)
        self.action_std = zeros(action_dim)
        self.log_probs = zeros()
        self.values = zeros()
        self.rewards = zeros()
        self.terminated = zeros(dtype=torch.bool)
        self.truncated = zeros(dtype=torch.bool)
        self.valid = zeros(dtype=torch.bool)
        self.advantages = zeros()
        self.returns = zeros()
        self.step = 0

    @property
    def is_full(self) -> bool:
        """Whether all ``step_count`` steps of this rollout are recorded."""
        return self.step == self.step_count

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not reallocated)."""
        self.step = 0

    def record_policy(self, obs: Mapping[str, torch.Tensor], actions: torch.Tensor, action_mean: torch.Tensor,
                      action_std: torch.Tensor, log_probs: torch.Tensor, values: torch.Tensor) -> None:
        """Copy the policy side of step :attr:`step` in (before the env steps and overwrites ``obs``).

        Args:
            obs: Raw observations by key, each shape [E, D_key] (only the stored keys are read).
            actions: Actions, shape [E, A].
            action_mean: Policy mean, shape [E, A].
            action_std: Policy std, shape [E, A] (or broadcastable to it).
            log_probs: Log-probability of ``actions``, shape [E].
            values: Value of ``obs``, shape [E].
        """
        if self.is_full:
            raise RuntimeError(f"rollout storage is full ({self.step_count} steps); call clear() first")
        t = self.step
        for key, buffer in self.obs.items():
            buffer[t].copy_(obs[key])
        self.actions[t].copy_(actions)
        self.action_mean[t].copy_(action_mean)
        self.action_std[t].copy_(action_std)
        self.log_probs[t].copy_(log_probs)
        self.values[t].copy_(values)

    def record_env(self, rewards: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                   valid: torch.Tensor, terminal_values: torch.Tensor | None) -> None:
        """Complete step :attr:`step` with the env's outcome (:meth:`advance` moves on to the next).

        Args:
            rewards: Rewards, shape [E].
            terminated: Failure terminations, bool, shape [E].
            truncated: Time-outs, bool, shape [E].
            valid: Transitions fit for learning, bool, shape [E].
            terminal_values: ``V(terminal_obs)`` for every env, shape [E] (entries of envs that did not time out
                are ignored, NaN included); ``None``: no time-out bootstrapping.
        """
        t = self.step
        self.terminated[t].copy_(terminated)
        self.truncated[t].copy_(truncated)
        self.valid[t].copy_(valid)
        invalid = ~self.valid[t]
        reward = rewards
        if terminal_values is not None:
            bootstrap = self.truncated[t] & ~self.terminated[t]
            reward = torch.where(bootstrap, reward + self.gamma * terminal_values, reward)
        self.rewards[t].copy_(torch.where(invalid, 0.0, reward))
        column = invalid.unsqueeze(-1)
        for buffer in self.obs.values():
            buffer[t].masked_fill_(column, 0.0)
        for buffer in (self.actions, self.action_mean):
            buffer[t].masked_fill_(column, 0.0)
        self.action_std[t].masked_fill_(column, 1.0)
        self.log_probs[t].masked_fill_(invalid, 0.0)

    def advance(self) -> None:
        """Move on to the next step, the current one recorded (a separate call: recording syncs with nothing and
        may be replayed from a captured graph, which this host-side counter is not)."""
        if self.is_full:
            raise RuntimeError(f"rollout storage is full ({self.step_count} steps)")
        self.step += 1

    @torch.no_grad()
    def compute_returns(self, last_values: torch.Tensor) -> None:
        """Fill :attr:`advantages` and :attr:`returns` by GAE(lambda) over the full rollout.

        Args:
            last_values: Value of the observation after the last step, shape [E].
        """
        if not self.is_full:
            raise RuntimeError(f"compute_returns needs a full rollout, have {self.step} of {self.step_count} steps")
        done = self.terminated | self.truncated | ~self.valid
        advantage = torch.zeros_like(last_values)
        next_values = last_values
        for t in reversed(range(self.step_count)):
            carry = ~done[t]
            delta = self.rewards[t] + self.gamma * torch.where(carry, next_values, 0.0) - self.values[t]
            advantage = delta + self.gamma * self.gae_lambda * torch.where(carry, advantage, 0.0)
            advantage = torch.where(self.valid[t], advantage, 0.0)
            self.advantages[t].copy_(advantage)
            next_values = self.values[t]
        # V_t of an invalid step was needed above (it bootstraps step t - 1); from here on it is only an old value
        # of a masked sample, and a NaN there would reach the value-loss gradient through 0 · NaN.
        self.values.masked_fill_(~self.valid, 0.0)
        self.returns.copy_(self.advantages + self.values)

    def flat(self) -> dict[str, torch.Tensor]:
        """Views of every buffer with steps and envs merged: shape [T·E, ...] (row ``t · E + e``).

        Keys: ``obs/<key>`` for each observation key, then the attribute names above.
        """
        names = ("actions", "action_mean", "action_std", "log_probs", "values", "rewards", "terminated", "truncated",
                 "valid", "advantages", "returns")
        views = {f"obs/{key}": buffer.flatten(0, 1) for key, buffer in self.obs.items()}
        views.update({name: getattr(self, name).flatten(0, 1) for name in names})
        return views


class DistillationStorage:
    """Rollout buffers of shape [step_count, env_count, ...]: observations, teacher and student actions, flags.

    Attributes:
        step_count: Control steps per rollout (T).
        env_count: Envs of this process (E).
        obs: Observations by key, each [T, E, D_key] (copied in: the env's tensors are live views).
        teacher_actions: The teacher's labels, [T, E, A].
        student_actions: The student's rollout actions, [T, E, A].
        mixed: Steps that executed the teacher's action, bool [T, E].
        valid: Samples fit for learning, bool [T, E].
        step: Steps recorded so far in this rollout.
    """

    def __init__(self, step_count: int, env_count: int, obs_dims: Mapping[str, int], action_dim: int, *,
                 device: torch.device | str) -> None:
        if step_count < 1 or env_count < 1:
            raise ValueError(f"step_count and env_count must be positive, got {step_count} and {env_count}")
        self.step_count = step_count
        self.env_count = env_count
        shape = (step_count, env_count)
        self.obs = {key: torch.zeros(*shape, dim, device=device) for key, dim in obs_dims.items()}
        self.teacher_actions = torch.zeros(*shape, action_dim, device=device)
        self.student_actions = torch.zeros(*shape, action_dim, device=device)
        self.mixed = torch.zeros(shape, dtype=torch.bool, device=device)
        self.valid = torch.zeros(shape, dtype=torch.bool, device=device)
        self.step = 0

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not reallocated)."""
        self.step = 0

    def record_policy(self, obs: Mapping[str, torch.Tensor], teacher_actions: torch.Tensor,
                      student_actions: torch.Tensor, mixed: torch.Tensor) -> None:
        """Copy step :attr:`step`'s observations [E, D_key] (stored keys only) and actions [E, A] in."""
        if self.step == self.step_count:
            raise RuntimeError(f"distillation storage is full ({self.step_count} steps); call clear() first")
        t = self.step
        for key, buffer in self.obs.items():
            buffer[t].copy_(obs[key])
        self.teacher_actions[t].copy_(teacher_actions)
        self.student_actions[t].copy_(student_actions)
        self.mixed[t].copy_(mixed)

    def record_env(self, valid: torch.Tensor) -> None:
        """Complete step :attr:`step` with the validity [E] of the transition that followed, zero the invalid rows,
        and advance."""
        t = self.step
        self.valid[t].copy_(valid)
        column = ~self.valid[t].unsqueeze(-1)
        for buffer in (*self.obs.values(), self.teacher_actions, self.student_actions):
            buffer[t].masked_fill_(column, 0.0)
        self.step += 1

    def flat(self) -> dict[str, torch.Tensor]:
        """Views with steps and envs merged, shape [T·E, ...]: ``obs/<key>``, ``teacher_actions``,
        ``student_actions``, ``mixed``, ``valid``."""
        views = {f"obs/{key}": buffer.flatten(0, 1) for key, buffer in self.obs.items()}
        views.update({name: getattr(self, name).flatten(0, 1)
                      for name in ("teacher_actions", "student_actions", "mixed", "valid")})
        return views


class EpisodeStatistics:
    """Rewards and finished episodes of one process's envs, summed over the env steps since the last :meth:`take`.

    An invalid transition adds nothing and restarts its env's episode (the env is reset alone). Nothing syncs with
    the host, so :meth:`add` may be captured in a CUDA graph; the buffers are updated in place.

    Attributes:
        sums: ``NAMES`` summed over the steps since the last :meth:`take`, float64, shape [5].
        episode_return: Undiscounted return of each env's episode so far, float64, shape [E].
        episode_length: Control steps of each env's episode so far, float64, shape [E].
    """

    NAMES = ("reward_sum", "valid_count", "episode_return_sum", "episode_length_sum", "episode_count")
    """The sums: rewards of valid transitions, valid transitions, returns and lengths of the valid episodes that
    ended, and their count."""

    def __init__(self, env_count: int, *, device: torch.device | str) -> None:
        self.sums = torch.zeros(len(self.NAMES), dtype=torch.float64, device=device)
        self.episode_return = torch.zeros(env_count, dtype=torch.float64, device=device)
        self.episode_length = torch.zeros(env_count, dtype=torch.float64, device=device)

    def add(self, reward: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
            valid: torch.Tensor) -> None:
        """Count one env step: reward [E], ``terminated``, ``truncated`` and ``valid`` flags [E] bool."""
        reward = torch.where(valid, reward, 0.0).to(torch.float64)
        ended = (terminated | truncated) & valid
        self.episode_return.add_(reward)
        self.episode_length.add_(1.0)
        step_sums = [reward.sum(), valid.sum(dtype=torch.float64), torch.where(ended, self.episode_return, 0.0).sum(),
                     torch.where(ended, self.episode_length, 0.0).sum(), ended.sum(dtype=torch.float64)]
        self.sums.add_(torch.stack(step_sums))
        restart = ended | ~valid
        self.episode_return.masked_fill_(restart, 0.0)
        self.episode_length.masked_fill_(restart, 0.0)

    def take(self) -> torch.Tensor:
        """A copy of :attr:`sums` (on the device), which start afresh."""
        sums = self.sums.clone()
        self.sums.zero_()
        return sums

    def restart(self) -> None:
        """Forget the episodes in progress, whose envs have started afresh (a resume without the env state): their
        returns and lengths would otherwise run on into the new episodes' statistics."""
        self.episode_return.zero_()
        self.episode_length.zero_()

    def load(self, sums: torch.Tensor, episode_return: torch.Tensor, episode_length: torch.Tensor) -> None:
        """Restore saved buffers in place (a captured graph keeps reading them). ``sums`` of six entries (DAgger
        checkpoints written before the learners shared this class: a transition count third) are read too."""
        if sums.numel() == len(self.NAMES) + 1:
            sums = torch.cat([sums[:2], sums[3:]])
        self.sums.copy_(sums)
        self.episode_return.copy_(episode_return)
        self.episode_length.copy_(episode_length)

    @staticmethod
    def means(totals: Mapping[str, float], *, valid_count: float, transition_count: float) -> dict[str, float]:
        """``reward_mean`` (per valid transition counted), ``invalid_fraction`` (``1 - valid_count /
        transition_count``), ``episode_return_mean`` and ``episode_length_mean`` (NaN if no episode ended) of summed
        ``NAMES`` (``totals``) and the learner's counts of the rollout it stored."""
        episodes = totals["episode_count"]
        return {
            "reward_mean": totals["reward_sum"] / max(totals["valid_count"], 1.0),
            "invalid_fraction": 1.0 - valid_count / max(transition_count, 1.0),
            "episode_return_mean": totals["episode_return_sum"] / episodes if episodes > 0 else math.nan,
            "episode_length_mean": totals["episode_length_sum"] / episodes if episodes > 0 else math.nan,
        }


def mini_batch_order(valid: torch.Tensor, epoch_count: int, mini_batch_count: int, *, generator: torch.Generator,
                     reduce_sum: Callable[[torch.Tensor], None]) -> tuple[torch.Tensor, torch.Tensor]:
    """The rows of each mini-batch of an update and their valid samples.

    Args:
        valid: Samples fit for learning, bool, shape [T·E].
        epoch_count: Passes over the rollout, each a fresh permutation drawn from ``generator``.
        mini_batch_count: Mini-batches per pass (must divide T·E).
        reduce_sum: Sums a tensor over the processes in place.

    Returns:
        ``(order, counts)``: rows, int64, shape [epoch_count, mini_batch_count, T·E / mini_batch_count]; valid samples
        of each mini-batch over all processes (at least 1), float32, shape [epoch_count, mini_batch_count].
    """
    sample_count = valid.numel()
    order = torch.stack([torch.randperm(sample_count, generator=generator, device=valid.device)
                         for _ in range(epoch_count)])
    order = order.view(epoch_count, mini_batch_count, sample_count // mini_batch_count)
    counts = valid[order].sum(-1, dtype=torch.float32)
    reduce_sum(counts)
    counts.clamp_(min=1.0)
    return order, counts
