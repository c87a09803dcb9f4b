"""The paper's data filter on retargeted clips: no interaction, at least 10 frames, physically trackable.

The first two rules are :func:`unitracker.motion.filter.filter_clips` (keywords on names and sources plus a user
exclusion list; the length bound). The third, the physical-feasibility pass, plays every remaining clip once
from its first frame in the tracking environment (:func:`unitracker.eval.sweep.sweep`, deterministic evaluation
settings of :func:`unitracker.eval.sweep.evaluation_config`) with a given policy, and drops the clips it cannot
track to their end (``success`` False: a fall, the 0.5 m keypoint-distance termination, or a guard). The paper
does this with its trained teacher; any policy works (the PD-replay baseline at stiff gains in the tests).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from unitracker.motion.clip import MotionClip
from unitracker.motion.filter import DroppedClip, FilterConfig, filter_clips

if TYPE_CHECKING:
    from unitracker.eval.metrics import ClipMetrics

__all__ = ["FeasibilityReport", "PaperFilterReport", "paper_filter", "physical_feasibility_filter"]

PolicyFactory = Callable[[Any], Callable]
"""Builds a policy (observation dict -> actions [E, 23]) for a :class:`unitracker.env.TrackingEnv`, e.g.
:func:`unitracker.eval.sweep.reference_replay_policy` or ``lambda env: policy_from_checkpoint(path, env)``."""


@dataclass(frozen=True)
class FeasibilityReport:
    """The outcome of :func:`physical_feasibility_filter`."""

    kept: tuple[MotionClip, ...]
    """Clips the policy tracked to their last frame, in input order."""
    dropped: tuple[DroppedClip, ...]
    """Clips it could not track, with the frame it failed at and the error by then."""
    metrics: tuple[ClipMetrics, ...]
    """The sweep's metrics of every clip, in input order."""

    def summary(self) -> str:
        """One line per dropped clip."""
        lines = [f"physically trackable: kept {len(self.kept)} clips, dropped {len(self.dropped)}"]
        lines += [f"  dropped {d.name}: {d.reason}" for d in self.dropped]
        return "\n".join(lines)


def physical_feasibility_filter(clips: Sequence[MotionClip], make_policy: PolicyFactory, *, env_config=None,
                                env_count: int | None = None, device: str | None = None) -> FeasibilityReport:
    """Drop the clips a policy cannot track (see the module docstring).

    Args:
        clips: 50 Hz clips with unique names.
        make_policy: Builds the policy for the env.
        env_config: Base :class:`unitracker.env.EnvConfig` (default ``teacher_env_config(env_count)``); it is made
            deterministic by :func:`unitracker.eval.sweep.evaluation_config`.
        env_count: Clips played at once (default: all of them).
        device: Warp/torch device (default: Warp's default device).

    Returns:
        Kept and dropped clips and every clip's metrics.
    """
    from unitracker.env import TrackingEnv, teacher_env_config
    from unitracker.eval.sweep import evaluation_config, sweep
    from unitracker.motion.library import MotionLibrary

    if not clips:
        return FeasibilityReport((), (), ())
    env_count = min(env_count or len(clips), len(clips))
    library = MotionLibrary.from_clips(list(clips), device=device)
    max_frames = int(max(c.frame_count for c in clips))
    config = evaluation_config(env_config or teacher_env_config(env_count), env_count, max_frames=max_frames)
    env = TrackingEnv(config, library, device=device)
    metrics = sweep(env, list(range(len(clips))), make_policy(env))
    kept, dropped = [], []
    for clip, m in zip(clips, metrics):
        if m.success:
            kept.append(clip)
        else:
            dropped.append(DroppedClip(clip.name, f"not trackable: the policy failed at frame {m.frames_tracked} of "
                                                  f"{m.frame_count} (MPKPE {m.mpkpe_mm:.0f} mm until then)"))
    return FeasibilityReport(tuple(kept), tuple(dropped), tuple(metrics))


@dataclass(frozen=True)
class PaperFilterReport:
    """The outcome of :func:`paper_filter`."""

    kept: tuple[MotionClip, ...]
    """Clips that passed every rule, in input order."""
    dropped: tuple[DroppedClip, ...]
    """Clips removed by a rule, with the reason (interaction/terrain keyword, user list, length, tracking)."""
    feasibility: FeasibilityReport | None
    """The physical pass's report (``None`` when it was not run)."""

    def summary(self) -> str:
        """One line per dropped clip."""
        lines = [f"kept {len(self.kept)} clips, dropped {len(self.dropped)}"]
        lines += [f"  dropped {d.name}: {d.reason}" for d in self.dropped]
        return "\n".join(lines)


def paper_filter(clips: Sequence[MotionClip], *, config: FilterConfig = FilterConfig(),
                 make_policy: PolicyFactory | None = None, env_config=None, env_count: int | None = None,
                 device: str | None = None) -> PaperFilterReport:
    """The name/length filter, then (given a policy) the physical-feasibility pass on what it kept."""
    named = filter_clips(clips, config=config)
    if make_policy is None or not named.kept:
        return PaperFilterReport(named.kept, named.dropped, None)
    physical = physical_feasibility_filter(named.kept, make_policy, env_config=env_config, env_count=env_count,
                                           device=device)
    order = {c.name: i for i, c in enumerate(clips)}
    dropped = sorted(named.dropped + physical.dropped, key=lambda d: order[d.name])
    return PaperFilterReport(physical.kept, tuple(dropped), physical)
