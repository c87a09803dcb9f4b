"""Retarget human motions to the G1: a directory of AMASS files (or human joint files) in, clips and a report out.

    python train/retarget.py --input AMASS/ACCAD --smpl-model models/smpl/SMPL_NEUTRAL.pkl --out-dir out/accad
    python train/retarget.py --demo --out-dir out/demo          # holosoma-retargeting's OMOMO + climbing mocap
    python train/retarget.py --input mocap/ --feasibility replay --gain-scale 10

Inputs (by extension, searched recursively): AMASS SMPL+H G ``*_poses.npz`` / SMPL-X N ``*_stageii.npz`` (need
``--smpl-model``; β′ is fitted once and saved as ``shape_fit.npz``), InterMimic OMOMO ``*.pt`` (52 SMPL-H joints,
heights from ``height_dict.pkl`` beside or above them, or ``--height-file``) and ``*.npy`` [T, 53, 3] climbing-mocap
joints (``--human-height``, ``--mocap-fps``). Outputs under ``--out-dir``: ``clips/<name>.npz`` (unitracker's npz,
kept clips only), ``report.csv`` and ``report.json`` (per clip: link error [mm], foot skating [mm/frame on planted
feet], joint-limit hits, sole penetration [mm], kept or dropped and why); ``--save-dropped`` also writes the valid
clips the filter dropped under ``dropped/``. The last line printed is a JSON summary.
"""

from __future__ import annotations

import dataclasses
import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import tyro

from unitracker import checks


@dataclass(frozen=True)
class Args:
    input: Path | None = None
    """Directory of motion files (searched recursively)."""
    demo: bool = False
    """Use holosoma-retargeting's demo data (fetched into the user cache) instead of ``--input``."""
    out_dir: Path = Path("out/retarget")
    """Where clips and the report go."""
    smpl_model: Path | None = None
    """The SMPL model file (or a directory holding it) for AMASS inputs."""
    gender: Literal["neutral", "male", "female"] = "neutral"
    """Which SMPL model to pick in a directory."""
    shape_fit: Path | None = None
    """A saved stage-1 fit to reuse (default: fit and save ``<out-dir>/shape_fit.npz``)."""
    height_file: Path | None = None
    """OMOMO's ``height_dict.pkl`` (default: the nearest one beside or above the ``.pt`` files)."""
    human_height: float = 1.78
    """Subject height [m] of ``.npy`` joint files."""
    mocap_fps: float = 120.0
    """Frame rate [Hz] of ``.npy`` joint files."""
    licence: str = "user-provided"
    """Licence tag written into clips made from ``--input`` files."""
    batch_size: int = 8
    """Sequences optimised together."""
    iterations: int = 200
    """Adam steps of the fit phase."""
    smooth_iterations: int = 100
    """Adam steps of the smoothing phase."""
    device: str = checks.AUTO_DEVICE
    """Torch and Warp device: ``auto`` (the GPU where one is available, else the CPU), ``cpu``, ``cuda``."""
    threads: int | None = 1
    """Torch CPU threads (the retargeter's ops are small: one thread was as fast as two on 2 cores; None keeps
    torch's choice)."""
    exclusion_file: Path | None = None
    """A user exclusion list (one clip name or glob per line)."""
    feasibility: Literal["none", "replay", "checkpoint"] = "none"
    """Physical-feasibility pass: none, the PD-replay baseline, or a ``train/teacher.py`` checkpoint's policy."""
    checkpoint: Path | None = None
    """Teacher checkpoint for ``--feasibility checkpoint``."""
    gain_scale: float = 1.0
    """PD gain multiplier of the feasibility env (the replay baseline needs stiff gains, e.g. 10)."""
    env_count: int = 256
    """Clips simulated at once in the feasibility pass."""
    save_dropped: bool = False
    """Also write the valid clips the filter dropped, under ``dropped/``, for inspection."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def _collect(args: Args):
    """(jobs, failures): retarget jobs from the inputs, and ``(name, source, error)`` of files that failed."""
    from unitracker.motion.validate import MotionFileError
    from unitracker.retarget import RetargetJob, demo_sequences, joint_sequence_targets, read_climb_mocap, read_omomo
    from unitracker.retarget.demo_data import read_height_dict

    jobs, failures = [], []
    if args.demo:
        demo = demo_sequences()
        if demo.unavailable_reason:
            raise SystemExit(demo.unavailable_reason)
        return [RetargetJob(s.name, joint_sequence_targets(s), s.source, s.licence) for s in demo.sequences], []
    if args.input is None or not args.input.is_dir():
        raise SystemExit(f"--input {args.input} is not a directory (or pass --demo)")
    files = sorted(p for p in args.input.rglob("*") if p.suffix in (".npz", ".pt", ".npy") and p.is_file())
    amass = [p for p in files if p.suffix == ".npz"]
    layer_shape = _shape(args) if amass else None
    for path in files:
        name = path.relative_to(args.input).with_suffix("").as_posix()
        try:
            if path.suffix == ".npz":
                from unitracker.retarget import amass_targets, load_amass

                targets = amass_targets(load_amass(path, name=name), *layer_shape)
            elif path.suffix == ".pt":
                height_file = args.height_file or next(
                    (d / "height_dict.pkl" for d in path.parents if (d / "height_dict.pkl").is_file()), None)
                if height_file is None:
                    raise MotionFileError(f"{path}: no height_dict.pkl beside or above it (pass --height-file)")
                heights = read_height_dict(height_file.read_bytes(), origin=str(height_file))
                targets = joint_sequence_targets(read_omomo(path.read_bytes(), origin=str(path), heights=heights,
                                                            name=name))
            else:
                targets = joint_sequence_targets(read_climb_mocap(path.read_bytes(), origin=str(path), name=name,
                                                                  fps=args.mocap_fps, human_height=args.human_height))
        except MotionFileError as e:
            failures.append((name, str(path), str(e)))
            continue
        jobs.append(RetargetJob(name, targets, str(path), args.licence))
    return jobs, failures


def _shape(args: Args):
    """(SMPL layer, stage-1 fit) for AMASS inputs."""
    from unitracker.retarget import BodyModelError, ShapeFit, fit_shape, smpl_layer

    if args.smpl_model is None:
        raise SystemExit("AMASS inputs need --smpl-model (the SMPL body model file; unitracker ships none)")
    try:
        layer = smpl_layer(args.smpl_model, gender=args.gender)
    except BodyModelError as e:
        raise SystemExit(str(e)) from e
    if args.shape_fit is not None:
        return layer, ShapeFit.load(args.shape_fit)
    shape = fit_shape(layer)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    shape.save(args.out_dir / "shape_fit.npz")
    print(f"shape fit: scale {shape.scale:.3f}, rest-pose link error {shape.link_error_before.mean() * 1e3:.1f} -> "
          f"{shape.mean_link_error * 1e3:.1f} mm")
    return layer, shape


def _policy_factory(args: Args):
    if args.feasibility == "none":
        return None
    if args.feasibility == "replay":
        from unitracker.eval.sweep import reference_replay_policy

        return reference_replay_policy
    if args.checkpoint is None:
        raise SystemExit("--feasibility checkpoint needs --checkpoint")
    from unitracker.eval.policies import policy_from_checkpoint

    return lambda env: policy_from_checkpoint(args.checkpoint, env)


def main(args: Args) -> None:
    args = dataclasses.replace(args, device=checks.resolve_device(args.device))
    checks.require_positive(batch_size=args.batch_size, iterations=args.iterations, human_height=args.human_height,
                            mocap_fps=args.mocap_fps, env_count=args.env_count, gain_scale=args.gain_scale,
                            threads=args.threads)
    checks.require_non_negative(smooth_iterations=args.smooth_iterations)
    checks.require_file("checkpoint", args.checkpoint)
    checks.require_writable_dir("out_dir", args.out_dir)
    import torch
    from tqdm import tqdm

    from unitracker.env import teacher_env_config
    from unitracker.motion.filter import FilterConfig
    from unitracker.motion.io import save_clip
    from unitracker.retarget import RetargetConfig, TorchG1Kinematics, paper_filter, retarget_jobs

    torch.set_flush_denormal(True)
    if args.threads:
        torch.set_num_threads(args.threads)
    jobs, failures = _collect(args)
    config = RetargetConfig(iterations=args.iterations, smooth_iterations=args.smooth_iterations)
    kinematics = TorchG1Kinematics(device=args.device)
    with tqdm(total=len(jobs), desc="retarget", unit="clip") as bar:
        outcomes = retarget_jobs(jobs, config=config, kinematics=kinematics, batch_size=args.batch_size,
                                 on_batch=bar.update)
    rows, clips = {}, []
    for name, source, error in failures:
        rows[name] = {"name": name, "source": source, "kept": False, "reason": f"unreadable: {error}"}
    for job, outcome in zip(jobs, outcomes):
        row = {"name": job.name, "source": job.source, "frames": int(job.targets.shape[0])}
        if isinstance(outcome, Exception):
            row |= {"kept": False, "reason": f"invalid clip: {outcome}"}
        else:
            r = outcome.result
            row |= {"link_error_mm": round(r.link_error_mm, 2), "foot_skating_mm": round(r.foot_skating_mm, 3),
                    "joint_limit_hits": r.joint_limit_hits, "penetration_mm": round(r.penetration_mm, 2),
                    "planted_fraction": round(float(r.contact.mean()), 3), "kept": True, "reason": ""}
            clips.append(outcome.clip)
        rows[job.name] = row
    env_count = max(1, min(args.env_count, len(clips)))
    report = paper_filter(clips, config=FilterConfig(exclusion_file=args.exclusion_file),
                          make_policy=_policy_factory(args), device=args.device,
                          env_config=teacher_env_config(env_count, gain_scale=args.gain_scale), env_count=env_count)
    for dropped in report.dropped:
        rows[dropped.name] |= {"kept": False, "reason": dropped.reason}
    for clip in report.kept:
        save_clip(clip, args.out_dir / "clips" / f"{clip.name}.npz")
    if args.save_dropped:
        kept_names = {c.name for c in report.kept}
        for clip in clips:
            if clip.name not in kept_names:
                save_clip(clip, args.out_dir / "dropped" / f"{clip.name}.npz")
    _write_report(args, list(rows.values()))
    kept = [r for r in rows.values() if r["kept"]]
    fitted = [r for r in rows.values() if "link_error_mm" in r]
    mean = lambda key: round(sum(r[key] for r in fitted) / len(fitted), 2) if fitted else None  # noqa: E731
    print(report.summary())
    print(json.dumps({"clips": len(rows), "kept": len(kept), "link_error_mm": mean("link_error_mm"),
                      "foot_skating_mm": mean("foot_skating_mm"), "out_dir": str(args.out_dir)}))


def _write_report(args: Args, rows: list[dict]) -> None:
    from unitracker.motion.io import write_atomic

    fields = ["name", "frames", "link_error_mm", "foot_skating_mm", "joint_limit_hits", "penetration_mm",
              "planted_fraction", "kept", "reason", "source"]
    args.out_dir.mkdir(parents=True, exist_ok=True)
    with open(args.out_dir / "report.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    payload = {"args": {k: str(v) for k, v in asdict(args).items()}, "clips": rows}
    write_atomic(args.out_dir / "report.json", lambda f: f.write(json.dumps(payload, indent=1).encode()))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
