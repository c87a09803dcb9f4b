"""Stage 3: fast adaptation of the frozen student to chosen clips, a residual decoder trained by PPO.

    python train/adapt.py --student runs/student/<ablation>/latest/checkpoint.pt --clips proc/steps/014
    python train/adapt.py --student <...> --from-csv out/eval/clips.csv --worst 16     # batch mode
    python train/adapt.py --from-scratch --clips proc/steps/014                        # the baseline
    python train/adapt.py --student <...> --clips proc/steps/014 --resume runs/adapt/<run>/latest/checkpoint.pt
    python train/evaluate.py --checkpoint runs/adapt/<run>/checkpoint.pt --split test               # plays a_final
    python train/adapt_compare.py --adapt-dir runs/adapt/<run> --scratch-dir runs/adapt/<baseline run>

The paper's stage-3 setup (:mod:`unitracker.learn.residual`): the student of ``--student`` is frozen, a residual
decoder on the whole deployable observation (proprio history and explicit future reference) adds ``ã`` to its
action, and only the decoder, a critic on the privileged critic observation and the exploration log-std train, by
PPO with the stage-1 reward table (penalties at full scale, as at the end of the stage-1 curriculum; from scratch
the stage-1 penalty curriculum runs again, see ``--penalty-curriculum``). The env is the student's (dynamics
randomisation; deployable observation noise ``--noise-level``, 0 by default) with the motion library built from the
chosen clips only, so the adaptive start sampler draws from them alone. ``--from-scratch`` trains the same network
with no student (``a_final = ã``), same observations and reward: the paper's comparison.

The periodic evaluation sweeps the adapted policy (deterministic ``a_final``) over the chosen clips; the student
alone is scored once on the same sweep as ``eval_student/*``, and with ``--ema-decay`` the moving average of the
decoder's weights as ``eval_ema/*`` (ship it with ``train/ship.py --ema``). Checkpoints are atomic and hold the
policy (decoder, critic, log-std, its normalisers), optimiser, generator, env state (sampler included), RNG,
iteration, the clip names, the accumulated training wall time and the frozen student itself (weights, normaliser,
architecture: the checkpoint plays without the student's file; a resume with another student or other clips is
refused) and the moving average if one is kept. ``--time-budget-s`` stops a run cleanly. A run directory that holds
a checkpoint is refused unless the run resumes it or ``--overwrite`` is given. The loop is
:class:`unitracker.learn.runner.Runner`'s; the run's and the dataset's flags come without a prefix.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Annotated

import torch
import tyro

from unitracker import checks
from unitracker.env import NOISE_LEVELS, TrackingEnv, student_env_config
from unitracker.eval.sweep import sweep_evaluator
from unitracker.learn.checkpoint import adapt_layout, load_student, plain
from unitracker.learn.curriculum import Curriculum
from unitracker.learn.ppo import PPOConfig
from unitracker.learn.residual import ResidualConfig, ResidualLearner, ResidualPolicy, student_record
from unitracker.learn.runner import RunConfig, Runner, start_session
from unitracker.motion.dataset import DatasetConfig, default_dataset
from unitracker.motion.library import MotionLibrary


@dataclass(frozen=True)
class Args:
    student: Path = Path("checkpoints/student.pt")
    """Checkpoint of the stage-2 student (train/student.py; default: the shipped one); unused with
    ``--from-scratch``."""
    from_scratch: bool = False
    """Train the same residual network with no student (``a_final = ã``): the paper's baseline."""
    clips: tuple[str, ...] = ()
    """Clips to adapt to, by name (any split of the dataset)."""
    from_csv: Path | None = None
    """Per-clip CSV of train/evaluate.py (``clips.csv``) to take the ``--worst`` clips from."""
    worst: int = 1
    """With ``--from-csv``: how many clips, the failed ones first (earliest failure first), then by MPKPE."""
    run: Annotated[RunConfig, tyro.conf.arg(name="")] = RunConfig(iterations=500, eval_every=50)
    """Device, env count, iterations, cadences (the evaluation sweeps the chosen clips), run directory (default:
    ``runs/adapt/<mode>_<clips>/<time>``), resume."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The dataset the clips are chosen from (the one of the evaluation that chose them)."""
    noise_level: int = 0
    """Observation noise level of the deployable observation (0, 1, 2), in training and evaluation."""
    future_count: int = 5
    """Future reference frames in the deployable observation (must match the student's)."""
    history_length: int = 25
    """Proprio history steps in the deployable observation (must match the student's)."""
    ppo: PPOConfig = PPOConfig(actor_obs_key="student", critic_obs_key="critic", normalize_obs=False)
    """PPO settings; the residual policy normalises its raw inputs itself (``--residual.normalize-obs``)."""
    residual: ResidualConfig = ResidualConfig()
    ema_decay: float = 0.0
    """Decay per iteration of a moving average of the residual decoder's weights kept beside them (0: none; see
    :mod:`unitracker.learn.average`). It never acts in training; it is evaluated as ``eval_ema/*``, and
    ``train/ship.py --ema`` ships it in place of the decoder."""
    penalty_curriculum: bool | None = None
    """Scale the penalties by the stage-1 curriculum (``None``: on from scratch, where a random policy at full
    penalties learns to fall at once; off for adaptation, whose student already stays up)."""
    curriculum: Curriculum = Curriculum()
    """The penalty curriculum, when on."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def worst_clips(csv_path: Path, count: int) -> list[str]:
    """The ``count`` hardest clips of an evaluation CSV: failed clips first, those that failed earliest (smallest
    tracked fraction) first, then the rest by MPKPE, highest first (a NaN MPKPE counts as the highest)."""
    with open(csv_path, newline="") as file:
        rows = list(csv.DictReader(file))
    missing = {"clip", "success", "frames_tracked", "frame_count", "mpkpe_mm"} - set(rows[0] if rows else ())
    if missing:
        raise ValueError(f"{csv_path} is not a train/evaluate.py clips.csv (lacks {sorted(missing)})")

    def hardness(row: dict) -> tuple[int, float, float]:
        mpkpe = float(row["mpkpe_mm"])
        tracked = int(row["frames_tracked"]) / max(int(row["frame_count"]), 1)
        return int(row["success"]), tracked, -(math.inf if math.isnan(mpkpe) else mpkpe)

    return [row["clip"] for row in sorted(rows, key=hardness)[:count]]


def chosen_clip_names(args: Args) -> list[str]:
    """The names of the clips named by ``--clips`` or taken from ``--from-csv``, in that order."""
    if bool(args.clips) == (args.from_csv is not None):
        raise SystemExit("choose the clips with exactly one of --clips and --from-csv")
    return list(args.clips) if args.clips else worst_clips(args.from_csv, args.worst)


def select_clips(dataset, args: Args) -> list:
    """The clips named by ``--clips`` or taken from ``--from-csv``, in that order, from every split of ``dataset``."""
    names = chosen_clip_names(args)
    try:
        clips = dataset.named(names)
    except KeyError as e:
        raise SystemExit(f"clips {e.args[0]} are not in the dataset (same --seed-count/--families/--real as the "
                         f"evaluation?); it has e.g. {sorted(c.name for c in dataset.clips)[:5]}") from None
    if len(set(names)) != len(names):
        raise SystemExit(f"clips listed twice: {sorted({n for n in names if names.count(n) > 1})}")
    return clips


def default_run_dir(args: Args, clip_names: list[str]) -> Path:
    """``runs/adapt/<residual|scratch>_<first clip>[+<more>]``: adaptation and baseline runs side by side."""
    tag = clip_names[0].replace("/", "-") + (f"+{len(clip_names) - 1}" if len(clip_names) > 1 else "")
    return Path("runs/adapt") / f"{'scratch' if args.from_scratch else 'residual'}_{tag}"


def main(args: Args) -> None:
    device = checks.resolve_device(args.run.device)
    checks.require_run(args.run)
    checks.require_dataset(args.dataset)
    checks.require_positive(worst=args.worst, future_count=args.future_count, history_length=args.history_length)
    checks.require_range("noise_level", args.noise_level, min(NOISE_LEVELS), max(NOISE_LEVELS))
    checks.require_range("ema_decay", args.ema_decay, 0.0, 1.0)
    checks.require_file("student", None if args.from_scratch else args.student)
    checks.require_file("from_csv", args.from_csv)
    if args.ppo.normalize_obs or (args.ppo.actor_obs_key, args.ppo.critic_obs_key) != ("student", "critic"):
        raise SystemExit("the residual policy reads the raw 'student' and 'critic' observations and normalises them "
                         "itself: keep --ppo.normalize-obs False and the default observation keys")
    names = chosen_clip_names(args)
    session = start_session(args.run, device=device, root=default_run_dir(args, names))
    checks.require_writable_dir("run_dir", session.run_dir)
    device, log, seed = session.device, session.log, session.seed

    clips = select_clips(default_dataset(args.dataset), args)
    clip_names = [clip.name for clip in clips]
    library = MotionLibrary.from_clips(clips, device=str(device))
    config = student_env_config(args.run.env_count, noise_level=args.noise_level)
    config = dataclasses.replace(
        config, obs=dataclasses.replace(config.obs, history_length=args.history_length),
        reference=dataclasses.replace(config.reference, future_count=args.future_count),
        sampler=dataclasses.replace(config.sampler, seed=seed),
        randomization=dataclasses.replace(config.randomization, seed=seed))
    env = TrackingEnv(config, library, device=str(device))
    log.print(f"{len(clips)} clips ({sum(c.duration for c in clips):.1f} s): {', '.join(clip_names[:8])}"
              f"{' ...' if len(clips) > 8 else ''}; {env.sim.describe()}")

    obs_layout = env.obs_layout
    student, record = None, None
    if not args.from_scratch:
        student = load_student(args.student, obs_layout, device)
        record = student_record(student, source=str(args.student))
    policy = ResidualPolicy(student, obs_layout.student_size, obs_layout.critic_size, env.joint_count, args.residual,
                            generator=torch.Generator().manual_seed(args.run.seed), device=device)
    learner = ResidualLearner(policy, env.env_count, dataclasses.replace(args.ppo, seed=args.run.seed),
                              ema_decay=args.ema_decay, device=device, distributed=session.context)
    use_curriculum = args.from_scratch if args.penalty_curriculum is None else args.penalty_curriculum

    def same_clips_and_student(checkpoint) -> None:
        if checkpoint.config["clips"] != clip_names:
            raise SystemExit(f"{args.run.resume} adapted to {checkpoint.config['clips']}, not {clip_names}")
        if record is not None and checkpoint.extra["student"]["digest"] != record["digest"]:
            raise SystemExit(f"{args.run.resume} adapted another student than {args.student}")

    run_config = {"args": plain(args), "env": plain(config), "clips": clip_names,
                  "student_digest": None if record is None else record["digest"]}
    runner = Runner(session, env, learner, layout=adapt_layout(obs_layout, from_scratch=args.from_scratch),
                    run_config=run_config, extra={"student": record},
                    penalty_scale=args.curriculum.start if use_curriculum else 1.0,
                    curriculum=args.curriculum if use_curriculum else None,
                    evaluator=partial(sweep_evaluator, env, library, library.clip_count, noise_level=args.noise_level),
                    baseline=None if student is None else ("eval_student", lambda obs: student(obs["student"])),
                    scalars=lambda: {"adapt/residual_rms": learner.residual_rms()}, keep_train_wall=True,
                    desc="adapt")
    if args.run.resume is not None:
        runner.resume(args.run.resume, check=same_clips_and_student)
    result = runner.run()
    log.print(json.dumps({"iteration": result.iteration, "wall_s": result.train_wall_s,
                          "episode_length_mean": result.stats.get("episode_length_mean"),
                          "episode_return_mean": result.stats.get("episode_return_mean")}))


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
