"""The start sampler: draws inside their clips, failure-weighted adaptation, masks, keyed RNG, checkpoints."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import warp as wp

from unitracker.motion.clip import MotionClip
from unitracker.motion.library import MotionLibrary
from unitracker.env.sampler import MotionSampler, SamplerConfig, SamplingMode

ENV_COUNT = 256
FPS = 50.0
CLIP_FRAME_COUNTS = (151, 5, 101, 251)  # 3 s, 0.08 s (shorter than the minimum remaining), 2 s, 5 s
FREQUENCY_TOLERANCE = 0.03  # about 4 standard deviations of a frequency near 1/4 over 2048 draws
CDF_TOLERANCE = 1e-6


def _still_clip(name: str, frame_count: int) -> MotionClip:
    """A clip of the right shapes at rest (the sampler reads only frame counts and frame rates)."""
    quat = np.zeros((frame_count, 30, 4))
    quat[..., 3] = 1.0
    zeros = np.zeros((frame_count, 30, 3))
    return MotionClip(name=name, fps=FPS, joint_pos=np.zeros((frame_count, 29)), joint_vel=np.zeros((frame_count, 29)),
                      body_pos_w=zeros, body_quat_w=quat, body_lin_vel_w=zeros, body_ang_vel_w=zeros)


@pytest.fixture(scope="module")
def library(device) -> MotionLibrary:
    return MotionLibrary.from_clips([_still_clip(f"clip{c}", n) for c, n in enumerate(CLIP_FRAME_COUNTS)],
                                    device=device)


class _Envs:
    """The per-env arrays a sampler writes and reads, with host-side setters."""

    def __init__(self, device: str, env_count: int = ENV_COUNT):
        self.device = device
        self.clip_id = wp.zeros(env_count, dtype=wp.int32, device=device)
        self.time = wp.zeros(env_count, dtype=wp.float64, device=device)

    def mask(self, values) -> wp.array:
        return wp.array(np.asarray(values, dtype=bool), dtype=wp.bool, device=self.device)


def _draw(sampler: MotionSampler, envs: _Envs, rounds: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``rounds`` draws for all envs: (clip ids, start times, start bins), each of shape [rounds * env_count]."""
    everyone = envs.mask(np.ones(sampler.env_count))
    clip_ids, times, bins = [], [], []
    for _ in range(rounds):
        sampler.sample(everyone, envs.clip_id, envs.time)
        clip_ids.append(envs.clip_id.numpy().copy())  # on CPU, numpy() is a view of the device memory
        times.append(envs.time.numpy().copy())
        bins.append(sampler.arrays.env_start_bin.numpy().copy())
    return np.concatenate(clip_ids), np.concatenate(times), np.concatenate(bins)


def test_starts_lie_on_frames_of_their_clip(library, device):
    """Every start is a frame of its clip, inside its bin, and leaves 1 s of motion when the clip allows it."""
    config = SamplerConfig(mode=SamplingMode.UNIFORM, start_min_remaining=1.0)
    sampler = MotionSampler(library, ENV_COUNT, config=config)
    clip_id, time, start_bin = _draw(sampler, _Envs(device), rounds=8)
    counts = np.array(CLIP_FRAME_COUNTS)
    frame = time * FPS
    np.testing.assert_allclose(frame, np.round(frame), atol=1e-9)
    frame = np.round(frame).astype(int)
    last_start = np.maximum(counts - 1 - int(FPS), 0)[clip_id]
    assert np.all(frame >= 0) and np.all(frame <= last_start)
    assert np.all(frame[clip_id == 1] == 0)  # 5 frames: too short for 1 s, starts at its first frame
    assert frame[clip_id == 3].max() == pytest.approx(200, abs=10)  # the allowed range is reached
    np.testing.assert_array_equal(sampler.arrays.bin_clip.numpy()[start_bin], clip_id)
    first, span = sampler.arrays.bin_frame_first.numpy()[start_bin], sampler.arrays.bin_frame_span.numpy()[start_bin]
    assert np.all(frame >= first) and np.all(frame < first + span)


def test_uniform_mode_is_uniform_over_clips(library, device):
    """Uniform draws pick each of the 4 clips with frequency 1/4."""
    sampler = MotionSampler(library, ENV_COUNT, config=SamplerConfig(mode=SamplingMode.UNIFORM, seed=5))
    clip_id, _, _ = _draw(sampler, _Envs(device), rounds=8)
    frequency = np.bincount(clip_id, minlength=4) / clip_id.size
    np.testing.assert_allclose(frequency, 0.25, atol=FREQUENCY_TOLERANCE)


def _fail_bin(sampler: MotionSampler, envs: _Envs, failing_bin: int, iterations: int) -> None:
    """Iterations of: start every env, end every episode, failed exactly when it started in ``failing_bin``."""
    everyone = envs.mask(np.ones(sampler.env_count))
    for _ in range(iterations):
        sampler.sample(everyone, envs.clip_id, envs.time)
        failed = envs.mask(sampler.arrays.env_start_bin.numpy() == failing_bin)
        sampler.record_episodes(everyone, failed)
        sampler.update()


def test_adaptive_sampling_concentrates_on_failing_bin(library, device):
    """Failures fed on one bin of the 5 s clip: its draw frequency rises from its prior to over 60 %."""
    sampler = MotionSampler(library, ENV_COUNT, config=SamplerConfig(seed=1))
    failing_bin = int(np.flatnonzero(sampler.arrays.bin_clip.numpy() == 3)[2])
    prior = np.diff(sampler.arrays.bin_prior_cdf.numpy(), prepend=0.0)[failing_bin]
    envs = _Envs(device)
    _fail_bin(sampler, envs, failing_bin, iterations=6)
    _, _, start_bin = _draw(sampler, envs, rounds=8)
    frequency = np.mean(start_bin == failing_bin)
    assert prior < 0.1
    assert frequency > 0.6
    rate = sampler.arrays.bin_failure_rate.numpy()
    assert rate[failing_bin] > 0.5 and np.all(np.delete(rate, failing_bin) == 0.0)


def test_update_follows_documented_formula(library, device):
    """Known counts on 354 one-frame bins (two scan chunks): rates follow the n-step EMA, the CDF the mix."""
    config = SamplerConfig(bin_duration=1.0 / FPS, uniform_ratio=0.25, failure_ema_weight=0.1)
    sampler = MotionSampler(library, 4, config=config)
    assert sampler.bin_count == 101 + 1 + 51 + 201
    rng = np.random.default_rng(0)
    rate = rng.uniform(0.0, 1.0, sampler.bin_count).astype(np.float32)
    episodes = rng.integers(0, 5, sampler.bin_count).astype(np.int32)
    failures = np.minimum(rng.integers(0, 5, sampler.bin_count), episodes).astype(np.int32)
    sampler.arrays.bin_failure_rate.assign(rate)
    sampler.arrays.bin_episode_count.assign(episodes)
    sampler.arrays.bin_failure_count.assign(failures)
    sampler.update()

    keep = (1.0 - 0.1) ** episodes
    want_rate = np.where(episodes > 0, keep * rate + (1.0 - keep) * failures / np.maximum(episodes, 1), rate)
    np.testing.assert_allclose(sampler.arrays.bin_failure_rate.numpy(), want_rate, atol=CDF_TOLERANCE)
    prior = np.diff(sampler.arrays.bin_prior_cdf.numpy().astype(np.float64), prepend=0.0)
    want_p = 0.25 * prior + 0.75 * want_rate / want_rate.sum()
    np.testing.assert_allclose(sampler.bin_probability(), want_p, atol=CDF_TOLERANCE)
    assert not sampler.arrays.bin_episode_count.numpy().any() and not sampler.arrays.bin_failure_count.numpy().any()


def test_failure_mass_is_per_start_frame(library, device):
    """With bins of unequal span (each clip's last one shorter), a bin's failure mass is its rate times its start
    frames: a one-frame tail bin failing as often as a full bin gets a fraction of its mass, not as much."""
    sampler = MotionSampler(library, 4, config=SamplerConfig(uniform_ratio=0.25))
    span = sampler.arrays.bin_frame_span.numpy().astype(np.float64)
    assert len(set(span)) > 1  # the spans differ
    rate = np.random.default_rng(1).uniform(0.1, 1.0, sampler.bin_count).astype(np.float32)
    sampler.arrays.bin_failure_rate.assign(rate)
    sampler.update()  # no episodes counted: the rates stay, the CDF is rebuilt
    prior = np.diff(sampler.arrays.bin_prior_cdf.numpy().astype(np.float64), prepend=0.0)
    weight = rate * span
    np.testing.assert_allclose(sampler.bin_probability(), 0.25 * prior + 0.75 * weight / weight.sum(),
                               atol=CDF_TOLERANCE)


def test_real_clip_weight_scales_prior_and_failure_mass(device):
    """A real clip (``amp/...``) of weight 3 beside two procedural ones: 3/5 of the uniform draws, and 3 times the
    failure mass of a procedural bin that fails as often."""
    clips = [_still_clip("proc/a/001", 151), _still_clip("amp/walk", 151), _still_clip("proc/b/001", 151)]
    weighted = MotionLibrary.from_clips(clips, device=device)
    config = SamplerConfig(mode=SamplingMode.UNIFORM, real_clip_weight=3.0, seed=2)
    sampler = MotionSampler(weighted, ENV_COUNT, config=config)
    clip_id, _, _ = _draw(sampler, _Envs(device), rounds=8)
    np.testing.assert_allclose(np.bincount(clip_id, minlength=3) / clip_id.size, [0.2, 0.6, 0.2],
                               atol=FREQUENCY_TOLERANCE)

    adaptive = MotionSampler(weighted, 4, config=dataclasses.replace(config, mode=SamplingMode.ADAPTIVE,
                                                                     uniform_ratio=0.0))
    adaptive.arrays.bin_failure_rate.fill_(0.5)
    adaptive.update()
    mass = adaptive.arrays.bin_frame_span.numpy() * np.where(adaptive.arrays.bin_clip.numpy() == 1, 3.0, 1.0)
    np.testing.assert_allclose(adaptive.bin_probability(), mass / mass.sum(), atol=CDF_TOLERANCE)
    with pytest.raises(ValueError, match="real_clip_weight"):
        MotionSampler(weighted, 4, config=SamplerConfig(real_clip_weight=0.0))


def test_uniform_mode_keeps_prior_despite_failures(library, device):
    """In uniform mode failures are counted into the rates but the CDF stays the prior."""
    sampler = MotionSampler(library, ENV_COUNT, config=SamplerConfig(mode=SamplingMode.UNIFORM))
    _fail_bin(sampler, _Envs(device), failing_bin=0, iterations=2)
    assert sampler.arrays.bin_failure_rate.numpy()[0] > 0.0
    np.testing.assert_array_equal(sampler.arrays.bin_cdf.numpy(), sampler.arrays.bin_prior_cdf.numpy())


def test_each_episode_is_counted_once(library, device):
    """Recording the same ended episodes twice before the next draw counts them once."""
    sampler = MotionSampler(library, ENV_COUNT)
    envs = _Envs(device)
    everyone = envs.mask(np.ones(ENV_COUNT))
    sampler.sample(everyone, envs.clip_id, envs.time)
    sampler.record_episodes(everyone, everyone)
    sampler.record_episodes(everyone, everyone)
    assert sampler.arrays.bin_episode_count.numpy().sum() == ENV_COUNT
    assert sampler.arrays.bin_failure_count.numpy().sum() == ENV_COUNT


def test_masked_sampling_leaves_other_envs_untouched(library, device):
    """Draw for the even envs only: odd envs keep their clip, time, bin and RNG counter bitwise."""
    sampler = MotionSampler(library, ENV_COUNT)
    envs = _Envs(device)
    envs.clip_id.fill_(-7)
    envs.time.fill_(-3.25)
    even = np.arange(ENV_COUNT) % 2 == 0
    sampler.sample(envs.mask(even), envs.clip_id, envs.time)
    clip_id, time = envs.clip_id.numpy(), envs.time.numpy()
    assert np.all(clip_id[~even] == -7) and np.all(time[~even] == -3.25)
    assert np.all(sampler.arrays.env_start_bin.numpy()[~even] == -1)
    np.testing.assert_array_equal(sampler.arrays.env_draw_count.numpy(), even.astype(np.int32))
    assert np.all(clip_id[even] >= 0) and np.all(time[even] >= 0.0)


def test_draws_depend_on_env_and_its_own_counter_only(library, device):
    """An env drawing alone gets what it gets in a full draw; a smaller env count gives the same first envs."""
    full = MotionSampler(library, ENV_COUNT, config=SamplerConfig(seed=9))
    clip_full, time_full, _ = _draw(full, _Envs(device), rounds=1)
    alone = MotionSampler(library, ENV_COUNT, config=SamplerConfig(seed=9))
    envs = _Envs(device)
    alone.sample(envs.mask(np.arange(ENV_COUNT) == 17), envs.clip_id, envs.time)
    assert envs.clip_id.numpy()[17] == clip_full[17] and envs.time.numpy()[17] == time_full[17]
    small = MotionSampler(library, 32, config=SamplerConfig(seed=9))
    clip_small, time_small, _ = _draw(small, _Envs(device, 32), rounds=1)
    np.testing.assert_array_equal(clip_small, clip_full[:32])
    np.testing.assert_array_equal(time_small, time_full[:32])


def test_different_seeds_give_different_draws(library, device):
    """Seeds 0 and 1 give different start times for most envs."""
    _, time0, _ = _draw(MotionSampler(library, ENV_COUNT, config=SamplerConfig(seed=0)), _Envs(device), rounds=1)
    _, time1, _ = _draw(MotionSampler(library, ENV_COUNT, config=SamplerConfig(seed=1)), _Envs(device), rounds=1)
    assert np.mean(time0 != time1) > 0.8


def test_captured_sampling_draws_afresh_each_replay(library, device):
    """A graph of one sample() call, replayed twice: different draws, counters advanced by 2."""
    sampler = MotionSampler(library, ENV_COUNT)
    envs = _Envs(device)
    everyone = envs.mask(np.ones(ENV_COUNT))
    sampler.sample(everyone, envs.clip_id, envs.time)  # compile outside the capture
    with wp.ScopedCapture(device=device) as capture:
        sampler.sample(everyone, envs.clip_id, envs.time)
    wp.capture_launch(capture.graph)
    first = envs.time.numpy().copy()
    wp.capture_launch(capture.graph)
    assert np.mean(first != envs.time.numpy()) > 0.8
    np.testing.assert_array_equal(sampler.arrays.env_draw_count.numpy(), 3)


def test_state_dict_round_trip_reproduces_draws(library, device):
    """Save after adaptation, restore into a fresh sampler: equal state, then bitwise equal draws and updates."""
    config = SamplerConfig(seed=4, uniform_ratio=0.3)
    original = MotionSampler(library, ENV_COUNT, config=config)
    envs = _Envs(device)
    _fail_bin(original, envs, failing_bin=3, iterations=3)
    original.sample(envs.mask(np.arange(ENV_COUNT) < 100), envs.clip_id, envs.time)
    original.record_episodes(envs.mask(np.ones(ENV_COUNT)), envs.mask(np.arange(ENV_COUNT) % 3 == 0))
    state = original.state_dict()

    restored = MotionSampler.from_state_dict(library, state)
    for key, value in restored.state_dict().items():
        assert np.array_equal(value, state[key]), key
    restored.update()
    original.update()
    draws_restored = _draw(restored, _Envs(device), rounds=2)
    draws_original = _draw(original, _Envs(device), rounds=2)
    for a, b in zip(draws_restored, draws_original, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(restored.arrays.bin_failure_rate.numpy(), original.arrays.bin_failure_rate.numpy())


def test_state_dict_refuses_other_config_or_envs(library, device):
    """Loading into a sampler of another config or env count raises ValueError naming the difference."""
    state = MotionSampler(library, ENV_COUNT).state_dict()
    with pytest.raises(ValueError, match="config"):
        MotionSampler(library, ENV_COUNT, config=dataclasses.replace(SamplerConfig(), seed=1)).load_state_dict(state)
    with pytest.raises(ValueError, match="envs"):
        MotionSampler(library, 8).load_state_dict(state)
