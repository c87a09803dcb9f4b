"""Deterministic evaluation sweeps: every clip of a split played from its first frame, no randomisation or noise.

Clips are played in batches of up to ``env_count`` envs, env ``i`` of a batch on clip ``i``. Each env is read from
its reset (frame 0) until its first done: a failure ends it as failed (a non-finite state's frame is left out, so
one diverged clip cannot turn the pooled metrics into NaN); reaching the clip's last frame ends it as tracked. The
frames read feed :func:`unitracker.eval.metrics.evaluate_clip`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from unitracker import robot
from unitracker.env.config import EnvConfig, RandomizationConfig
from unitracker.eval.metrics import ClipMetrics, evaluate_clip, heading_yaw
from unitracker.kernels.terminations import DoneReason, failure_name

__all__ = ["evaluation_config", "evaluation_env", "reference_replay_policy", "spread_indices", "sweep",
           "sweep_evaluator"]

_INVALID = int(DoneReason.NONFINITE_ACTION | DoneReason.NONFINITE | DoneReason.OVERFLOW)

Policy = Callable[[dict], "object"]
"""Maps the env's observation dict to actions, a [E, 23] torch tensor."""


def evaluation_config(base: EnvConfig, env_count: int, *, max_frames: int, noise_level: int = 0) -> EnvConfig:
    """``base`` made deterministic for evaluation: no randomisation, given noise level, no auto-reset, no time limit
    before ``max_frames``, early termination on (it defines failure)."""
    return dataclasses.replace(
        base,
        sim=dataclasses.replace(base.sim, world_count=env_count),
        randomization=RandomizationConfig(seed=base.randomization.seed),
        obs=dataclasses.replace(base.obs, noise_level=noise_level),
        termination=dataclasses.replace(base.termination, early_termination=True, max_episode_steps=max_frames + 1),
        auto_reset=False,
    )


def evaluation_env(library, env_count: int, *, device: str, checkpoint=None, gain_scale: float | None = None,
                   noise_level: int = 0):
    """A :class:`unitracker.env.TrackingEnv` of ``env_count`` envs that evaluates the clips of ``library``
    (:func:`evaluation_config`, episodes as long as its longest clip) with the teacher's settings at ``gain_scale``
    (default: the config's), or those a ``checkpoint`` was trained with (its windows, gains and action scale)."""
    from unitracker.env import TrackingEnv, teacher_env_config
    from unitracker.learn.checkpoint import trained_env_config

    base = teacher_env_config(env_count) if gain_scale is None else teacher_env_config(env_count, gain_scale=gain_scale)
    if checkpoint is not None:
        base = trained_env_config(base, checkpoint)
    config = evaluation_config(base, env_count, max_frames=int(library.clip_frame_count.numpy().max()),
                               noise_level=noise_level)
    return TrackingEnv(config, library, device=device)


def reference_replay_policy(env) -> Policy:
    """The no-learning baseline: PD targets set to the next reference frame's joint positions."""
    import torch

    actuated = torch.as_tensor(robot.actuated_indices(), device=env.action.device)
    default = torch.as_tensor([robot.DEFAULT_JOINT_POS.get(j, 0.0) for j in robot.ACTUATED_JOINT_NAMES],
                              device=env.action.device)
    scale = torch.as_tensor([robot.ACTION_SCALE[j] * env.config.action.scale_multiplier
                             for j in robot.ACTUATED_JOINT_NAMES], device=env.action.device)
    import warp as wp

    ref_joint_pos = wp.to_torch(env.reference.ref_joint_pos)

    def policy(obs: dict):
        return (ref_joint_pos[:, 1, actuated] - default) / scale

    return policy


def sweep(env, clip_indices: list[int], policy: Policy, *, on_step: Callable | None = None,
          progress: str | None = None) -> list[ClipMetrics]:
    """Play every clip of ``clip_indices`` (library indices) once from its start and measure it.

    Args:
        env: A :class:`unitracker.env.TrackingEnv` built with :func:`evaluation_config`.
        clip_indices: Clips of ``env.library`` to play.
        policy: Observation dict -> actions.
        on_step: Called after reset and after every step with ``(env, batch_clip_indices)`` (e.g. a USD recorder).
        progress: Label of a tqdm bar over the sweep's control steps (on stderr); ``None``: no bar.

    Returns:
        One :class:`ClipMetrics` per clip, in the order given.
    """
    import torch

    if env.config.auto_reset:
        raise ValueError("evaluate with auto_reset off (see evaluation_config)")
    library, reference = env.library, env.reference
    keypoints = list(env.sim.layout.keypoint_body_indices)
    actuated = robot.actuated_indices()
    frame_counts = library.clip_frame_count.numpy()
    fps = library.clip_fps.numpy()
    results: dict[int, ClipMetrics] = {}
    views = env.sim.torch_views()
    starts = range(0, len(clip_indices), env.env_count)
    bar = None
    if progress is not None:
        from tqdm import tqdm

        total = sum(int(max(frame_counts[c] for c in clip_indices[s:s + env.env_count])) - 1 for s in starts)
        bar = tqdm(total=total, desc=progress, unit="step", leave=False)
    for start in starts:
        batch = clip_indices[start:start + env.env_count]
        envs = np.arange(len(batch))
        env.reset_envs(envs, clip_ids=batch)
        records = {k: [] for k in ("body", "ref_body", "ref_yaw", "joint_vel", "ref_joint_vel")}
        failure = [""] * len(batch)
        ended = np.zeros(len(batch), dtype=bool)
        horizon = int(max(frame_counts[c] for c in batch))
        last_frame = np.full(len(batch), horizon - 1)

        # The reference's current frame (window slot 0) is sliced before it is copied to the host, not after.
        reference_now = (reference.ref_body_pos_w[:, 0], reference.ref_body_quat_w[:, 0, 0],
                         reference.ref_joint_vel[:, 0])

        def record():
            ref_body_pos, ref_root_quat, ref_joint_vel = (array.numpy()[envs] for array in reference_now)
            records["body"].append(env.robot.body_pos_w.numpy()[envs][:, keypoints].copy())
            records["ref_body"].append(ref_body_pos[:, keypoints])
            records["ref_yaw"].append(heading_yaw(ref_root_quat))
            records["joint_vel"].append(views.hinge_vel.cpu().numpy()[envs].copy())
            records["ref_joint_vel"].append(ref_joint_vel[:, actuated])

        record()
        if on_step is not None:
            on_step(env, batch)
        with torch.no_grad():
            for step in range(1, horizon):
                env.step(policy(env.obs))
                if bar is not None:
                    bar.update(1)
                record()
                if on_step is not None:
                    on_step(env, batch)
                reasons = env.done_reason.cpu().numpy()[envs]
                newly = ~ended & (reasons != 0)
                for i in np.flatnonzero(newly):
                    failure[i] = failure_name(int(reasons[i]))
                    # A non-finite or overflowed state is not a pose to measure: the clip ends on the frame before.
                    last_frame[i] = step - 1 if reasons[i] & _INVALID else step
                ended |= newly
                if ended.all():
                    if bar is not None:
                        bar.update(horizon - 1 - step)  # the batch's steps not played
                    break
        stacked = {k: np.stack(v, axis=1) for k, v in records.items()}  # [env, frame, ...]
        for i, clip in enumerate(batch):
            frames = min(int(last_frame[i]) + 1, int(frame_counts[clip]))
            results[clip] = evaluate_clip(
                library.clip_names[clip], body_pos_w=stacked["body"][i, :frames],
                ref_body_pos_w=stacked["ref_body"][i, :frames], joint_vel=stacked["joint_vel"][i, :frames],
                ref_joint_vel=stacked["ref_joint_vel"][i, :frames], fps=float(fps[clip]),
                frame_count=int(frame_counts[clip]), failure=failure[i], ref_yaw=stacked["ref_yaw"][i, :frames])
    if bar is not None:
        bar.close()
    return [results[c] for c in clip_indices]


def spread_indices(total: int, count: int) -> list[int]:
    """``min(count, total)`` distinct indices in ``[0, total)`` spread evenly from the first on."""
    count = min(count, total)
    return [index * total // count for index in range(count)]


def sweep_evaluator(train_env, library, clip_count: int, *, noise_level: int = 0):
    """Periodic evaluation of a training run: ``clip_count`` clips spread evenly over ``library`` on a separate
    deterministic env (:func:`evaluation_config` of the training env's config).

    The clips are every ``clip_count``-th of the library's order, not its first ones: a library lists its clips by
    family, so a prefix would score only the first few families (for the default dataset the three easiest).

    Returns:
        ``run(prefix, policy) -> {f"{prefix}/success_rate", .../mpkpe_mm, .../vel_dist, .../acc_dist,
        .../mpkpe_local_mm, .../frames_tracked, .../root_drift_m}``: the summary metrics, the fraction of all the
        clips' frames tracked before an episode ended, and the mean root drift [m] on the clips' last tracked frames
        (the two show progress on clips that do not succeed yet); when the clips span several evaluation groups,
        also ``f"{prefix}_<group>/success_rate"`` and ``.../mpkpe_mm`` per group.
    """
    from unitracker.env import TrackingEnv
    from unitracker.eval.metrics import summarize
    from unitracker.motion.corpus import evaluation_group_of_clip

    clips = spread_indices(library.clip_count, clip_count)
    max_frames = int(library.clip_frame_count.numpy()[clips].max())
    env = TrackingEnv(evaluation_config(train_env.config, len(clips), max_frames=max_frames, noise_level=noise_level),
                      library, device=str(train_env.device))

    groups: dict[str, list[int]] = {}
    for position, clip in enumerate(clips):
        groups.setdefault(evaluation_group_of_clip(library.clip_names[clip]), []).append(position)

    def run(prefix: str, policy: Policy) -> dict[str, float]:
        metrics = sweep(env, clips, policy)
        summary = summarize(metrics)
        tracked = sum(m.frames_tracked for m in metrics) / sum(m.frame_count for m in metrics)
        out = {f"{prefix}/success_rate": summary.success_rate, f"{prefix}/mpkpe_mm": summary.mpkpe_mm,
               f"{prefix}/vel_dist": summary.vel_dist, f"{prefix}/acc_dist": summary.acc_dist,
               f"{prefix}/mpkpe_local_mm": summary.mpkpe_local_mm, f"{prefix}/frames_tracked": tracked,
               f"{prefix}/root_drift_m": sum(m.root_drift_m for m in metrics) / len(metrics)}
        if len(groups) > 1:  # the time-to-quality curve of each evaluation group
            for group, positions in groups.items():
                part = summarize([metrics[i] for i in positions])
                key = group.replace(" ", "_")
                out[f"{prefix}_{key}/success_rate"] = part.success_rate
                out[f"{prefix}_{key}/mpkpe_mm"] = part.mpkpe_mm
        return out

    return run
