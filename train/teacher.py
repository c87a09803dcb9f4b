"""Stage 1: train the privileged teacher with PPO on the default train split.

    python train/teacher.py --env-count 4096                               # a new run, runs/teacher/<time>
    python train/teacher.py --resume runs/teacher/latest/checkpoint.pt     # continue the newest run
    torchrun --nproc-per-node 2 train/teacher.py --device cuda             # data parallel, one GPU per rank

The paper's stage-1 setup: oracle observations (actor) and privileged critic, the reward table with a curriculum on
the regularisation and penalty terms, early termination, reference state initialisation, asset randomisation only,
failure-weighted adaptive start sampling. Checkpoints are atomic and hold the networks, optimiser, normalisers,
sampler, curriculum, env state, RNG and iteration: a resumed run continues bitwise. ``--time-budget-s`` stops a run
cleanly (checkpoint written) so long training can be split into commands of bounded length. A run directory that
holds a checkpoint is refused unless the run resumes it or ``--overwrite`` is given (:mod:`unitracker.learn.runs`).
The loop is :class:`unitracker.learn.runner.Runner`'s; the run's and the dataset's flags come without a prefix.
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
from unitracker.env import RewardConfig, TrackingEnv, teacher_env_config
from unitracker.eval.sweep import sweep_evaluator
from unitracker.learn.checkpoint import load_checkpoint, plain, teacher_layout
from unitracker.learn.curriculum import Curriculum
from unitracker.learn.models import ActorCritic, ActorCriticConfig
from unitracker.learn.ppo import PPO, PPOConfig
from unitracker.learn.runner import RunConfig, Runner, start_session
from unitracker.motion.dataset import DatasetConfig, Split, default_dataset
from unitracker.motion.library import MotionLibrary


@dataclass(frozen=True)
class Args:
    run: Annotated[RunConfig, tyro.conf.arg(name="")] = RunConfig(iterations=3000)
    """Device, env count, iterations, cadences, run directory, resume."""
    dataset: Annotated[DatasetConfig, tyro.conf.arg(name="")] = DatasetConfig(real=False)
    """The clips; the run trains on their train split (``--corpus``, ``--real``, ``--families``, ``--motions``)."""
    init: Path | None = None
    """Start a new run from the policy and normalisers of a checkpoint (e.g. the shipped ``checkpoints/teacher.pt``,
    which has no optimiser state to resume): fresh optimiser, iteration 0, the curriculum from its start."""
    eval_clips: int = 64
    """Train clips of the evaluation sweep (spread evenly over the split, so every family is scored)."""
    real_clip_weight: float = 1.0
    """Start-draw weight of each real clip and its derivatives against a procedural clip's 1 (the sampler's
    :attr:`~unitracker.env.sampler.SamplerConfig.real_clip_weight`)."""
    reward: RewardConfig = RewardConfig()
    """The reward table: weights and kernel widths (``--reward.keypoint-sigma 0.15`` sharpens keypoint tracking)."""
    ppo: PPOConfig = PPOConfig()
    model: ActorCriticConfig = ActorCriticConfig()
    curriculum: Curriculum = Curriculum()
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


RUNS_ROOT = Path("runs/teacher")


def main(args: Args) -> None:
    device = checks.resolve_device(args.run.device)
    checks.require_run(args.run)
    checks.require_dataset(args.dataset)
    checks.require_positive(eval_clips=args.eval_clips, real_clip_weight=args.real_clip_weight)
    checks.require_file("init", args.init)
    session = start_session(args.run, device=device, root=RUNS_ROOT)
    checks.require_writable_dir("run_dir", session.run_dir)
    device, log, seed = session.device, session.log, session.seed

    clips = default_dataset(args.dataset).split_clips(Split.TRAIN)
    library = MotionLibrary.from_clips(clips, device=str(device))
    config = teacher_env_config(args.run.env_count)
    config = dataclasses.replace(
        config, penalty_scale=args.curriculum.start, reward=args.reward,
        sampler=dataclasses.replace(config.sampler, seed=seed, real_clip_weight=args.real_clip_weight),
        randomization=dataclasses.replace(config.randomization, seed=seed))
    env = TrackingEnv(config, library, device=str(device))
    log.print(f"{len(clips)} train clips ({sum(c.duration for c in clips):.0f} s); {env.sim.describe()}")

    actor_critic = ActorCritic(env.obs_layout.teacher_size, env.obs_layout.critic_size, env.joint_count,
                               args.model, generator=torch.Generator().manual_seed(args.run.seed), device=device)
    ppo = PPO(actor_critic, env.env_count, dataclasses.replace(args.ppo, seed=args.run.seed), device=device,
              distributed=session.context)
    layout = teacher_layout(env.obs_layout)
    if args.init is not None:
        initial = load_checkpoint(args.init, layout=layout, restore_global_rng=False)
        ppo.actor_critic.load_state_dict(initial.learner["actor_critic"])
        ppo.normalizers.load_state_dict(initial.learner["normalizers"])
        log.print(f"initialised from {args.init} (its iteration {initial.iteration})")
        changed = _changed_fields(initial.config.get("env", {}).get("reward", {}), plain(args.reward))
        if changed:
            log.print(f"the reward table differs from the one it was trained with: {', '.join(changed)}")
    runner = Runner(session, env, ppo, layout=layout, run_config={"args": plain(args), "env": plain(config)},
                    penalty_scale=args.curriculum.start, curriculum=args.curriculum,
                    evaluator=partial(sweep_evaluator, env, library, args.eval_clips), portable=True, desc="teacher")
    if args.run.resume is not None:
        runner.resume(args.run.resume)
    result = runner.run()
    log.print(json.dumps({"iteration": result.iteration, "wall_s": result.elapsed_s,
                          "penalty_scale": result.penalty_scale}))


def _changed_fields(before: dict, after: dict) -> list[str]:
    """``"name before -> after"`` for each field whose value differs between two plain configs."""
    return [f"{key} {before[key]} -> {value}" for key, value in after.items()
            if key in before and before[key] != value]


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
