"""What the training scripts share: checkpoint layouts, the frozen teacher, periodic evaluation, run directories,
small run helpers.

Run directories: a run writes its checkpoints, logs and config into one directory. With no ``--run-dir`` a script
makes a new one per run, ``<root>/<YYYYmmdd-HHMMSS>`` (local time; ``-2``, ``-3``, ... when two runs start within one
second), and points ``<root>/latest`` at it (a one-line text file, see :mod:`unitracker.fileio`;
``<root>/latest/checkpoint.pt`` reads through it), so running one command twice keeps both runs. A resume continues
in the directory of the checkpoint it resumes. A directory that already holds a checkpoint is refused unless the run
resumes that checkpoint or ``--overwrite`` says to replace it (:func:`prepare_run_dir`).
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import torch

from unitracker import robot
from unitracker.learn.distributed import DistributedContext, init_distributed

__all__ = [
    "RUN_CHECKPOINT",
    "IterationTimes",
    "RolloutTally",
    "RunDirError",
    "announce_run_dir",
    "budget_exhausted",
    "load_student",
    "load_teacher",
    "plain",
    "prepare_run_dir",
    "progress",
    "rank_checkpoint",
    "start_process",
    "student_layout",
    "synchronize",
    "teacher_layout",
    "train_iteration",
]


RUN_CHECKPOINT = "checkpoint.pt"
"""File name of a run's checkpoint in its run directory (rank r > 0: :func:`rank_checkpoint`)."""
_RUN_STAMP = "%Y%m%d-%H%M%S"


class RunDirError(ValueError):
    """A run directory that a new run must not write into (it holds another run's checkpoint)."""


def prepare_run_dir(run_dir: Path | None, *, root: Path, resume: Path | None, overwrite: bool,
                    context: DistributedContext | None = None) -> Path:
    """The directory a training run writes into, checked before any expensive work (see the module docstring).

    Args:
        run_dir: ``--run-dir``; ``None``: the resumed checkpoint's directory, else a new ``<root>/<time>``.
        root: Where the script's runs go by default (``runs/teacher``, ``runs/student/<ablation>``, ...).
        resume: ``--resume``: the checkpoint the run continues (``latest`` pointers are followed).
        overwrite: ``--overwrite``: a new run may replace the checkpoint in ``run_dir``.
        context: The data-parallel group: every rank gets rank 0's new directory name.

    Returns:
        The run directory (not created yet).

    Raises:
        RunDirError: if ``run_dir`` holds a checkpoint that this run neither resumes nor may overwrite, or is a file.
    """
    from unitracker.fileio import resolve_latest

    if resume is not None:
        resume = resolve_latest(resume)
    if run_dir is None:
        run_dir = resume.parent if resume is not None else _new_run_dir(root, context)
    run_dir = resolve_latest(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"--run-dir {run_dir} is a file, not a directory")
    held = sorted(run_dir.glob("*.pt")) if run_dir.is_dir() else []
    resumes_here = resume is not None and resume.resolve().parent == run_dir.resolve()
    if held and not resumes_here and not overwrite:
        raise RunDirError(f"--run-dir {run_dir} holds the checkpoint of another run ({held[0].name}): pass --resume "
                          f"{run_dir / RUN_CHECKPOINT} to continue it, --overwrite to replace it, or another --run-dir")
    return run_dir


def announce_run_dir(run_dir: Path, *, overwrite: bool, defaulted: bool, log) -> None:
    """Create the run directory, say where the run writes (and that it replaces a checkpoint, with ``--overwrite``),
    and point ``<root>/latest`` at a new default directory. Call on rank 0 once setup has succeeded."""
    from unitracker.fileio import write_latest

    replaced = sorted(run_dir.glob("*.pt")) if run_dir.is_dir() else []
    run_dir.mkdir(parents=True, exist_ok=True)
    if overwrite and replaced:
        log.print(f"--overwrite: this run replaces {', '.join(p.name for p in replaced)} in {run_dir}")
    if defaulted:
        write_latest(run_dir)
    log.print(f"run directory {run_dir}")


def _new_run_dir(root: Path, context: DistributedContext | None) -> Path:
    """``<root>/<local time>[-k]`` that does not exist yet, the same name on every rank (rank 0 picks it)."""
    stamp, suffix = int(time.time()), 1
    while (root / _stamp_name(stamp, suffix)).exists():
        suffix += 1
    if context is not None and context.is_distributed:
        agreed = torch.tensor([stamp, suffix] if context.is_main else [0, 0], dtype=torch.int64, device=context.device)
        context.all_reduce_sum_(agreed)
        stamp, suffix = (int(v) for v in agreed.tolist())
    return root / _stamp_name(stamp, suffix)


def _stamp_name(stamp: int, suffix: int) -> str:
    name = time.strftime(_RUN_STAMP, time.localtime(stamp))
    return name if suffix == 1 else f"{name}-{suffix}"


def teacher_layout(obs_layout) -> dict[str, str]:
    """What a teacher checkpoint's inputs and outputs mean (its oracle and critic observations; the student's
    history and future windows do not enter them, so students of any window can load the same teacher)."""
    sizes = {"teacher": obs_layout.teacher_size, "critic": obs_layout.critic_size,
             "body_count": obs_layout.body_count, "joint_count": obs_layout.joint_count}
    return {"obs": json.dumps(sizes, sort_keys=True), "actions": ",".join(robot.ACTUATED_JOINT_NAMES),
            "actor_obs": "teacher", "critic_obs": "critic"}


def student_layout(obs_layout, arch) -> dict[str, str]:
    """What a student checkpoint's inputs and outputs mean (all windows included: they shape its input)."""
    return {"obs": json.dumps(obs_layout.describe(), sort_keys=True), "actions": ",".join(robot.ACTUATED_JOINT_NAMES),
            "arch": arch.value, "teacher_obs": "teacher", "student_obs": "student"}


def _config(cls, values: dict):
    """A frozen config dataclass from checkpoint plain data (lists back to tuples)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if k in names})


def load_student(path: Path, obs_layout, device: torch.device | str):
    """The deployable student of a ``train/student.py`` checkpoint: ``forward(student_obs) -> action``.

    The CVAE acts through its prior mean (deterministic); the MLP baseline directly.
    """
    from unitracker.learn.checkpoint import CheckpointKind, load_checkpoint, read_checkpoint
    from unitracker.learn.cvae import CVAEConfig
    from unitracker.learn.normalizer import ObsNormalizer
    from unitracker.learn.student import DeployableStudent, MLPStudentConfig, StudentArch, build_student_network

    arch = StudentArch(read_checkpoint(path, kind=CheckpointKind.STUDENT)["layout"]["arch"])
    checkpoint = load_checkpoint(path, layout=student_layout(obs_layout, arch), restore_global_rng=False)
    args = checkpoint.config["args"]
    network = build_student_network(
        arch, teacher_obs_dim=obs_layout.teacher_size, student_obs_dim=obs_layout.student_size,
        proprio_dim=obs_layout.history_length * obs_layout.proprio_size, action_dim=obs_layout.joint_count,
        cvae=_config(CVAEConfig, args["cvae"]), mlp=_config(MLPStudentConfig, args["mlp"]),
        generator=torch.Generator(), device=device)
    normalized = any(key.startswith("student.") for key in checkpoint.learner["normalizers"])
    normalizer = ObsNormalizer(obs_layout.student_size, clip=args["dagger"]["obs_clip"], device=device) \
        if normalized else None
    student = DeployableStudent(network, normalizer)
    student.load_learner_state(checkpoint.learner)
    return student.eval()


def load_teacher(path: Path, obs_layout, device: torch.device | str):
    """The frozen PPO teacher of a ``train/teacher.py`` checkpoint, and a digest of its weights and normalisers.

    Only the actor-critic and the normalisers are loaded, into a PPO of one env: ``act_inference`` (the action
    mean on the normalised oracle observation) needs nothing else, and the optimiser and episode buffers of the
    teacher's run are sized for its env count.

    Returns:
        ``(ppo, digest)``: act with ``ppo.act_inference(obs)``.
    """
    from unitracker.learn.checkpoint import load_checkpoint
    from unitracker.learn.models import ActorCritic, ActorCriticConfig
    from unitracker.learn.ppo import PPO, PPOConfig

    checkpoint = load_checkpoint(path, layout=teacher_layout(obs_layout), restore_global_rng=False)
    args = checkpoint.config["args"]
    model = _config(ActorCriticConfig, args["model"])
    ppo_config = dataclasses.replace(_config(PPOConfig, args["ppo"]), steps_per_env=1, mini_batch_count=1)
    actor_critic = ActorCritic(obs_layout.teacher_size, obs_layout.critic_size, obs_layout.joint_count, model,
                               generator=torch.Generator(), device=device)
    teacher = PPO(actor_critic, 1, ppo_config, device=device)
    teacher.actor_critic.load_state_dict(checkpoint.learner["actor_critic"])
    teacher.normalizers.load_state_dict(checkpoint.learner["normalizers"])
    teacher.actor_critic.eval().requires_grad_(False)
    teacher.normalizers.eval()
    digest = hashlib.sha256()
    for part in ("actor_critic", "normalizers"):
        for name, tensor in sorted(checkpoint.learner[part].items()):
            digest.update(name.encode())
            digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return teacher, digest.hexdigest()


class RolloutTally:
    """Sums over one rollout of every reward term and done reason (all envs and steps, kept on the device)."""

    def __init__(self, term_names: tuple[str, ...], device: torch.device):
        from unitracker.kernels.terminations import INVALID_BITS, DoneReason

        self.term_names = term_names
        self.reasons = [reason for reason in DoneReason if reason != DoneReason.NONE]
        self.invalid = [reason for reason in self.reasons if reason & int(INVALID_BITS)]
        self.terms = torch.zeros(len(term_names), device=device)
        self.dones = torch.zeros(len(self.reasons), device=device)
        self.invalid_counts: dict[str, int] = {}
        """Ends of the last counted rollout by each invalid done reason (non-finite action or state, overflow)."""

    def add(self, info: dict) -> None:
        """Count one env step (``info`` of :meth:`unitracker.env.TrackingEnv.step`)."""
        self.terms += info["reward_terms"].sum(dim=0)
        self.dones += torch.stack([((info["done_reason"] & int(r)) != 0).sum() for r in self.reasons])

    def scalars(self, samples: int) -> dict[str, float]:
        """Per-sample means as ``reward/<term>`` and ``done/<reason>`` (one host sync), then start afresh."""
        out = {f"reward/{n}": v / samples for n, v in zip(self.term_names, self.terms.tolist())}
        counts = self.dones.tolist()
        out |= {f"done/{r.name.lower()}": v / samples for r, v in zip(self.reasons, counts)}
        self.invalid_counts = {r.name.lower(): int(v) for r, v in zip(self.reasons, counts) if r in self.invalid and v}
        self.terms.zero_()
        self.dones.zero_()
        return out


    def invalid_message(self, iteration: int) -> str | None:
        """A line for the log when the last counted rollout held invalid transitions (else None)."""
        if not self.invalid_counts:
            return None
        counts = ", ".join(f"{count} {name}" for name, count in self.invalid_counts.items())
        return (f"iteration {iteration}: invalid env steps ({counts}) on this process: those envs were reset alone and "
                "their transitions left out of learning")


def rank_checkpoint(path: Path, rank: int) -> Path:
    """The checkpoint file of process ``rank`` for a run whose checkpoint is ``path``: rank 0's is the run's own;
    every other rank keeps its own env, sampler and generator states (its envs differ) beside it, as
    ``<stem>.rank<r>.pt``. A resume reads each rank's own."""
    return path if rank == 0 else path.with_name(f"{path.stem}.rank{rank}{path.suffix}")


def budget_exhausted(context, started: float, last_iteration_s: float, budget_s: float | None) -> bool:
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


def train_iteration(env, obs, collect: Callable, update: Callable[[], dict[str, Any]],
                    device: torch.device) -> tuple[Any, dict[str, Any], IterationTimes]:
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


def start_process(device: str, *, tf32: bool) -> DistributedContext:
    """Set a training process's torch numerics, then join the data-parallel group (or run alone).

    Denormals are flushed to zero: Adam's second moments and the small output layers underflow to denormals, which
    run ~50x slower on CPUs. With ``tf32`` the networks' float32 matmuls may run on CUDA tensor cores with TF32
    inputs (10-bit mantissa, float32 accumulation): at fp32 rate the PPO update of the teacher, about 10 MFLOP per
    sample and epoch for its actor and critic, takes as long as the rollout. The env's Warp kernels are unaffected.
    """
    torch.set_flush_denormal(True)
    torch.backends.cuda.matmul.allow_tf32 = tf32
    torch.backends.cudnn.allow_tf32 = tf32
    return init_distributed(device=device)


def synchronize(device: torch.device) -> None:
    """Wait for the device (so wall times measure finished work)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def plain(value):
    """A configuration as plain data (dicts, lists, scalars, strings) for JSON files and checkpoints."""
    if dataclasses.is_dataclass(value):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, enum.Enum):
        return value.value
    return value
