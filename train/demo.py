"""The end-to-end demo on the embedded procedural motions, no download: the shipped tracker on the test clips.

    python train/demo.py                                   # CPU: Newton, the PD baseline, MuJoCo, USD, PNG, mp4
    python train/demo.py --checkpoint runs/student/cvae_latent64_future5_kl0.1_noise0/checkpoint.pt --clip-count 8

The policy is ``--checkpoint``, by default the shipped one: ``checkpoints/student.pt`` when present (deployable),
else ``checkpoints/teacher.pt`` (privileged observations: Newton only). Steps:

1. Newton (Warp on ``--device``): every clip played once from its first frame, deterministic (no randomisation or
   noise), the policy's mean action; the same clips under plain PD replay as the baseline; per-family table of
   success rate and MPKPE for both; a USD rollout of the first clips with their reference ghosts, a strip
   of the first clip's frames with its ghost (``strip.png``); ``clips.csv``, ``summary.json`` and ``summary.png``
   under ``<out-dir>/newton``.
2. MuJoCo, for a deployable policy: exported to ONNX (``train/export.py``: contract in the file, parity-checked),
   then played in plain MuJoCo on the same clips with observations built from MuJoCo's state
   (``train/sim2sim.py``), with the per-clip Newton-vs-MuJoCo gap table and an mp4 of the first clip with its
   reference ghost (needs an offscreen GL context: ``MUJOCO_GL=egl`` is used unless set).

The last line printed is JSON: ``{"policy", "newton": {...}, "pd_replay": {...}, "mujoco": {...} | null}``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro
import warp as wp

from unitracker import checks

import export as export_script  # the sibling scripts: train/ is on the path when a script runs
import sim2sim as sim2sim_script

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"


@dataclass(frozen=True)
class Args:
    checkpoint: Path | None = None
    """Policy checkpoint (None: ``checkpoints/student.pt`` if present, else ``checkpoints/teacher.pt``)."""
    split: Literal["train", "test"] = "test"
    """Which split of the embedded dataset."""
    clip_count: int | None = None
    """Play only the first clips of the split."""
    device: str = checks.AUTO_DEVICE
    """Torch and Warp device: ``auto`` (the GPU where one is available, else the CPU), ``cpu``, ``cuda``."""
    env_count: int = 64
    """Envs stepped together in Newton; clips are played in batches of this size."""
    seed_count: int = 25
    """Generator seeds per family (the embedded dataset has 25)."""
    baseline: bool = True
    """Also play the clips under plain PD replay (the baseline a tracker must beat)."""
    mujoco: bool = True
    """For a deployable policy: export to ONNX and play it in plain MuJoCo."""
    video: bool = True
    """Render the first clip in MuJoCo to an mp4."""
    usd_robots: int = 4
    """Clips recorded into the USD rollout (0: none)."""
    out_dir: Path = Path("out/demo")
    """Where everything is written."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def shipped_checkpoint() -> Path:
    """The shipped policy: the student when one is shipped, else the teacher."""
    for name in ("student.pt", "teacher.pt"):
        if (SHIPPED / name).is_file():
            return SHIPPED / name
    raise SystemExit(f"no shipped policy under {SHIPPED}")


def is_deployable(checkpoint: Path) -> bool:
    """Whether the checkpoint acts on deployable observations (a student or an adapted student)."""
    from unitracker.learn.checkpoint import checkpoint_kind

    return checkpoint_kind(checkpoint) != "teacher"


def main(args: Args) -> None:
    args = dataclasses.replace(args, device=checks.resolve_device(args.device))
    checks.require_positive(env_count=args.env_count, clip_count=args.clip_count)
    checks.require_non_negative(seed_count=args.seed_count, usd_robots=args.usd_robots)
    checks.require_file("checkpoint", args.checkpoint)
    checks.require_writable_dir("out_dir", args.out_dir)
    if args.mujoco and args.video:
        from unitracker.eval.offscreen import prefer_egl

        prefer_egl()
    from unitracker.eval.metrics import summarize
    from unitracker.eval.policies import policy_from_checkpoint
    from unitracker.eval.report import group_table, summary_line, write_report
    from unitracker.eval.sweep import evaluation_env, reference_replay_policy, sweep
    from unitracker.eval.figures import save_pose_strip
    from unitracker.export.rollout import EnvRecorder, PoseRecorder
    from unitracker.export.viewer import viewer_bones
    from unitracker.motion.dataset import DatasetConfig, Split, default_dataset
    from unitracker.motion.library import MotionLibrary

    torch.set_flush_denormal(True)
    wp.config.log_level = logging.WARNING  # no Warp banner, no per-module load lines
    checkpoint = args.checkpoint or shipped_checkpoint()
    deployable = is_deployable(checkpoint)
    dataset = default_dataset(DatasetConfig(seed_count=args.seed_count, real=False))  # embedded only: no download
    clips = dataset.split_clips(Split(args.split))[:args.clip_count]
    families = {clip.name: dataset.manifest.entry(clip.name).family for clip in clips}
    print(f"policy {checkpoint} ({'deployable' if deployable else 'privileged teacher: Newton only'}); "
          f"{args.split} split: {len(clips)} clips, {sum(c.duration for c in clips):.0f} s of motion")

    library = MotionLibrary.from_clips(clips, device=args.device)
    env_count = min(args.env_count, len(clips))
    env = evaluation_env(library, env_count, device=args.device, checkpoint=checkpoint)
    clip_indices = list(range(len(clips)))
    robots = min(args.usd_robots, env_count)
    recorder = EnvRecorder(args.out_dir / "rollout.usdc", robots, list(library.clip_names)) if robots else None
    poses = PoseRecorder()

    def on_step(env, batch):
        poses(env, batch)
        if recorder is not None:
            recorder(env, batch)

    start = time.perf_counter()
    tracked = sweep(env, clip_indices, policy_from_checkpoint(checkpoint, env), on_step=on_step, progress="newton")
    seconds = time.perf_counter() - start
    if recorder is not None:
        path, frames = recorder.close()
        print(f"wrote {path} ({frames} frames of {robots} robots and their reference ghosts)")
    strip = save_pose_strip(args.out_dir / "strip.png", poses.body_pos_w, poses.ref_body_pos_w,
                            viewer_bones(env.sim.model), fps=1.0 / env.config.reference.step_dt,
                            title=f"{checkpoint.name} on {clips[0].name} in Newton")
    print(f"wrote {strip}")
    for path in write_report(args.out_dir / "newton", tracked, families,
                             title=f"{checkpoint.name} in Newton on {args.split} ({len(clips)} clips)"):
        print(f"wrote {path}")
    steps = sum(m.frames_tracked for m in tracked)
    print(f"Newton: {steps} env-steps in {seconds:.1f} s ({steps / seconds:,.0f} env-steps/s, {env_count} envs on "
          f"{args.device}, policy included)")
    replayed = sweep(env, clip_indices, reference_replay_policy(env), progress="pd replay") if args.baseline else None

    by_family: dict[str, list[int]] = defaultdict(list)
    for i, clip in enumerate(clips):
        by_family[families[clip.name]].append(i)
    header = f"{'family':<18} {'clips':>5} {'SR %':>6} {'MPKPE mm':>9}"
    print(header + (f" | {'PD SR %':>7} {'PD MPKPE':>8}" if replayed else ""))
    for family, index in sorted(by_family.items()):
        s = summarize([tracked[i] for i in index])
        line = f"{family:<18} {len(index):>5} {100 * s.success_rate:>6.1f} {s.mpkpe_mm:>9.1f}"
        if replayed:
            b = summarize([replayed[i] for i in index])
            line += f" | {100 * b.success_rate:>7.1f} {b.mpkpe_mm:>8.1f}"
        print(line)
    print(group_table(json.loads((args.out_dir / "newton" / "summary.json").read_text())))
    result = {"policy": str(checkpoint), "newton": summary_line(tracked),
              "pd_replay": summary_line(replayed) if replayed else None, "mujoco": None}

    if args.mujoco and deployable:
        onnx_path = args.out_dir / "policy.onnx"
        export_script.main(export_script.Args(checkpoint=checkpoint, out=onnx_path))
        summary = args.out_dir / "mujoco" / "summary.json"
        sim2sim_script.main(sim2sim_script.Args(
            onnx=onnx_path, split=args.split, clip_count=args.clip_count, seed_count=args.seed_count,
            newton_csv=args.out_dir / "newton" / "clips.csv", out_dir=args.out_dir / "mujoco",
            video_clip=clips[0].name if args.video else None))
        result["mujoco"] = json.loads(summary.read_text())["all"]
    elif args.mujoco:
        print("MuJoCo sim-to-sim skipped: the teacher reads privileged observations (simulator state a robot does "
              "not have); ship a student (train/student.py, train/ship.py) to deploy")
    print(json.dumps(result, allow_nan=False))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
