"""Stage 2: distil the frozen teacher into a deployable student by online DAgger.

    python train/student.py --teacher runs/teacher/latest/checkpoint.pt                  # the paper's CVAE
    python train/student.py --arch mlp                                 # the MLP baseline, from the shipped teacher
    python train/student.py --cvae.latent-dim 32                                         # one ablation
    python train/student.py --future-count 10 --cvae.kl-weight 0.01 --noise-level 1      # others
    python train/student.py --resume runs/student/cvae_latent64_future5_kl0.1_noise0/latest/checkpoint.pt
    torchrun --nproc-per-node 2 train/student.py --device cuda                           # data parallel

The paper's stage-2 setup: the teacher's env plus dynamics randomisation (PD gains, torque limits and noise, pushes,
action delay) and the chosen observation noise level; the student acts, the frozen teacher (``PPO.act_inference`` on
the oracle observation, through the teacher's normaliser) labels every visited state. The periodic evaluation sweeps
the deployed student (prior mean, deployable observation only) over train clips spread across the families, at the
training noise level; the teacher's own score on the same sweep is logged once as ``eval_teacher/*``, and the moving
average of the student's weights (``--dagger.ema-decay``, 0.95 by default as for the shipped student; 0: none) as
``eval_ema/*``. The shipped student (``checkpoints/student.pt``) is these defaults with ``--device cpu --env-count 256
--iterations 240 --eval-every 0 --save-every 20``, shipped by ``train/ship.py <run>/checkpoint.pt <out> --deployable
--half``. Checkpoints
are atomic and hold the student, optimiser, normalisers, generator, env state (sampler included), RNG, iteration,
config and the teacher's digest (a resume with another teacher is refused). ``--time-budget-s`` stops a run cleanly.
A run directory that holds a checkpoint is refused unless the run resumes it or ``--overwrite`` is given. The loop is
:class:`unitracker.learn.runner.Runner`'s; the run's and the dataset's flags come without a prefix.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Annotated

import torch
import tyro

from unitracker import checks
from unitracker.env import NOISE_LEVELS, TrackingEnv, student_env_config
from unitracker.eval.sweep import sweep_evaluator
from unitracker.learn.checkpoint import load_teacher, plain, student_layout
from unitracker.learn.cvae import CVAEConfig
from unitracker.learn.dagger import DAgger, DAggerConfig
from unitracker.learn.runner import RunConfig, Runner, start_session
from unitracker.learn.student import MLPStudentConfig, StudentArch, build_student_network
from unitracker.motion.dataset import DatasetConfig, Split, default_dataset
from unitracker.motion.library import MotionLibrary


@dataclass(frozen=True)
class Args:
    arch: StudentArch = StudentArch.CVAE
    """Student: the paper's CVAE, or the MLP-DAgger baseline."""
    teacher: Path = Path("checkpoints/teacher.pt")
    """Checkpoint of the stage-1 teacher (train/teacher.py; default: the shipped one)."""
    run: Annotated[RunConfig, tyro.conf.arg(name="")] = RunConfig(iterations=2000)
    """Device, env count, iterations, cadences, run directory (default: ``runs/student/<arch and ablation>/<time>``),
    resume."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The clips; the run distils on their train split (``--corpus``, ``--real``, ``--families``, ``--motions``)."""
    eval_clips: int = 64
    """Train clips of the evaluation sweep (spread evenly over the split, so every family is scored)."""
    real_clip_weight: float = 1.0
    """Start-draw weight of each real clip and its derivatives against a procedural clip's 1 (the sampler's
    :attr:`~unitracker.env.sampler.SamplerConfig.real_clip_weight`)."""
    noise_level: int = 0
    """Observation noise level of the student's proprioception (0, 1, 2), in training and evaluation."""
    future_count: int = 5
    """Future reference frames in the deployable observation (the prior's goal window; the paper's 5)."""
    history_length: int = 25
    """Proprio history steps in the deployable observation (the paper's 25)."""
    dagger: DAggerConfig = DAggerConfig(ema_decay=0.95)
    """DAgger's schedule and optimiser; the moving average of the weights at decay 0.95 is what the shipped student
    deploys (``train/ship.py`` ships it; ``--dagger.ema-decay 0`` keeps none)."""
    cvae: CVAEConfig = CVAEConfig()
    """CVAE sizes and objective (``--cvae.latent-dim``, ``--cvae.kl-weight``, ...)."""
    mlp: MLPStudentConfig = MLPStudentConfig()
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def default_run_dir(args: Args) -> Path:
    """``runs/student/<arch>_...``: one directory per ablation, holding a directory per run of it."""
    name = f"{args.arch.value}_"
    if args.arch == StudentArch.CVAE:
        name += f"latent{args.cvae.latent_dim}_"
    name += f"future{args.future_count}_"
    if args.arch == StudentArch.CVAE:
        name += f"kl{args.cvae.kl_weight:g}_"
        if args.cvae.kl_free_nats > 0.0:
            name += f"free{args.cvae.kl_free_nats:g}_"
        if args.cvae.prior_action_weight > 0.0:
            name += f"prior{args.cvae.prior_action_weight:g}_"
    return Path("runs/student") / f"{name}noise{args.noise_level}"


def main(args: Args) -> None:
    device = checks.resolve_device(args.run.device)
    checks.require_run(args.run)
    checks.require_dataset(args.dataset)
    checks.require_positive(eval_clips=args.eval_clips, future_count=args.future_count,
                            history_length=args.history_length, real_clip_weight=args.real_clip_weight)
    checks.require_range("noise_level", args.noise_level, min(NOISE_LEVELS), max(NOISE_LEVELS))
    checks.require_file("teacher", args.teacher)
    session = start_session(args.run, device=device, root=default_run_dir(args))
    checks.require_writable_dir("run_dir", session.run_dir)
    device, log, seed = session.device, session.log, session.seed

    clips = default_dataset(args.dataset).split_clips(Split.TRAIN)
    library = MotionLibrary.from_clips(clips, device=str(device))
    config = student_env_config(args.run.env_count, noise_level=args.noise_level)
    config = dataclasses.replace(
        config, obs=dataclasses.replace(config.obs, history_length=args.history_length),
        reference=dataclasses.replace(config.reference, future_count=args.future_count),
        sampler=dataclasses.replace(config.sampler, seed=seed, real_clip_weight=args.real_clip_weight),
        randomization=dataclasses.replace(config.randomization, seed=seed))
    env = TrackingEnv(config, library, device=str(device))
    log.print(f"{len(clips)} train clips ({sum(c.duration for c in clips):.0f} s); {env.sim.describe()}")

    teacher, teacher_digest = load_teacher(args.teacher, env.obs_layout, device)
    obs_layout = env.obs_layout
    network = build_student_network(
        args.arch, teacher_obs_dim=obs_layout.teacher_size, student_obs_dim=obs_layout.student_size,
        proprio_dim=obs_layout.history_length * obs_layout.proprio_size, action_dim=env.joint_count,
        cvae=args.cvae, mlp=args.mlp, generator=torch.Generator().manual_seed(args.run.seed), device=device)
    dagger = DAgger(network, teacher.act_inference, env.env_count,
                    dataclasses.replace(args.dagger, seed=args.run.seed), device=device, distributed=session.context)

    def same_teacher(checkpoint) -> None:
        if checkpoint.extra["teacher_digest"] != teacher_digest:
            raise ValueError(f"{args.run.resume} was distilled from another teacher than {args.teacher}")

    runner = Runner(session, env, dagger, layout=student_layout(obs_layout, args.arch),
                    run_config={"args": plain(args), "env": plain(config), "teacher_digest": teacher_digest},
                    extra={"teacher_digest": teacher_digest},
                    evaluator=partial(sweep_evaluator, env, library, args.eval_clips, noise_level=args.noise_level),
                    baseline=("eval_teacher", teacher.act_inference), desc="student")
    if args.run.resume is not None:
        runner.resume(args.run.resume, check=same_teacher)
    result = runner.run()
    log.print(json.dumps({"iteration": result.iteration, "wall_s": result.elapsed_s,
                          "loss_action": result.stats.get("loss_action")}))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args, config=(tyro.conf.EnumChoicesFromValues,)))
