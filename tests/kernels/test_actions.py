"""apply_actions against a NumPy oracle: clip, scale, default offset, the per-env delay line, and the commanded
action it reports (what the policy observes), which no delay touches."""

from __future__ import annotations

import numpy as np
import warp as wp

from unitracker.kernels.actions import apply_actions, check_actions
from unitracker.kernels.reset import clear_env_buffers

TOLERANCE = 1e-5
JOINT_COUNT = 23
COORD_COUNT = 30
ACTION_CLIP = 1.5
MAX_DELAY = 2
SENTINEL = 7.0


class _Line:
    """The action buffers of a few envs, as the env allocates them."""

    def __init__(self, env_count: int, device, rng: np.random.Generator):
        self.default_pos = rng.uniform(-0.5, 0.5, JOINT_COUNT)
        self.scale = rng.uniform(0.1, 0.6, JOINT_COUNT)
        self.device = device
        f32 = np.float32
        self.wp_default = wp.array(self.default_pos.astype(f32), device=device)
        self.wp_scale = wp.array(self.scale.astype(f32), device=device)
        self.action = wp.zeros((env_count, JOINT_COUNT), dtype=float, device=device)
        self.delay = wp.zeros(env_count, dtype=wp.int32, device=device)
        self.episode_step = wp.zeros(env_count, dtype=wp.int32, device=device)
        self.line = wp.zeros((env_count, MAX_DELAY + 1, JOINT_COUNT), dtype=float, device=device)
        self.clipped = wp.zeros((env_count, JOINT_COUNT), dtype=float, device=device)
        self.target = wp.full((env_count, COORD_COUNT), SENTINEL, dtype=float, device=device)
        self.last_action = wp.zeros((env_count, JOINT_COUNT), dtype=float, device=device)
        self.pending = wp.zeros(env_count, dtype=wp.bool, device=device)

    def step(self, action: np.ndarray) -> None:
        self.action.assign(action.astype(np.float32))
        apply_actions(self.wp_default, self.wp_scale, ACTION_CLIP, self.action, self.delay, self.episode_step,
                      self.line, self.clipped, self.target)
        self.episode_step.assign(self.episode_step.numpy() + 1)

    def reset(self, mask: np.ndarray) -> None:
        clear_env_buffers(wp.array(mask, dtype=wp.bool, device=self.device), self.last_action, self.line,
                          self.episode_step, self.pending)


def test_clip_scale_and_default_offset(device):
    """Without delay, write default + scale · clip(a) to entries 7.. and leave the root entries alone."""
    rng = np.random.default_rng(0)
    env_count = 6
    line = _Line(env_count, device, rng)
    action = rng.normal(scale=2.0, size=(env_count, JOINT_COUNT))
    assert np.any(np.abs(action) > ACTION_CLIP)  # the clip is exercised
    line.step(action)
    clipped = np.clip(action, -ACTION_CLIP, ACTION_CLIP)
    np.testing.assert_allclose(line.clipped.numpy(), clipped, atol=TOLERANCE)
    target = line.target.numpy()
    np.testing.assert_allclose(target[:, 7:], line.default_pos + line.scale * clipped, atol=TOLERANCE)
    np.testing.assert_array_equal(target[:, :7], SENTINEL)


def _delayed_oracle(actions: np.ndarray, delay: np.ndarray, step: int, episode_start: np.ndarray) -> np.ndarray:
    """The clipped action of step ``step − delay``, or zeros when that lies before the env's episode start."""
    source = step - delay
    out = np.clip(actions[np.maximum(source, 0), np.arange(len(delay))], -ACTION_CLIP, ACTION_CLIP)
    out[source < episode_start] = 0.0
    return out


def test_delay_line_zero_one_two(device):
    """Apply a_{t−d} for delays 0, 1 and 2, zeros (the default pose) before the first d steps, again after reset;
    report clip(a_t) as the commanded action at every delay."""
    rng = np.random.default_rng(1)
    delay = np.array([0, 1, 2, 0, 1, 2])
    env_count, step_count, reset_at = len(delay), 9, 5
    line = _Line(env_count, device, rng)
    line.delay.assign(delay.astype(np.int32))
    actions = rng.normal(scale=2.0, size=(step_count, env_count, JOINT_COUNT))
    reset_mask = np.array([False, False, False, True, True, True])
    episode_start = np.zeros(env_count, dtype=int)
    for t in range(step_count):
        if t == reset_at:
            line.reset(reset_mask)
            episode_start[reset_mask] = t
        line.step(actions[t])
        want = _delayed_oracle(actions, delay, t, episode_start)
        np.testing.assert_allclose(line.clipped.numpy(), np.clip(actions[t], -ACTION_CLIP, ACTION_CLIP),
                                   atol=TOLERANCE, err_msg=f"step {t}")
        np.testing.assert_allclose(line.target.numpy()[:, 7:], line.default_pos + line.scale * want, atol=TOLERANCE,
                                   err_msg=f"step {t}")
    assert np.array_equal(line.episode_step.numpy(), step_count - episode_start)


def test_first_steps_after_reset_hold_default_pose(device):
    """Reset a poisoned delay line: the first d targets of the episode are the default pose exactly, while the
    commanded action is the new one."""
    rng = np.random.default_rng(2)
    line = _Line(3, device, rng)
    line.delay.assign(np.array([2, 2, 1], dtype=np.int32))
    line.line.fill_(SENTINEL)
    line.episode_step.fill_(13)
    line.reset(np.array([True, True, True]))
    action = rng.normal(size=(3, JOINT_COUNT))
    line.step(action)
    np.testing.assert_allclose(line.target.numpy()[:, 7:], np.tile(line.default_pos, (3, 1)), atol=TOLERANCE)
    np.testing.assert_allclose(line.clipped.numpy(), np.clip(action, -ACTION_CLIP, ACTION_CLIP), atol=TOLERANCE)


def test_nonfinite_actions_are_flagged_and_zeroed_per_env(device):
    """NaN or inf anywhere in an env's action flags that env and zeroes its whole action (the default pose: no
    ``-clip`` from ``clamp(NaN)``); every other env's action is untouched."""
    rng = np.random.default_rng(3)
    action = rng.normal(size=(5, JOINT_COUNT)).astype(np.float32)
    action[1, 4], action[3, 0], action[3, 9] = np.nan, np.inf, -np.inf
    line = _Line(5, device, rng)
    line.action.assign(action)
    finite = wp.zeros(5, dtype=wp.bool, device=device)
    check_actions(line.action, finite)
    np.testing.assert_array_equal(finite.numpy(), [True, False, True, False, True])
    out = line.action.numpy()
    np.testing.assert_array_equal(out[[1, 3]], 0.0)
    np.testing.assert_array_equal(out[[0, 2, 4]], action[[0, 2, 4]])
    apply_actions(line.wp_default, line.wp_scale, ACTION_CLIP, line.action, line.delay, line.episode_step,
                  line.line, line.clipped, line.target)
    np.testing.assert_allclose(line.target.numpy()[1, 7:], line.default_pos, atol=TOLERANCE)
