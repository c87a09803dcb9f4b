"""The tracking environment end to end on CPU: contract, history, isolation of resets and NaNs, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from unitracker.env import TrackingEnv, teacher_env_config
from unitracker.layout import PROPRIO_LAST_ACTION, TEACHER_LAST_ACTION
from unitracker.kernels.terminations import DoneReason
from unitracker.motion.library import MotionLibrary

ENV_COUNT = 6


def make_env(env_clips, device, **changes) -> TrackingEnv:
    config = teacher_env_config(ENV_COUNT)
    config = dataclasses.replace(config, **changes)
    return TrackingEnv(config, MotionLibrary.from_clips(env_clips, device=device), device=device)


def random_actions(step: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(1000 + step)
    return 0.3 * torch.randn(ENV_COUNT, 23, generator=generator)


def snapshot(env: TrackingEnv) -> dict[str, np.ndarray]:
    out = {f"obs_{k}": v.numpy().copy() for k, v in env.obs.items()}
    out |= {"reward": env.reward.numpy().copy(), "joint_q": env.sim.state.joint_q.numpy().reshape(ENV_COUNT, -1).copy(),
            "ref_time": env.reference.ref_time.numpy().copy(), "history": env.data.history.numpy().copy(),
            "episode_step": env.episode_step.numpy().copy()}
    return out


def run(env: TrackingEnv, steps: int, start: int = 0) -> None:
    for k in range(start, start + steps):
        env.step(random_actions(k))


@pytest.fixture(scope="module")
def env(env_clips, device) -> TrackingEnv:
    return make_env(env_clips, device)


def test_step_contract_and_shapes(env):
    """Step once: obs, reward and flags have the documented shapes and are finite; the obs are live views."""
    obs = env.reset()
    layout = env.obs_layout
    assert obs["teacher"].shape == (ENV_COUNT, layout.teacher_size)
    assert obs["critic"].shape == (ENV_COUNT, layout.critic_size)
    assert obs["student"].shape == (ENV_COUNT, layout.student_size)
    obs2, reward, terminated, truncated, info = env.step(torch.zeros(ENV_COUNT, 23))
    assert obs2["teacher"].data_ptr() == obs["teacher"].data_ptr()
    assert reward.shape == (ENV_COUNT,) and terminated.dtype == torch.bool and truncated.dtype == torch.bool
    assert info["reward_terms"].shape == (ENV_COUNT, len(env.reward_term_names))
    for value in (*obs2.values(), reward, info["reward_terms"]):
        assert torch.isfinite(value).all()
    np.testing.assert_allclose(info["reward_terms"].sum(dim=1).numpy(), reward.numpy(), rtol=1e-5, atol=1e-5)
    assert (reward > 0).all(), "a robot starting on its reference earns tracking reward"


def test_observation_widths_follow_the_configured_windows(env_clips, device):
    """Other history and future windows: the env's observations have the widths of ``EnvConfig.obs_layout``, the
    layout the exporter and the loaders build from a checkpoint's config without an env."""
    base = teacher_env_config(ENV_COUNT)
    config = dataclasses.replace(base, obs=dataclasses.replace(base.obs, history_length=3),
                                 reference=dataclasses.replace(base.reference, future_count=2))
    env = TrackingEnv(config, MotionLibrary.from_clips(env_clips, device=device), device=device)
    layout = config.obs_layout
    assert (layout.history_length, layout.future_count) == (3, 2) and env.obs_layout == layout
    obs = env.reset()
    assert obs["student"].shape == (ENV_COUNT, 3 * layout.proprio_size + 2 * layout.future_frame_size)
    assert obs["teacher"].shape == (ENV_COUNT, layout.teacher_size)


def test_history_is_fresh_right_after_reset(env):
    """Reset env 2 mid-run: every history slot of env 2 holds its first proprio; the student obs repeats it."""
    run(env, 5)
    env.reset_envs([2])
    history = env.data.history.numpy()[2]
    assert np.all(history == history[0])
    proprio = env.obs_layout.proprio_size
    student = env.obs["student"].numpy()[2]
    blocks = student[: env.obs_layout.history_length * proprio].reshape(-1, proprio)
    np.testing.assert_array_equal(blocks, np.broadcast_to(history[0], blocks.shape))
    env.step(random_actions(99))
    blocks = env.obs["student"].numpy()[2][: env.obs_layout.history_length * proprio].reshape(-1, proprio)
    np.testing.assert_array_equal(blocks[:-1], np.broadcast_to(history[0], blocks[:-1].shape))
    assert not np.array_equal(blocks[-1], history[0])


def test_masked_reset_leaves_other_envs_bitwise_unchanged(env_clips, device):
    """Reset env 1 at step 5 in one run: every other env's state, obs, reward, time and history equal a clean run."""
    reset_run, clean_run = make_env(env_clips, device), make_env(env_clips, device)
    for e in (reset_run, clean_run):
        run(e, 5)
    reset_run.reset_envs([1])
    for e in (reset_run, clean_run):
        run(e, 8, start=5)
    a, b = snapshot(reset_run), snapshot(clean_run)
    others = [i for i in range(ENV_COUNT) if i != 1]
    for key in a:
        np.testing.assert_array_equal(a[key][others], b[key][others], err_msg=key)
    assert not np.array_equal(a["joint_q"][1], b["joint_q"][1])


def _derived_arrays(env: TrackingEnv) -> dict[str, np.ndarray]:
    reference = {name: getattr(env.reference, name) for name in ("ref_body_pos_w", "ref_body_quat_w",
                                                                  "ref_body_lin_vel_w", "ref_body_ang_vel_w",
                                                                  "ref_joint_pos", "ref_joint_vel", "ref_time_left",
                                                                  "ref_done")}
    robot = {name: getattr(env.robot, name) for name in ("body_pos_w", "body_quat_w", "body_lin_vel_w",
                                                          "body_ang_vel_w", "finite")}
    return {name: array.numpy().copy() for name, array in (reference | robot).items()}


def test_resets_leave_every_window_and_robot_state_current(env_clips, device):
    """Resets recompute the window and robot state of the reset envs only: after steps with auto and eager resets,
    recomputing them for every env changes no bit."""
    from unitracker.kernels.reference import update_reference
    from unitracker.kernels.state import update_robot_state

    env = make_env(env_clips, device)
    run(env, 6)
    env.reset_envs([0, 4])
    env.reset_envs([2], clip_ids=[1], start_times=[0.1])
    run(env, 4, start=6)
    env.sim.torch_views().joint_qd[3, 8] = float("nan")  # a failure in env 3 ...
    time = env.reference.ref_time.numpy()
    time[5] = 1e3  # ... and a time-out in env 5: both auto-reset in the next step
    env.reference.ref_time.assign(time)
    run(env, 10, start=10)
    assert env.sampler.arrays.bin_episode_count.numpy().sum() > 0, "no auto reset happened: the test tests nothing"
    before = _derived_arrays(env)
    update_reference(env.library, env.reference)
    update_robot_state(env.sim.model, env.sim.state, env.robot)
    after = _derived_arrays(env)
    for key in before:
        np.testing.assert_array_equal(before[key], after[key], err_msg=key)


def test_eager_reset_after_load_leaves_other_envs_as_loaded(env_clips, device):
    """Load a saved state into a diverged env, reset env 1 eagerly: the other envs' obs equal the saved env's."""
    original, resumed = make_env(env_clips, device), make_env(env_clips, device)
    run(original, 10)
    run(resumed, 3, start=50)
    resumed.load_state_dict(original.state_dict())
    resumed.reset_envs([1])
    others = [i for i in range(ENV_COUNT) if i != 1]
    for key in ("teacher", "critic", "student"):
        np.testing.assert_array_equal(resumed.obs[key].numpy()[others], original.obs[key].numpy()[others],
                                      err_msg=key)


def test_nan_envs_reset_alone_and_others_stay_bitwise_clean(env_clips, device):
    """Put NaN into the joint velocities of envs 1 and 3: they end as NONFINITE, invalid, with zero reward and zero
    terminal observations, restart finite with fresh observations; the other envs equal a clean run bitwise."""
    poisoned, clean = make_env(env_clips, device), make_env(env_clips, device)
    for e in (poisoned, clean):
        run(e, 4)
    joint_qd = poisoned.sim.torch_views().joint_qd
    joint_qd[[1, 3], 8] = float("nan")
    for e in (poisoned, clean):
        e.step(random_actions(4))
    reasons = poisoned.done_reason.numpy()
    for i in (1, 3):
        assert reasons[i] & DoneReason.NONFINITE
        assert not poisoned.valid[i] and not poisoned.terminated[i] and poisoned.truncated[i]
        assert poisoned.reward[i] == 0.0
        assert torch.all(poisoned.terminal_obs["critic"][i] == 0.0)
        for key in ("teacher", "critic"):  # the first observation of the next episode is whole, not zeroed
            assert torch.count_nonzero(poisoned.obs[key][i]) > poisoned.obs[key].shape[1] // 2, key
    assert torch.isfinite(poisoned.obs["teacher"]).all() and torch.isfinite(poisoned.obs["student"]).all()
    for e in (poisoned, clean):
        run(e, 10, start=5)
    assert np.isfinite(poisoned.sim.state.joint_q.numpy()).all()
    a, b = snapshot(poisoned), snapshot(clean)
    others = [0, 2, 4, 5]
    for key in a:
        np.testing.assert_array_equal(a[key][others], b[key][others], err_msg=key)


def test_nonfinite_actions_end_their_envs_alone_and_strict_mode_names_them(env_clips, device):
    """NaN actions in envs 2 and 4: those envs end as NONFINITE_ACTION, invalid and reset, their previous action
    observed as zeros (finite); the other envs equal a clean run bitwise. In strict mode the step raises naming them."""
    poisoned, clean = make_env(env_clips, device), make_env(env_clips, device)
    for e in (poisoned, clean):
        run(e, 3)
    actions = random_actions(3)
    bad = actions.clone()
    bad[2, 5], bad[4] = float("nan"), float("inf")
    from unitracker.learn.runs import RolloutTally

    tally = RolloutTally(poisoned.reward_term_names, torch.device("cpu"))
    tally.add(poisoned.step(bad)[-1])
    clean.step(actions)
    assert tally.scalars(ENV_COUNT)["done/nonfinite_action"] == 2 / ENV_COUNT  # counted, and logged as a line
    assert "2 nonfinite_action" in tally.invalid_message(1)
    reasons = poisoned.done_reason.numpy()
    for i in range(ENV_COUNT):
        flagged = bool(reasons[i] & DoneReason.NONFINITE_ACTION)
        assert flagged == (i in (2, 4)), i
    assert not poisoned.valid[[2, 4]].any() and poisoned.truncated[[2, 4]].all()
    assert (poisoned.episode_step[[2, 4]] == 0).all()  # reset alone, now
    for value in (*poisoned.obs.values(), poisoned.reward):
        assert torch.isfinite(value).all()
    for e in (poisoned, clean):
        run(e, 5, start=4)
    a, b = snapshot(poisoned), snapshot(clean)
    others = [0, 1, 3, 5]
    for key in a:
        np.testing.assert_array_equal(a[key][others], b[key][others], err_msg=key)

    config = teacher_env_config(ENV_COUNT)
    strict = make_env(env_clips, device, sim=dataclasses.replace(config.sim, strict=True))
    with pytest.raises(RuntimeError, match=r"env 2: NONFINITE_ACTION.*env 4: NONFINITE_ACTION"):
        strict.step(bad)


def test_same_seed_same_rollout_other_seed_differs(env_clips, device):
    """Two envs with one seed produce bitwise equal rollouts; another sampler seed draws other starts."""
    first, second = make_env(env_clips, device), make_env(env_clips, device)
    config = teacher_env_config(ENV_COUNT)
    other = make_env(env_clips, device, sampler=dataclasses.replace(config.sampler, seed=7))
    for e in (first, second, other):
        run(e, 30)
    a, b, c = snapshot(first), snapshot(second), snapshot(other)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert not np.array_equal(a["ref_time"], c["ref_time"])


def test_end_of_clip_is_a_time_out(env_clips, device):
    """Run past every clip's end: episodes end with END_OF_CLIP as truncations, never as terminations."""
    config = teacher_env_config(ENV_COUNT)
    env = make_env(env_clips, device, termination=dataclasses.replace(config.termination, early_termination=False))
    seen = np.zeros(ENV_COUNT, dtype=bool)
    for _ in range(300):
        env.step(torch.zeros(ENV_COUNT, 23))
        reasons = env.done_reason.numpy()
        ended = (reasons & int(DoneReason.END_OF_CLIP)) != 0
        assert not env.terminated[torch.from_numpy(ended)].any()
        assert env.truncated[torch.from_numpy(ended)].all()
        seen |= ended
    assert seen.all()


def test_state_dict_round_trip_continues_bitwise(env_clips, device):
    """Save the env after 10 steps, load it into a fresh env: the next 10 steps equal the uninterrupted run."""
    config = teacher_env_config(ENV_COUNT)
    randomized = dict(randomization=dataclasses.replace(config.randomization, dynamics=True, delay=True))
    original = make_env(env_clips, device, **randomized)
    run(original, 10)
    saved = original.state_dict()
    resumed = make_env(env_clips, device, **randomized)
    run(resumed, 3, start=50)  # diverge first, so the load has something to overwrite
    resumed.load_state_dict(saved)
    run(original, 10, start=10)
    run(resumed, 10, start=10)
    a, b = snapshot(original), snapshot(resumed)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_previous_action_is_the_commanded_one_under_delay(env_clips, device):
    """With action delay drawn, the teacher and student observe clip(a_{t−1}), the action they commanded, not the
    delayed one that reached the joints."""
    config = teacher_env_config(ENV_COUNT)
    env = make_env(env_clips, device, randomization=dataclasses.replace(config.randomization, dynamics=True,
                                                                          delay=True))
    assert np.any(env.data.action_delay.numpy() > 0)  # the delay line is exercised
    layout, clip = env.obs_layout, env.config.action.clip
    teacher_at = TEACHER_LAST_ACTION
    student_at = (layout.history_length - 1) * layout.proprio_size + PROPRIO_LAST_ACTION
    for k in range(3):
        actions = 3.0 * random_actions(k)  # large enough that the clip acts
        env.step(actions)
        want = actions.clamp(-clip, clip)
        kept = ~(env.terminated | env.truncated)
        for key, at in (("teacher", teacher_at), ("student", student_at)):
            seen = env.obs[key][:, at:at + layout.joint_count]
            torch.testing.assert_close(seen[kept], want[kept], msg=key)
