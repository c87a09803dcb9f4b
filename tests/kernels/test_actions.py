"""apply_actions against a NumPy oracle: clip, scale, default offset, the per-env delay line, and the commanded
action it reports (what the policy observes), which no delay touches."""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from structs import tracking_data, tracking_model
from unitracker.kernels.actions import apply_actions, check_actions
from unitracker.layout import JOINT_COUNT, ROOT_COORD_COUNT
from unitracker.kernels.reset import clear_env_buffers

TOLERANCE = 1e-5
COORD_COUNT = ROOT_COORD_COUNT + JOINT_COUNT
HINGES = slice(ROOT_COORD_COUNT, None)
ACTION_CLIP = 1.5
MAX_DELAY = 2
SENTINEL = 7.0


class _Line:
    """The action buffers of a few envs, as the env allocates them."""

    def __init__(self, env_count: int, device, rng: np.random.Generator):
        self.default_pos = rng.uniform(-0.5, 0.5, JOINT_COUNT)
        self.scale = rng.uniform(0.1, 0.6, JOINT_COUNT)
        self.device = device
        self.model = tracking_model(env_count, device, default_pos=self.default_pos, action_scale=self.scale,
                                    action_clip=ACTION_CLIP)
        self.data = tracking_data(env_count, device, max_delay=MAX_DELAY,
                                  joint_target_q=np.full((env_count, COORD_COUNT), SENTINEL))
        d = self.data
        self.action, self.delay, self.episode_step = d.action, d.action_delay, d.episode_step
        self.line, self.clipped, self.target = d.action_line, d.clipped_action, d.joint_target_q

    def step(self, action: np.ndarray) -> None:
        self.action.assign(action.astype(np.float32))
        apply_actions(self.model, self.data)
        self.episode_step.assign(self.episode_step.numpy() + 1)

    def reset(self, mask: np.ndarray) -> None:
        clear_env_buffers(self.data, wp.array(mask, dtype=wp.bool, device=self.device))


def test_clip_scale_and_default_offset(device):
    """Without delay, write default + scale · clip(a) to the hinge entries and leave the root entries alone."""
    rng = np.random.default_rng(0)
    env_count = 6
    line = _Line(env_count, device, rng)
    action = rng.normal(scale=2.0, size=(env_count, JOINT_COUNT))
    assert np.any(np.abs(action) > ACTION_CLIP)  # the clip is exercised
    line.step(action)
    clipped = np.clip(action, -ACTION_CLIP, ACTION_CLIP)
    np.testing.assert_allclose(line.clipped.numpy(), clipped, atol=TOLERANCE)
    target = line.target.numpy()
    np.testing.assert_allclose(target[:, HINGES], line.default_pos + line.scale * clipped, atol=TOLERANCE)
    np.testing.assert_array_equal(target[:, :ROOT_COORD_COUNT], SENTINEL)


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
        np.testing.assert_allclose(line.target.numpy()[:, HINGES], line.default_pos + line.scale * want, atol=TOLERANCE,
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
    np.testing.assert_allclose(line.target.numpy()[:, HINGES], np.tile(line.default_pos, (3, 1)), atol=TOLERANCE)
    np.testing.assert_allclose(line.clipped.numpy(), np.clip(action, -ACTION_CLIP, ACTION_CLIP), atol=TOLERANCE)


def test_nonfinite_actions_are_flagged_and_zeroed_per_env(device):
    """NaN or inf anywhere in an env's action flags that env and zeroes its whole action (the default pose: no
    ``-clip`` from ``clamp(NaN)``); every other env's action is untouched."""
    rng = np.random.default_rng(3)
    action = rng.normal(size=(5, JOINT_COUNT)).astype(np.float32)
    action[1, 4], action[3, 0], action[3, 9] = np.nan, np.inf, -np.inf
    line = _Line(5, device, rng)
    line.action.assign(action)
    line.data = dataclasses.replace(line.data, action_finite=wp.zeros(5, dtype=wp.bool, device=device))
    finite = line.data.action_finite
    check_actions(line.data)
    np.testing.assert_array_equal(finite.numpy(), [True, False, True, False, True])
    out = line.action.numpy()
    np.testing.assert_array_equal(out[[1, 3]], 0.0)
    np.testing.assert_array_equal(out[[0, 2, 4]], action[[0, 2, 4]])
    apply_actions(line.model, line.data)
    np.testing.assert_allclose(line.target.numpy()[1, HINGES], line.default_pos, atol=TOLERANCE)
