"""Preallocated on-policy rollout storage with time-out bootstrapping and GAE(lambda).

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
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

__all__ = ["RolloutStorage"]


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
