"""The training loop of every stage: one :class:`Runner` drives a :class:`Learner` in a training env.

The teacher (PPO), the students (DAgger) and the adaptation (the residual learner) run the same loop::

    session = start_session(args.run, device=device, root=Path("runs/teacher"))   # process, run dir, log
    env, learner = ...                                                              # the script's setup
    runner = Runner(session, env, learner, layout=..., run_config=..., evaluator=...)
    if args.run.resume is not None:
        runner.resume(args.run.resume)
    result = runner.run()

Each iteration collects a rollout, updates the learner, draws the envs' next randomisation and folds the rollout's
failures into the start sampler (:func:`train_iteration`), then moves the penalty curriculum, logs, evaluates every
``eval_every`` iterations and saves every ``save_every``; the run stops at ``iterations`` or, with a time budget,
when the next iteration would end past it, and saves once more. A checkpoint holds the learner, the env (sampler
included), the penalty scale and whatever the script adds (:attr:`Runner.extra`): a resumed run continues bitwise.

Evaluation is passed in (``evaluator``, e.g. :func:`unitracker.eval.sweep.sweep_evaluator`), so this layer does not
depend on the evaluator's.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import torch

from unitracker.learn.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from unitracker.learn.console import iteration_line, print_line
from unitracker.learn.curriculum import Curriculum
from unitracker.learn.distributed import DistributedContext, RankZeroLogger
from unitracker.learn.runs import (
    RUN_CHECKPOINT,
    RolloutTally,
    announce_run_dir,
    keep_checkpoint,
    prepare_run_dir,
    rank_checkpoint,
    start_process,
)

__all__ = [
    "PORTABLE_CHECKPOINT",
    "Evaluate",
    "IterationTimes",
    "Learner",
    "Policy",
    "RunConfig",
    "RunResult",
    "Runner",
    "Session",
    "budget_exhausted",
    "perf_scalars",
    "progress",
    "start_session",
    "synchronize",
    "train_iteration",
]

Obs = Mapping[str, torch.Tensor]
Policy = Callable[[Obs], torch.Tensor]
"""Maps the env's observation dict to actions [E, A], deterministically."""
Evaluate = Callable[[str, Policy], dict[str, float]]
"""``evaluate(prefix, policy) -> {f"{prefix}/<metric>": value}``: scores a policy (one evaluation sweep)."""

PORTABLE_CHECKPOINT = "portable.pt"
"""File name of a run's portable checkpoint: the learner and the sampler without the env arrays."""


@dataclass(frozen=True)
class RunConfig:
    """How a training run runs: its process, size and length, its cadences, where it writes, what it resumes."""

    device: str = "auto"
    """Torch and Warp device of this process: ``auto`` (the GPU where one is available, else the CPU), ``cpu``,
    ``cuda`` (the rank's GPU under torchrun)."""
    tf32: bool = True
    """Let the networks' float32 matmuls use TF32 tensor cores on CUDA (no effect on CPUs or on the env)."""
    env_count: int = 4096
    """Envs per process."""
    iterations: int = 1000
    """Training iterations in total (a resumed run counts from its checkpoint)."""
    seed: int = 0
    """Run seed (rank r uses seed + r)."""
    run_dir: Path | None = None
    """Checkpoint, tensorboard logs and the resolved config go here (``None``: a new ``<runs of the script>/<time>``,
    pointed at by ``.../latest``; with ``--resume``, the resumed checkpoint's directory)."""
    resume: Path | None = None
    """Checkpoint to continue from (a run's ``checkpoint.pt``: bitwise; a teacher's ``portable.pt``: the same
    learner, fresh envs)."""
    overwrite: bool = False
    """Let this new run replace the checkpoint already in ``--run-dir``."""
    save_every: int = 50
    """Iterations between checkpoints."""
    keep_every: int = 0
    """Iterations between checkpoints kept beside the latest, as ``<run dir>/kept/<iteration>.pt`` (0: none), e.g.
    to average their weights with ``train/ship.py --average``; a multiple of ``save_every``."""
    eval_every: int = 100
    """Iterations between evaluation sweeps (0: never)."""
    time_budget_s: float | None = None
    """Stop (with a checkpoint) when the next iteration would end past this wall time [s]."""


@dataclass(frozen=True)
class Session:
    """One training process: its place in the data-parallel group, its run directory and its log."""

    config: RunConfig
    context: DistributedContext
    run_dir: Path
    """Where the run writes (created when the run starts, :meth:`Runner.run`)."""
    log: RankZeroLogger
    """Prints and TensorBoard scalars, rank 0 only."""

    @property
    def device(self) -> torch.device:
        return self.context.device

    @property
    def seed(self) -> int:
        """This rank's seed (``config.seed + rank``)."""
        return self.context.seed(self.config.seed)


def start_session(config: RunConfig, *, device: str, root: Path) -> Session:
    """Set up a training process: torch numerics, the data-parallel group (:func:`start_process`), the run directory
    (:func:`unitracker.learn.runs.prepare_run_dir`, checked before any expensive work; ``root`` holds the script's
    runs) and the log. Quiets Warp's module-load lines.

    Args:
        device: The resolved ``config.device`` (``unitracker.checks.resolve_device``).
    """
    import warp as wp

    context = start_process(device, tf32=config.tf32)
    run_dir = prepare_run_dir(config.run_dir, root=root, resume=config.resume, overwrite=config.overwrite,
                              context=context)
    wp.config.log_level = logging.WARNING  # no Warp banner, no per-module load lines
    log = RankZeroLogger(context, run_dir / "tensorboard")
    return Session(config=config, context=context, run_dir=run_dir, log=log)


class Learner(Protocol):
    """What the runner drives: :class:`~unitracker.learn.ppo.PPO`, :class:`~unitracker.learn.dagger.DAgger` and
    :class:`~unitracker.learn.residual.ResidualLearner`."""

    name: str
    """Prefix of the learner's scalars (``ppo``, ``dagger``)."""
    steps_per_env: int
    """Env steps per env in one rollout."""

    def collect(self, env, obs: Obs, *, on_step: Callable[[dict], None] | None = None) -> Obs:
        """Run one rollout from ``obs``; returns the observation after its last step."""

    def update(self) -> dict[str, float]:
        """Learn from the rollout; returns the update's statistics (``episode_length_mean`` among them)."""

    def evaluation_policies(self) -> dict[str, Policy]:
        """The policies to score at an evaluation, by scalar prefix (``eval``: the deployed policy; ``eval_ema``:
        its moving average of weights, if one is kept)."""

    def restart_episodes(self) -> None:
        """Forget the episodes in progress (their envs start afresh)."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: Mapping[str, Any]) -> None: ...


class RunResult(NamedTuple):
    """How a run ended."""

    iteration: int
    """Iterations done, the resumed ones included."""
    elapsed_s: float
    """Wall time of :meth:`Runner.run` up to the last save [s] (evaluations included)."""
    train_wall_s: float
    """Wall time of the training iterations [s], summed over the run's commands when the runner keeps it."""
    stats: dict[str, float]
    """The last update's statistics (empty if no iteration ran)."""
    penalty_scale: float | None
    """The penalty scale at the end (``None``: the env's own, not scheduled)."""


class Runner:
    """The training loop of one process (see the module docstring).

    Attributes:
        session: The process, its run directory and log.
        env: The training env (:class:`unitracker.env.TrackingEnv`).
        learner: What learns.
        layout: The checkpoint layout (:func:`unitracker.learn.checkpoint.teacher_layout`, ...).
        run_config: The run's configuration as plain data: ``config.json`` and every checkpoint's ``config``.
        extra: What the script adds to every checkpoint's ``extra`` (a student's teacher digest, ...).
        penalty_scale: The env's penalty scale (``None``: not scheduled, not saved).
        curriculum: Moves :attr:`penalty_scale` after each iteration (``None``: it stays).
        iteration: Iterations done (a resume sets it).
        train_wall_s: Wall time of the training iterations so far [s].
    """

    def __init__(self, session: Session, env, learner: Learner, *, layout: Mapping[str, str],
                 run_config: dict[str, Any], extra: Mapping[str, Any] | None = None, penalty_scale: float | None = None,
                 curriculum: Curriculum | None = None, evaluator: Callable[[], Evaluate] | None = None,
                 baseline: tuple[str, Policy] | None = None, scalars: Callable[[], dict[str, float]] | None = None,
                 portable: bool = False, keep_train_wall: bool = False, desc: str = "train") -> None:
        """Hold what the run needs; nothing runs before :meth:`run` (or :meth:`resume`).

        Args:
            penalty_scale: The penalty scale to start from (``None``: the env's own, not scheduled).
            curriculum: Moves the penalty scale by the episode length after each iteration (``None``: fixed).
            evaluator: Builds the evaluation (on rank 0, when the run starts; ``None``: no evaluation).
            baseline: ``(prefix, policy)`` scored once, at the first evaluation of each command (the teacher a
                student learns from, the student an adaptation starts from).
            scalars: More scalars to log after each iteration (e.g. the residual's size).
            portable: Also write :data:`PORTABLE_CHECKPOINT` (rank 0): the learner and the sampler without the
                env arrays, small enough to move between machines; it resumes with fresh envs.
            keep_train_wall: Sum the training wall time over the run's commands (``extra["wall_s"]``) and log it
                as ``perf/train_wall_s``.
            desc: Label of the progress bar.
        """
        self.session = session
        self.env = env
        self.learner = learner
        self.layout = dict(layout)
        self.run_config = run_config
        self.extra = dict(extra or {})
        self.penalty_scale = penalty_scale
        self.curriculum = curriculum
        self.evaluator = evaluator
        self.baseline = baseline
        self.scalars = scalars
        self.portable = portable
        self.keep_train_wall = keep_train_wall
        self.desc = desc
        self.iteration = 0
        self.train_wall_s = 0.0

    def resume(self, path: Path, *, check: Callable[[Checkpoint], None] | None = None) -> Checkpoint:
        """Continue the run of a checkpoint: this rank's file of it (:func:`rank_checkpoint`), its learner, its envs
        (or, from a portable checkpoint, its sampler and fresh envs), iteration and penalty scale.

        Args:
            check: Called with the checkpoint before anything is loaded (raises to refuse it, e.g. a student
                distilled from another teacher).
        """
        log = self.session.log
        checkpoint = load_checkpoint(rank_checkpoint(path, self.session.context.rank), layout=self.layout)
        if check is not None:
            check(checkpoint)
        self.learner.load_state_dict(checkpoint.learner)
        if "env" in checkpoint.extra:
            self.env.load_state_dict(checkpoint.extra["env"])
        else:  # a portable checkpoint: the learner and the sampler continue, the envs start afresh
            self.env.sampler.load_state_dict(checkpoint.extra["sampler"])
            self.learner.restart_episodes()
            log.print("portable checkpoint: envs start afresh")
        self.iteration = checkpoint.iteration
        if self.keep_train_wall:
            self.train_wall_s = float(checkpoint.extra["wall_s"])
        if self.penalty_scale is not None:
            self.penalty_scale = float(checkpoint.extra["penalty_scale"])
        log.print(f"resumed {path} at iteration {self.iteration}")
        return checkpoint

    def run(self) -> RunResult:
        """Announce the run directory, write ``config.json``, train until the last iteration or the time budget,
        save, and close the log."""
        session, env, learner = self.session, self.env, self.learner
        cfg, context, log = session.config, session.context, session.log
        if self.penalty_scale is not None:
            env.set_penalty_scale(self.penalty_scale)
        if context.is_main:
            announce_run_dir(session.run_dir, overwrite=cfg.overwrite,
                             defaulted=cfg.run_dir is None and cfg.resume is None, log=log)
            (session.run_dir / "config.json").write_text(json.dumps(self.run_config, indent=1))
        evaluate = self.evaluator() if self.evaluator is not None and cfg.eval_every > 0 and context.is_main else None
        baseline = self.baseline
        tally = RolloutTally(env.reward_term_names, session.device)
        samples = learner.steps_per_env * env.env_count * context.world_size
        wall_start, iteration_s, stats = time.perf_counter(), 0.0, {}
        obs = env.obs
        start = self.iteration
        for iteration in progress(range(start, cfg.iterations), enabled=context.is_main, desc=self.desc):
            if budget_exhausted(context, wall_start, iteration_s, cfg.time_budget_s):
                log.print(f"time budget reached at iteration {iteration}")
                break
            obs, stats, times = train_iteration(env, obs, partial(learner.collect, on_step=tally.add),
                                                learner.update, session.device)
            iteration_s = times.seconds
            self.train_wall_s += iteration_s
            self.iteration = iteration + 1
            if self.curriculum is not None:
                self.penalty_scale = self.curriculum.next_scale(self.penalty_scale, stats["episode_length_mean"])
                env.set_penalty_scale(self.penalty_scale)

            scalars = tally.scalars(samples)
            if (message := tally.invalid_message(self.iteration)) is not None:
                print(message, flush=True)
            scalars |= {f"{learner.name}/{k}": v for k, v in stats.items()}
            scalars |= perf_scalars(samples, *times)
            if self.keep_train_wall:
                scalars["perf/train_wall_s"] = self.train_wall_s
            if self.scalars is not None:
                scalars |= self.scalars()
            if self.penalty_scale is not None:
                scalars["curriculum/penalty_scale"] = self.penalty_scale
            print_line(iteration_line(self.iteration, cfg.iterations, scalars, learner=learner.name,
                                      seconds=iteration_s), enabled=context.is_main)
            if evaluate is not None and self.iteration % cfg.eval_every == 0:
                for prefix, policy in learner.evaluation_policies().items():
                    scalars |= evaluate(prefix, policy)
                if baseline is not None:
                    scalars |= evaluate(*baseline)
                    baseline = None
                log.print(json.dumps({"iteration": self.iteration} | self._progress_line(scalars)))
            log.scalars(scalars, self.iteration)
            if self.iteration % cfg.save_every == 0:
                self.save()
        self.save()
        log.close()
        return RunResult(self.iteration, time.perf_counter() - wall_start, self.train_wall_s, stats, self.penalty_scale)

    def _progress_line(self, scalars: Mapping[str, float]) -> dict[str, float]:
        """What an evaluation prints: its scores, the episodes' length and return, throughput and penalty scale."""
        name = self.learner.name
        keys = (f"{name}/episode_length_mean", f"{name}/episode_return_mean", "perf/samples_per_s",
                "curriculum/penalty_scale")
        return {k: round(float(v), 4) for k, v in scalars.items() if k.startswith("eval") or k in keys}

    def save(self) -> Path:
        """Write this rank's checkpoint of the current iteration (and, on rank 0, the portable one and a kept copy
        at the ``keep_every`` cadence). Returns this rank's file."""
        session, context, cfg = self.session, self.session.context, self.session.config
        learner, env_state = self.learner.state_dict(), self.env.state_dict()
        extra = dict(self.extra)
        if self.keep_train_wall:
            extra["wall_s"] = self.train_wall_s
        if self.penalty_scale is not None:
            extra["penalty_scale"] = self.penalty_scale
        path = save_checkpoint(rank_checkpoint(session.run_dir / RUN_CHECKPOINT, context.rank),
                               iteration=self.iteration, learner=learner, layout=self.layout, config=self.run_config,
                               extra={"env": env_state, **extra})
        if context.is_main and self.portable:
            # The same learner without the env arrays (~44 kB per env): small enough to move between machines.
            save_checkpoint(session.run_dir / PORTABLE_CHECKPOINT, iteration=self.iteration, learner=learner,
                            layout=self.layout, config=self.run_config,
                            extra={"sampler": env_state["sampler"], **extra})
        if context.is_main and cfg.keep_every > 0 and self.iteration % cfg.keep_every == 0:
            keep_checkpoint(path, self.iteration)
        return path


def budget_exhausted(context: DistributedContext, started: float, last_iteration_s: float,
                     budget_s: float | None) -> bool:
    """Whether the next iteration would end past ``budget_s`` of wall time since ``started``, agreed by all ranks
    (one rank stopping alone would leave the others waiting in a collective)."""
    if budget_s is None:
        return False
    over = torch.tensor(float(time.perf_counter() - started + last_iteration_s > budget_s), device=context.device)
    context.all_reduce_sum_(over)
    return over.item() > 0


class IterationTimes(NamedTuple):
    """Wall times [s, ``time.perf_counter``] of one training iteration: its start, the rollout collected, the learner
    updated (both after a device sync)."""

    start: float
    collected: float
    learned: float

    @property
    def seconds(self) -> float:
        return self.learned - self.start


def train_iteration(env, obs: Obs, collect: Callable, update: Callable[[], dict[str, Any]],
                    device: torch.device) -> tuple[Obs, dict[str, Any], IterationTimes]:
    """One iteration of on-policy training: ``collect(env, obs)`` runs a rollout and returns the last observation,
    ``update()`` learns from it and returns its statistics; then the envs draw their next randomisation and the
    adaptive start sampler folds in the rollout's failures. Returns the observation, the statistics and the times."""
    start = time.perf_counter()
    obs = collect(env, obs)
    synchronize(device)
    collected = time.perf_counter()
    stats = update()
    env.apply_randomization()
    env.sampler.update()
    synchronize(device)
    return obs, stats, IterationTimes(start, collected, time.perf_counter())


def perf_scalars(samples: int, start: float, collected: float, learned: float) -> dict[str, float]:
    """Samples per second of one iteration: overall, of the collection and of the learning phase (wall times)."""
    return {"perf/samples_per_s": samples / (learned - start),
            "perf/collect_samples_per_s": samples / (collected - start),
            "perf/learn_samples_per_s": samples / (learned - collected)}


def progress(iterable, *, enabled: bool, desc: str):
    """A tqdm progress bar over ``iterable`` when enabled and tqdm is installed."""
    if not enabled:
        return iterable
    try:
        from tqdm import tqdm
    except ImportError:
        return iterable
    return tqdm(iterable, desc=desc, unit="it")


def synchronize(device: torch.device) -> None:
    """Wait for the device (so wall times measure finished work)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
