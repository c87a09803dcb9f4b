"""Watch a policy track chosen clips in Newton's viewer, each robot beside its reference ghost.

    python train/play.py                                             # the shipped student, a window or a USD file
    python train/play.py --checkpoint checkpoints/teacher.pt --clips proc/kick/001 proc/turn/002 --viewer gl --loop
    python train/play.py --viewer usd --out out/play.usdc            # a recording, no display needed
    python train/play.py --viewer rerun --out out/play.rrd           # a Rerun recording (needs rerun-sdk)
    python train/play.py --replay --gain-scale 10                    # PD replay of the reference instead

Every clip starts from its first frame and plays once to the longest clip's end (a robot that fails plays on), as in
``train/export_usd.py``. ``--viewer auto`` opens Newton's GL window (``newton.viewer.ViewerGL``) where a display
exists and ``pyglet`` is installed, and otherwise writes a USD rollout with mesh ghosts
(:class:`unitracker.export.rollout.EnvRecorder`) to ``--out``. In the window and in Rerun the ghost is the
reference's bodies and bones. Prints each clip's outcome and, as its last line, ``{"viewer", "out", "frames"}``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import torch
import tyro
import warp as wp

from unitracker.motion.dataset import DatasetConfig


@dataclass(frozen=True)
class Args:
    checkpoint: Path = Path("checkpoints/student.pt")
    """A policy checkpoint (teacher, student or adapted; default: the shipped student)."""
    replay: bool = False
    """Instead of the checkpoint, PD targets set to the reference act (the baseline)."""
    clips: tuple[str, ...] = ("proc/squat/000", "proc/kick/001")
    """Clip names of the default dataset (``unitracker dataset list``); one robot each."""
    viewer: Literal["auto", "gl", "usd", "rerun"] = "auto"
    """Where to watch: Newton's GL window, a USD rollout file, a Rerun recording (``auto``: the window where a
    display exists, else USD)."""
    out: Path = Path("out/play.usdc")
    """The recording of ``usd`` (.usd, .usda, .usdc) or ``rerun`` (saved as .rrd)."""
    spacing: float = 1.5
    """Display distance [m] between neighbouring robots."""
    loop: bool = False
    """In a window: play the clips again (from their first frames) until the window is closed."""
    device: str = "cpu"
    """Warp and torch device."""
    gain_scale: float = 1.0
    """PD gain multiplier of ``--replay`` (it stands only with stiff gains, e.g. 10); a checkpoint uses its own."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The clips (``--seed-count``, ``--real``, ``--motions``, ...)."""


def make_viewer(kind: str, out: Path):
    """A Newton viewer of ``kind`` (``gl`` or ``rerun``), or None for ``usd`` (recorded by unitracker's writer)."""
    import newton.viewer

    if kind == "gl":
        return newton.viewer.ViewerGL()
    if kind == "rerun":
        out.parent.mkdir(parents=True, exist_ok=True)
        return newton.viewer.ViewerRerun(serve_web_viewer=False, record_to_rrd=str(out.with_suffix(".rrd")))
    return None


def main(args: Args, *, viewer=None) -> dict:
    """Play the clips; ``viewer`` (a Newton viewer) overrides ``--viewer``. Returns the last line's record."""
    from unitracker.eval.policies import policy_from_checkpoint
    from unitracker.eval.sweep import evaluation_env, reference_replay_policy, sweep
    from unitracker.export.rollout import EnvRecorder
    from unitracker.export.viewer import ViewerClosed, ViewerHook, display_available
    from unitracker.motion.dataset import default_dataset
    from unitracker.motion.library import MotionLibrary

    torch.set_flush_denormal(True)
    wp.config.log_level = logging.WARNING  # no Warp banner, no per-module load lines
    kind = args.viewer
    if viewer is not None:
        kind = type(viewer).__name__
    elif kind == "auto":
        kind = "gl" if display_available() else "usd"
    dataset = default_dataset(args.dataset)
    try:
        clips = dataset.named(args.clips)
    except KeyError as e:
        raise SystemExit(f"unknown clips {e.args[0]}; see unitracker dataset list") from None
    library = MotionLibrary.from_clips(clips, device=args.device)
    env = evaluation_env(library, len(clips), device=args.device, checkpoint=None if args.replay else args.checkpoint,
                         gain_scale=args.gain_scale)
    policy = reference_replay_policy(env) if args.replay else policy_from_checkpoint(args.checkpoint, env)

    viewer = viewer if viewer is not None else make_viewer(kind, args.out)
    if viewer is None:
        hook = EnvRecorder(args.out, len(clips), list(library.clip_names), fps=1.0 / env.config.reference.step_dt)
    else:
        hook = ViewerHook(viewer, env, spacing=args.spacing, fps=1.0 / env.config.reference.step_dt,
                          realtime=kind == "gl")
    metrics = []
    try:
        metrics = sweep(env, list(range(len(clips))), policy, on_step=hook, progress="play")
        while args.loop and viewer is not None:
            sweep(env, list(range(len(clips))), policy, on_step=hook)
    except ViewerClosed:
        print("viewer closed")
    for m in metrics:
        print(f"{m.name}: {'tracked' if m.success else 'failed'} after {m.frames_tracked} of {m.frame_count} "
              f"frames, MPKPE {m.mpkpe_mm:.1f} mm")
    if viewer is None:
        path, frames = hook.close()
        out = str(path)
        print(f"wrote {path}: {frames} frames, {path.stat().st_size / 1e6:.2f} MB (usdview, Omniverse, Blender)")
    else:
        frames = hook.close()
        out = str(args.out.with_suffix(".rrd")) if kind == "rerun" else None
    record = {"viewer": kind, "out": out, "frames": frames}
    print(json.dumps(record))
    return record


if __name__ == "__main__":
    main(tyro.cli(Args))
