"""Rollout storage: copies of live views, time-out bootstrapping from the terminal obs, GAE by hand."""

from __future__ import annotations

import dataclasses
import math

import torch

from target_env import SMALL_NETS, make_learner

GAMMA = 0.9
LAMBDA = 0.8
LINEAR_CRITIC = dataclasses.replace(SMALL_NETS, critic_hidden_dims=())


def _linear_critic_learner():
    """A 2-env, 3-step learner whose critic is ``V(s) = s · (1, 2, 3) + 0.5`` (no normalisation)."""
    learner = make_learner(2, steps_per_env=3, mini_batch_count=1, gamma=GAMMA, gae_lambda=LAMBDA,
                           normalize_obs=False, nets=LINEAR_CRITIC)
    with torch.no_grad():
        layer = learner.actor_critic.critic[0]
        layer.weight.copy_(torch.tensor([[1.0, 2.0, 3.0]]))
        layer.bias.fill_(0.5)
    return learner


def _value(critic_obs: list[float]) -> float:
    return critic_obs[0] + 2.0 * critic_obs[1] + 3.0 * critic_obs[2] + 0.5


def test_time_out_bootstrap_uses_terminal_obs_and_gae_matches_hand_computation():
    learner = _linear_critic_learner()
    # Critic observations seen by the policy at steps 0, 1, 2 and after step 2, per env.
    seen = [[[0.1, 0.2, 0.0], [0.3, -0.1, 0.0]],
            [[0.2, 0.1, 0.5], [0.0, 0.4, 0.5]],
            [[-0.3, 0.2, 0.0], [0.1, 0.1, 0.0]],
            [[0.05, 0.05, 0.5], [-0.2, 0.3, 0.5]]]
    rewards = [[1.0, 0.5], [0.8, 0.7], [0.6, 0.9]]
    terminated = [[False, True], [False, True], [False, False]]
    truncated = [[False, False], [True, True], [False, False]]
    # Pre-reset observations of the envs done at step t (the next seen obs is the post-reset one).
    terminal = [[[9.0, 9.0, 9.0], [7.0, 7.0, 7.0]],
                [[0.4, 0.3, 1.0], [5.0, 5.0, 5.0]],
                [[9.0, 9.0, 9.0], [9.0, 9.0, 9.0]]]
    obs = {"teacher": torch.zeros(2, 2), "critic": torch.zeros(2, 3)}
    for t in range(3):
        obs["critic"].copy_(torch.tensor(seen[t]))
        learner.act(obs)
        info = {"valid": torch.ones(2, dtype=torch.bool), "terminal_obs": {"critic": torch.tensor(terminal[t]),
                                                                          "teacher": torch.zeros(2, 2)}}
        learner.process_env_step(torch.tensor(rewards[t]), torch.tensor(terminated[t]), torch.tensor(truncated[t]),
                                 info)
    learner.compute_returns({"critic": torch.tensor(seen[3]), "teacher": torch.zeros(2, 2)})

    storage = learner.storage
    # Env 0 timed out at step 1: its reward gains gamma · V(terminal obs), not gamma · V(post-reset obs).
    bootstrapped = rewards[1][0] + GAMMA * _value(terminal[1][0])
    assert math.isclose(storage.rewards[1, 0].item(), bootstrapped, rel_tol=1e-6)
    assert not math.isclose(bootstrapped, rewards[1][0] + GAMMA * _value(seen[2][0]), rel_tol=1e-3)
    # Env 1 was terminated and truncated at step 1: a failure, no bootstrap.
    assert math.isclose(storage.rewards[1, 1].item(), rewards[1][1], rel_tol=1e-6)

    for env in range(2):
        advantage, expected = 0.0, [0.0] * 3
        for t in reversed(range(3)):
            reward = rewards[t][env]
            if truncated[t][env] and not terminated[t][env]:
                reward += GAMMA * _value(terminal[t][env])
            done = terminated[t][env] or truncated[t][env]
            next_value = 0.0 if done else _value(seen[t + 1][env])
            delta = reward + GAMMA * next_value - _value(seen[t][env])
            advantage = delta + (0.0 if done else GAMMA * LAMBDA * advantage)
            expected[t] = advantage + _value(seen[t][env])
        torch.testing.assert_close(storage.returns[:, env], torch.tensor(expected), rtol=1e-6, atol=1e-6)


def test_storage_copies_live_observation_views():
    learner = make_learner(4, steps_per_env=2, mini_batch_count=1)
    obs = {"teacher": torch.ones(4, 2), "critic": torch.ones(4, 3)}
    learner.act(obs)
    obs["teacher"].fill_(7.0)  # the env overwrites its views on the next step
    obs["critic"].fill_(7.0)
    assert torch.equal(learner.storage.obs["teacher"][0], torch.ones(4, 2))
    assert torch.equal(learner.storage.obs["critic"][0], torch.ones(4, 3))


def test_invalid_step_cuts_the_trace_and_bootstraps_the_previous_step():
    learner = _linear_critic_learner()
    seen = [[0.1, 0.2, 0.0], [0.2, 0.1, 0.5], [-0.3, 0.2, 0.0], [0.05, 0.05, 0.5]]
    obs = {"teacher": torch.zeros(2, 2), "critic": torch.zeros(2, 3)}
    for t in range(3):
        obs["critic"].copy_(torch.tensor([seen[t], seen[t]]))
        learner.act(obs)
        valid = torch.tensor([t != 1, True])
        reward = torch.tensor([math.nan if t == 1 else 1.0, 1.0])
        info = {"valid": valid, "terminal_obs": {"critic": torch.full((2, 3), math.nan),
                                                 "teacher": torch.zeros(2, 2)}}
        learner.process_env_step(reward, torch.zeros(2, dtype=torch.bool), torch.zeros(2, dtype=torch.bool), info)
    learner.compute_returns({"critic": torch.tensor([seen[3], seen[3]]), "teacher": torch.zeros(2, 2)})
    storage = learner.storage
    assert torch.isfinite(storage.returns).all() and torch.isfinite(storage.rewards).all()
    # Step 0 of env 0 bootstraps from V(s_1) alone: the invalid step 1 contributes no reward and no trace.
    expected = 1.0 + GAMMA * _value(seen[1])
    assert math.isclose(storage.returns[0, 0].item(), expected, rel_tol=1e-6)
    assert storage.advantages[1, 0].item() == 0.0 and storage.returns[1, 0].item() == 0.0
