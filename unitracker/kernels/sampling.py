"""Kernels of the start sampler: reference state initialisation draws and per-bin failure statistics.

Start times are grouped into *bins*. Bin ``b`` belongs to clip ``bin_clip[b]`` and holds the clip-local start frames
``bin_frame_first[b] .. bin_frame_first[b] + bin_frame_span[b] - 1`` (each span >= 1). A draw picks a bin by inverse
CDF (binary search in ``bin_cdf``), then a frame uniformly inside it, so every start lies on a frame of its own clip.
:class:`unitracker.env.sampler.MotionSampler` builds the bins and documents the weights; the functions here launch
on its :class:`SamplerArrays`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from unitracker.kernels.math import rng_state

__all__ = [
    "SCAN_CHUNK",
    "START_PURPOSE",
    "SamplerArrays",
    "cdf_search",
    "record_episodes",
    "sample_starts",
    "update_bin_cdf",
]

START_PURPOSE = 0x5354
"""Purpose key of start draws in :func:`unitracker.kernels.math.rng_state`."""

SCAN_CHUNK = 256
"""Bins summed serially by one thread of the CDF scan; scratch for ``n`` bins is ``ceil(n / SCAN_CHUNK) + 1``."""


@dataclass(frozen=True)
class SamplerArrays:
    """The start sampler's device arrays: bin layout, failure statistics, CDF, per-env state and scratch."""

    # Bin layout:
    bin_clip: wp.array[wp.int32]
    """Clip of each bin, shape [bin_count]."""
    bin_frame_first: wp.array[wp.int32]
    """First clip-local start frame of each bin, shape [bin_count]."""
    bin_frame_span: wp.array[wp.int32]
    """Start frames in each bin (>= 1), shape [bin_count]."""
    bin_mass: wp.array[float]
    """``m_b``: start frames in each bin times its clip's weight, shape [bin_count]."""
    bin_prior_cdf: wp.array[float]
    """Inclusive CDF of the prior, shape [bin_count], last entry 1."""
    # Statistics:
    bin_failure_rate: wp.array[float]
    """EMA failure rate per bin in [0, 1], shape [bin_count]."""
    bin_episode_count: wp.array[wp.int32]
    """Episodes ended per bin since the last update, shape [bin_count]."""
    bin_failure_count: wp.array[wp.int32]
    """Failed episodes per bin since the last update, shape [bin_count]."""
    bin_cdf: wp.array[float]
    """Inclusive CDF the draws use (non-decreasing, last entry the total), shape [bin_count]."""
    # Per env:
    env_start_bin: wp.array[wp.int32]
    """Bin each env's episode started in (``-1``: none, or already counted), shape [env_count]."""
    env_draw_count: wp.array[wp.int32]
    """Start draws so far per env (its RNG counter), shape [env_count]."""
    # Scratch of the CDF scan:
    bin_partial_cdf: wp.array[float]
    """``rate · m`` sums within each chunk, shape [bin_count]."""
    chunk_total: wp.array[float]
    """Chunk offsets and the total, shape [ceil(bin_count / SCAN_CHUNK) + 1]."""

    @classmethod
    def allocate(cls, layout: dict[str, np.ndarray], env_count: int, device) -> SamplerArrays:
        """Arrays for the bins of ``layout`` (``bin_clip``, ``bin_frame_first``, ``bin_frame_span``, ``bin_mass``,
        ``bin_prior_cdf``): zero statistics, the prior as the CDF, no start bin, no draws."""
        bin_count = int(layout["bin_clip"].shape[0])
        prior_cdf = wp.array(layout["bin_prior_cdf"], dtype=wp.float32, device=device)
        return cls(
            bin_clip=wp.array(layout["bin_clip"], dtype=wp.int32, device=device),
            bin_frame_first=wp.array(layout["bin_frame_first"], dtype=wp.int32, device=device),
            bin_frame_span=wp.array(layout["bin_frame_span"], dtype=wp.int32, device=device),
            bin_mass=wp.array(layout["bin_mass"], dtype=wp.float32, device=device),
            bin_prior_cdf=prior_cdf,
            bin_failure_rate=wp.zeros(bin_count, dtype=wp.float32, device=device),
            bin_episode_count=wp.zeros(bin_count, dtype=wp.int32, device=device),
            bin_failure_count=wp.zeros(bin_count, dtype=wp.int32, device=device),
            bin_cdf=wp.clone(prior_cdf),
            env_start_bin=wp.full(env_count, -1, dtype=wp.int32, device=device),
            env_draw_count=wp.zeros(env_count, dtype=wp.int32, device=device),
            bin_partial_cdf=wp.zeros(bin_count, dtype=wp.float32, device=device),
            chunk_total=wp.zeros((bin_count + SCAN_CHUNK - 1) // SCAN_CHUNK + 1, dtype=wp.float32, device=device),
        )

    @property
    def bin_count(self) -> int:
        return self.bin_clip.shape[0]


@wp.func
def cdf_search(cdf: wp.array[float], value: float):
    """Smallest index ``b`` with ``cdf[b] > value`` in a non-decreasing array (the last index if none is).

    Entries of zero probability (``cdf[b] == cdf[b - 1]``) are never returned for ``value < cdf[-1]``.
    """
    lo = int(0)
    hi = cdf.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[mid] > value:
            hi = mid
        else:
            lo = mid + 1
    return lo


@wp.kernel
def _sample_starts(
    # Sampler:
    seed: int,
    clip_fps: wp.array[float],
    bin_clip: wp.array[wp.int32],
    bin_frame_first: wp.array[wp.int32],
    bin_frame_span: wp.array[wp.int32],
    bin_cdf: wp.array[float],
    # In:
    env_mask_in: wp.array[wp.bool],
    env_draw_count_in: wp.array[wp.int32],
    # Out:
    ref_clip_id_out: wp.array[wp.int32],
    ref_time_out: wp.array[wp.float64],
    env_start_bin_out: wp.array[wp.int32],
    env_draw_count_out: wp.array[wp.int32],
):
    env = wp.tid()
    if not env_mask_in[env]:
        return
    counter = env_draw_count_in[env]
    state = rng_state(seed, env, counter, START_PURPOSE)
    b = cdf_search(bin_cdf, wp.randf(state) * bin_cdf[bin_cdf.shape[0] - 1])
    span = bin_frame_span[b]
    frame = bin_frame_first[b] + wp.min(int(wp.randf(state) * float(span)), span - 1)
    clip = bin_clip[b]
    ref_clip_id_out[env] = clip
    ref_time_out[env] = wp.float64(frame) / wp.float64(clip_fps[clip])
    env_start_bin_out[env] = b
    env_draw_count_out[env] = counter + 1


def sample_starts(s: SamplerArrays, seed: int, clip_fps: wp.array, env_mask: wp.array, ref_clip_id: wp.array,
                  ref_time: wp.array) -> None:
    """Draw a (clip, start time) for every env of ``env_mask``; other envs are left untouched.

    Env ``e`` draws from the random state keyed by ``(seed, e, s.env_draw_count[e], START_PURPOSE)`` and then
    increments its counter, so replays of a captured graph draw afresh and no env's draws depend on another's.

    Args:
        s: The sampler's arrays; ``s.env_start_bin`` gets the bin each env started in.
        seed: The sampler's seed.
        clip_fps: Frame rate of each clip [Hz], shape [clip_count], float32.
        env_mask: Envs to draw for, shape [env_count], bool.
        ref_clip_id: Out: clip index per env, shape [env_count], int32.
        ref_time: Out: start time [s] (on a frame of the clip), shape [env_count], float64.
    """
    wp.launch(
        _sample_starts, dim=env_mask.shape[0],
        inputs=[seed, clip_fps, s.bin_clip, s.bin_frame_first, s.bin_frame_span, s.bin_cdf, env_mask,
                s.env_draw_count],
        outputs=[ref_clip_id, ref_time, s.env_start_bin, s.env_draw_count],
        device=env_mask.device,
    )


@wp.kernel
def _record_episodes(
    # In:
    env_done_in: wp.array[wp.bool],
    env_failed_in: wp.array[wp.bool],
    env_start_bin_in: wp.array[wp.int32],
    # Out:
    bin_episode_count_out: wp.array[wp.int32],
    bin_failure_count_out: wp.array[wp.int32],
    env_start_bin_out: wp.array[wp.int32],
):
    env = wp.tid()
    b = env_start_bin_in[env]
    if not env_done_in[env] or b < 0:
        return
    wp.atomic_add(bin_episode_count_out, b, 1)
    if env_failed_in[env]:
        wp.atomic_add(bin_failure_count_out, b, 1)
    env_start_bin_out[env] = -1  # counted once: a second call before the next draw adds nothing


def record_episodes(s: SamplerArrays, env_done: wp.array, env_failed: wp.array) -> None:
    """Count the episodes that ended this step into the bins they started in (atomic adds).

    Adds to ``s.bin_episode_count`` and ``s.bin_failure_count``, and sets ``s.env_start_bin`` to ``-1`` for the envs
    counted, so a second call before the next draw adds nothing.

    Args:
        s: The sampler's arrays.
        env_done: Episode ended (failure or time-out), shape [env_count], bool.
        env_failed: Episode ended by a failure (early termination, not a time-out), shape [env_count], bool.
    """
    wp.launch(_record_episodes, dim=env_done.shape[0], inputs=[env_done, env_failed, s.env_start_bin],
              outputs=[s.bin_episode_count, s.bin_failure_count, s.env_start_bin], device=env_done.device)


@wp.kernel
def _update_failure_rate(
    # Sampler:
    failure_ema_weight: float,
    # In:
    bin_episode_count_in: wp.array[wp.int32],
    bin_failure_count_in: wp.array[wp.int32],
    bin_failure_rate_in: wp.array[float],
    # Out:
    bin_failure_rate_out: wp.array[float],
    bin_episode_count_out: wp.array[wp.int32],
    bin_failure_count_out: wp.array[wp.int32],
):
    b = wp.tid()
    n = bin_episode_count_in[b]
    if n > 0:
        keep = wp.pow(1.0 - failure_ema_weight, float(n))
        observed = float(bin_failure_count_in[b]) / float(n)
        bin_failure_rate_out[b] = keep * bin_failure_rate_in[b] + (1.0 - keep) * observed
    bin_episode_count_out[b] = 0
    bin_failure_count_out[b] = 0


@wp.kernel
def _scan_chunks(
    # In:
    bin_failure_rate_in: wp.array[float],
    bin_mass_in: wp.array[float],
    # Out:
    bin_partial_cdf_out: wp.array[float],
    chunk_total_out: wp.array[float],
):
    chunk = wp.tid()
    first = chunk * SCAN_CHUNK
    stop = wp.min(first + SCAN_CHUNK, bin_failure_rate_in.shape[0])
    running = float(0.0)
    for b in range(first, stop):
        # Failure mass per start frame: a clip's short last bin weighs by its frames, not as a whole bin.
        running += bin_failure_rate_in[b] * bin_mass_in[b]
        bin_partial_cdf_out[b] = running
    chunk_total_out[chunk] = running


@wp.kernel
def _chunk_offsets(
    # In:
    chunk_count: int,
    # Out:
    chunk_total_out: wp.array[float],
):
    # One thread: turns the chunk totals into exclusive offsets, the grand total in the extra last slot.
    running = float(0.0)
    for chunk in range(chunk_count):
        total = chunk_total_out[chunk]
        chunk_total_out[chunk] = running
        running += total
    chunk_total_out[chunk_count] = running


@wp.kernel
def _mix_cdf(
    # Sampler:
    uniform_ratio: float,
    bin_prior_cdf: wp.array[float],
    # In:
    bin_partial_cdf_in: wp.array[float],
    chunk_offset_in: wp.array[float],
    # Out:
    bin_cdf_out: wp.array[float],
):
    b = wp.tid()
    total = chunk_offset_in[chunk_offset_in.shape[0] - 1]
    prior = bin_prior_cdf[b]
    if total > 0.0:
        failure_cdf = chunk_offset_in[b // SCAN_CHUNK] + bin_partial_cdf_in[b]
        bin_cdf_out[b] = uniform_ratio * prior + (1.0 - uniform_ratio) * (failure_cdf / total)
    else:
        bin_cdf_out[b] = prior


def update_bin_cdf(s: SamplerArrays, failure_ema_weight: float, uniform_ratio: float) -> None:
    """Fold the counted episodes into the per-bin failure rates, clear the counts, and rebuild ``s.bin_cdf``.

    For a bin with ``n > 0`` episodes, ``f`` of them failed: ``rate ← (1 - w)^n · rate + (1 - (1 - w)^n) · f / n``
    (``n`` single-episode EMA steps of weight ``w``, applied to their mean). Then
    ``p_b = u · prior_b + (1 - u) · rate_b · m_b / Σ rate · m``, or ``p_b = prior_b`` while no bin has failed, is
    written as the inclusive CDF. The sum runs in a fixed order (chunks of :data:`SCAN_CHUNK` bins, then the chunk
    totals), so the CDF is bitwise the same on every device and run. Device work only: no host sync and no allocation
    (``wp.utils.array_scan`` would allocate CUB scratch on CUDA each call).

    Args:
        s: The sampler's arrays.
        failure_ema_weight: ``w``, the weight of one episode's outcome, in (0, 1].
        uniform_ratio: ``u``, the probability mass kept on the prior, in [0, 1] (1 gives the prior alone).
    """
    device = s.bin_cdf.device
    bin_count = s.bin_count
    chunk_count = s.chunk_total.shape[0] - 1
    if chunk_count != (bin_count + SCAN_CHUNK - 1) // SCAN_CHUNK:
        raise ValueError(f"chunk_total needs {(bin_count + SCAN_CHUNK - 1) // SCAN_CHUNK + 1} entries for "
                         f"{bin_count} bins, got {s.chunk_total.shape[0]}")
    wp.launch(_update_failure_rate, dim=bin_count,
              inputs=[failure_ema_weight, s.bin_episode_count, s.bin_failure_count, s.bin_failure_rate],
              outputs=[s.bin_failure_rate, s.bin_episode_count, s.bin_failure_count], device=device)
    wp.launch(_scan_chunks, dim=chunk_count, inputs=[s.bin_failure_rate, s.bin_mass],
              outputs=[s.bin_partial_cdf, s.chunk_total], device=device)
    wp.launch(_chunk_offsets, dim=1, inputs=[chunk_count], outputs=[s.chunk_total], device=device)
    wp.launch(_mix_cdf, dim=bin_count, inputs=[uniform_ratio, s.bin_prior_cdf, s.bin_partial_cdf, s.chunk_total],
              outputs=[s.bin_cdf], device=device)
