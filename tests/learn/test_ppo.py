"""PPO on the 1-D target env: it learns, it is seeded, invalid transitions do not reach the update."""

from __future__ import annotations

import copy
import math
import warnings

import pytest
import torch

from target_env import TargetEnv, make_learner

ENV_COUNT = 64


def _train(learner, env, iterations: int) -> list[dict[str, float]]:
    obs = env.reset()
    history = []
    for _ in range(iterations):
        obs = learner.collect(env, obs)
        history.append(learner.update())
    return history


def test_ppo_improves_the_return():
    learner = make_learner(ENV_COUNT)
    history = _train(learner, TargetEnv(ENV_COUNT, seed=1), 30)
    first = history[0]["reward_mean"]
    last = sum(stats["reward_mean"] for stats in history[-3:]) / 3
    # A random policy (std 1) scores about 0.4 per step; moving to the target and staying scores close to 1.
    assert first < 0.6
    assert last > 0.85
    assert history[-1]["episode_length_mean"] > history[0]["episode_length_mean"]
    assert all(math.isfinite(value) for stats in history for value in stats.values())


def test_seeded_runs_reproduce_and_other_seeds_diverge():
    def run(seed: int) -> torch.Tensor:
        learner = make_learner(ENV_COUNT, seed=seed)
        _train(learner, TargetEnv(ENV_COUNT, seed=1), 2)
        return torch.cat([p.detach().flatten() for p in learner.actor_critic.parameters()])

    first = run(0)
    assert torch.equal(first, run(0))
    assert not torch.equal(first, run(1))


def _collect_with_invalid(learner, env, invalid_at: dict[int, list[int]]) -> None:
    """One rollout in which the envs ``invalid_at[t]`` blow up at step ``t``."""
    obs = env.reset()
    learner.storage.clear()
    for t in range(learner.config.steps_per_env):
        if t in invalid_at:
            env.poison(invalid_at[t])
        actions = learner.act(obs)
        obs, reward, terminated, truncated, info = env.step(actions)
        learner.process_env_step(reward, terminated, truncated, info)
    learner.compute_returns(obs)


def _fill_invalid(learner, value) -> None:
    """Overwrite every stored field of the invalid transitions with ``value(shape)``."""
    storage = learner.storage
    invalid = ~storage.valid
    for buffer in [*storage.obs.values(), storage.actions, storage.action_mean, storage.action_std,
                   storage.log_probs, storage.values, storage.rewards, storage.advantages, storage.returns]:
        buffer[invalid] = value(buffer[invalid].shape)


def test_invalid_transitions_do_not_affect_the_update():
    invalid_at = {3: [3, 17, 41], 9: [5]}
    learners = []
    for garbage in (None, lambda shape: torch.full(shape, math.nan), lambda shape: 1e6 * torch.randn(shape)):
        learner = make_learner(ENV_COUNT, desired_kl=0.01)
        _collect_with_invalid(learner, TargetEnv(ENV_COUNT, seed=3), invalid_at)
        if garbage is not None:
            _fill_invalid(learner, garbage)
        stats = learner.update()
        learners.append((learner, stats))

    reference, reference_stats = learners[0]
    assert reference_stats["invalid_fraction"] == pytest.approx(4 / (ENV_COUNT * reference.config.steps_per_env))
    assert all(math.isfinite(v) for k, v in reference_stats.items() if not k.startswith("episode"))
    valid_count = int(reference.storage.valid.sum())
    for key, normalizer in reference.normalizers.items():
        assert normalizer.count.item() == valid_count, key
    reference_state = reference.state_dict()
    for learner, stats in learners[1:]:
        assert stats == reference_stats
        state = learner.state_dict()
        for name, param in reference_state["actor_critic"].items():
            assert torch.equal(param, state["actor_critic"][name]), name
        for name, buffer in reference_state["normalizers"].items():
            assert torch.equal(buffer, state["normalizers"][name]), name


def test_invalid_transitions_are_sanitised_in_storage():
    learner = make_learner(ENV_COUNT)
    _collect_with_invalid(learner, TargetEnv(ENV_COUNT, seed=3), {2: [0, 1]})
    storage = learner.storage
    assert not storage.valid[2, :2].any() and storage.valid.sum() == storage.valid.numel() - 2
    for name, buffer in storage.flat().items():
        if buffer.is_floating_point():
            assert torch.isfinite(buffer).all(), name


def test_kl_adaptive_learning_rate_schedule():
    learner = make_learner(8, steps_per_env=2, mini_batch_count=1, learning_rate=1e-3, desired_kl=0.01,
                           learning_rate_min=5e-4, learning_rate_max=2e-3)
    learner._adapt_learning_rate(0.05)  # above 2 · desired: / 1.5
    assert learner.learning_rate == pytest.approx(1e-3 / 1.5)
    learner._adapt_learning_rate(0.05)  # bounded below
    assert learner.learning_rate == pytest.approx(5e-4)
    learner._adapt_learning_rate(0.012)  # inside the band: unchanged
    assert learner.learning_rate == pytest.approx(5e-4)
    for _ in range(4):  # below desired / 2: x 1.5, bounded above
        learner._adapt_learning_rate(0.001)
    assert learner.learning_rate == pytest.approx(2e-3)
    assert all(group["lr"] == learner.learning_rate for group in learner.optimizer.param_groups)


def test_missing_env_info_is_a_clear_error():
    learner = make_learner(8, steps_per_env=2, mini_batch_count=1)
    obs = {"teacher": torch.zeros(8, 2), "critic": torch.zeros(8, 3)}
    learner.act(obs)
    flags = torch.zeros(8, dtype=torch.bool)
    with pytest.raises(KeyError, match="terminal_obs"):
        learner.process_env_step(torch.zeros(8), flags, flags, {"valid": ~flags})


def test_a_checkpoint_with_a_float_learning_rate_loads_into_the_fused_optimiser():
    learner = make_learner(ENV_COUNT, desired_kl=0.01)
    env = TargetEnv(ENV_COUNT, seed=1)
    obs = learner.collect(env, env.reset())
    learner.update()
    state = copy.deepcopy(learner.state_dict())
    # What the optimiser saved before its learning rate moved to the device.
    legacy = copy.deepcopy(state)
    for group in legacy["optimizer"]["param_groups"]:
        group.update(lr=float(group["lr"]), fused=None, foreach=None)

    resumed = []
    for checkpoint in (state, legacy):
        learner_from = make_learner(ENV_COUNT, desired_kl=0.01)
        learner_from.load_state_dict(checkpoint)
        group = learner_from.optimizer.param_groups[0]
        assert group["fused"] and isinstance(group["lr"], torch.Tensor)
        assert learner_from.learning_rate == learner.learning_rate
        learner_from.collect(copy.deepcopy(env), {key: value.clone() for key, value in obs.items()})
        resumed.append(learner_from.update())
        resumed[-1]["params"] = torch.cat([p.detach().flatten() for p in learner_from.actor_critic.parameters()])
    assert torch.equal(resumed[0]["params"], resumed[1]["params"])
    assert resumed[0]["learning_rate"] == resumed[1]["learning_rate"]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="host syncs are only observable on CUDA")
def test_rollout_loop_does_not_sync_with_the_host_and_the_update_syncs_once():
    learner = make_learner(ENV_COUNT, device="cuda")
    env = TargetEnv(ENV_COUNT, seed=1, device="cuda")
    obs = env.reset()
    for _ in range(2):  # warm-up: lazy CUDA initialisation and the mini-batch step's capture sync
        obs = learner.collect(env, obs)
        learner.update()
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        learner.collect(env, obs)
    finally:
        torch.cuda.set_sync_debug_mode("default")
    # The KL schedule and the Adam steps stay on the device; the statistics come back in one copy.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            stats = learner.update()
        finally:
            torch.cuda.set_sync_debug_mode("default")
    syncs = [str(warning.message) for warning in caught if "synchroniz" in str(warning.message)]
    assert len(syncs) == 1, syncs
    assert math.isfinite(stats["reward_mean"])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need CUDA")
def test_the_captured_rollout_and_mini_batch_steps_update_as_the_eager_ones():
    def run(cuda_graph: bool) -> tuple[list[dict[str, float]], torch.Tensor]:
        learner = make_learner(ENV_COUNT, device="cuda", cuda_graph=cuda_graph)
        env = TargetEnv(ENV_COUNT, seed=1, device="cuda")
        history = _train(learner, env, 4)
        assert (learner._graph is not None) == cuda_graph
        if cuda_graph:  # the rollout's stages were captured on the env's live views, so they were replayed
            assert len(learner._rollout_graphs) == 2 * learner.config.steps_per_env
            reads = (env.reward, env.terminated, env.truncated, env.valid, env.terminal_obs["critic"])
            assert learner._rollout_graphs[("env", 3)][0] == tuple(x.data_ptr() for x in reads)
        return history, torch.cat([p.detach().flatten() for p in learner.actor_critic.parameters()])

    (eager, eager_params), (captured, captured_params) = run(False), run(True)
    torch.testing.assert_close(captured_params, eager_params, rtol=1e-5, atol=1e-6)
    for eager_stats, captured_stats in zip(eager, captured):
        assert captured_stats == pytest.approx(eager_stats, rel=1e-4, abs=1e-6, nan_ok=True)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need CUDA")
def test_a_captured_learner_that_loads_a_state_continues_as_the_eager_one():
    eager = make_learner(ENV_COUNT, device="cuda", cuda_graph=False)
    env = TargetEnv(ENV_COUNT, seed=1, device="cuda")
    obs = env.reset()
    for _ in range(2):
        obs = eager.collect(env, obs)
        eager.update()
    captured = make_learner(ENV_COUNT, device="cuda", cuda_graph=True, seed=5)
    _train(captured, TargetEnv(ENV_COUNT, seed=2, device="cuda"), 3)  # captured its step on its own tensors
    captured.load_state_dict(copy.deepcopy(eager.state_dict()))
    captured_env, captured_obs = copy.deepcopy(env), {key: value.clone() for key, value in obs.items()}
    for _ in range(2):
        obs = eager.collect(env, obs)
        eager.update()
        captured_obs = captured.collect(captured_env, captured_obs)
        captured.update()
    for mine, theirs in zip(captured.actor_critic.parameters(), eager.actor_critic.parameters()):
        torch.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-6)
