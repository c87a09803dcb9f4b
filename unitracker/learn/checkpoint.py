"""Checkpoints: the one home of their file format, their kinds, layouts and readers.

A checkpoint is one ``torch.save`` file holding::

    {"format": 1, "iteration": int, "learner": learner.state_dict(), "rng": {...}, "config": {...},
     "layout": {...}, "layout_digest": str, "extra": {...}}

``learner`` is the learner's own state (for :class:`~unitracker.learn.ppo.PPO`: networks, optimiser moments,
normalisers, its generator, learning rate); ``rng`` the global generators (torch CPU, every initialised CUDA device,
NumPy's legacy global state), restored on load for code outside the learner that draws from them; ``config`` the
run's configuration as plain data (:func:`plain`); ``extra`` whatever else the caller must resume (sampler,
curriculum, env state).

Safety: the file is written atomically (:func:`unitracker.fileio.write_atomic`: a temporary file beside the target,
fsynced, then ``os.replace``), so an interrupted save leaves the previous checkpoint intact, and the next save removes
the temporary file it left. Reading goes through :func:`read_checkpoint` alone, with ``torch.load(weights_only=True)``
(no pickled code runs); to allow that, NumPy arrays and scalars in the state are stored as tensors and restored as
NumPy on load, enums as their values, dataclasses as dicts, and anything else that is not plain data (str, int, float,
bool, None, tensors, lists, tuples, dicts with str keys) is rejected when saving. A file that is missing, empty,
truncated, not a torch file, not a checkpoint or of another format raises :class:`CheckpointError` naming the file
and the problem.

Layout: the caller describes what the networks' inputs and outputs mean (observation layout, joint order), as a
string or a mapping of strings; loading with a different description raises :class:`CheckpointMismatchError`
naming the entries that differ. The training scripts write three kinds (:class:`CheckpointKind`), each with its
layout (:func:`teacher_layout`, :func:`student_layout`, :func:`adapt_layout`) and its reader (:func:`load_teacher`,
:func:`load_student`, :func:`load_adapted`); a checkpoint of one kind given where another is needed is refused naming
both. :func:`trained_env_config` reads the env settings a policy was trained with.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import os
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from unitracker import robot
from unitracker.fileio import resolve_latest, write_atomic

__all__ = [
    "Checkpoint",
    "CheckpointError",
    "CheckpointKind",
    "CheckpointMismatchError",
    "adapt_layout",
    "checkpoint_kind",
    "from_plain",
    "layout_digest",
    "layout_kind",
    "load_adapted",
    "load_checkpoint",
    "load_deployable",
    "load_student",
    "load_teacher",
    "open_checkpoint",
    "plain",
    "read_checkpoint",
    "save_checkpoint",
    "student_layout",
    "teacher_layout",
    "trained_dataset",
    "trained_env_config",
]

_FORMAT = 1
_NUMPY_TAG = "__numpy__"
_KEYS = ("format", "iteration", "learner", "rng", "config", "layout", "layout_digest", "extra")
_ZIP_MAGIC = b"PK\x03\x04"  # torch.save writes a zip archive

Layout = str | Mapping[str, str]


class CheckpointError(ValueError):
    """A file that is not a readable unitracker checkpoint; the message names the file and what is wrong."""


class CheckpointMismatchError(CheckpointError):
    """A checkpoint was written for another observation layout, joint order or script than the one loading it."""


class CheckpointKind(enum.StrEnum):
    """Which training script wrote a checkpoint, read from its layout (:func:`layout_kind`)."""

    TEACHER = "teacher"
    """``train/teacher.py``: a PPO actor-critic on the oracle observation."""
    STUDENT = "student"
    """``train/student.py``: a CVAE or MLP student on the deployable observation."""
    ADAPTED = "adapted"
    """``train/adapt.py``: a residual decoder on a frozen student (or from scratch)."""

    @property
    def script(self) -> str:
        return {"teacher": "train/teacher.py", "student": "train/student.py", "adapted": "train/adapt.py"}[self.value]

    def describe(self) -> str:
        """``"a teacher checkpoint (train/teacher.py)"``."""
        return f"{'an' if self is CheckpointKind.ADAPTED else 'a'} {self.value} checkpoint ({self.script})"


def layout_kind(layout: Mapping[str, str]) -> CheckpointKind | None:
    """The kind of a checkpoint layout (:func:`teacher_layout`, :func:`student_layout`, :func:`adapt_layout`), or
    None for a layout of none of the scripts. Layouts name no kind outright (their digests are those of the
    checkpoints already written): an adapted layout has ``adapt``, a student's ``arch``, a teacher's
    ``actor_obs: teacher``."""
    if "adapt" in layout:
        return CheckpointKind.ADAPTED
    if "arch" in layout:
        return CheckpointKind.STUDENT
    if layout.get("actor_obs") == "teacher":
        return CheckpointKind.TEACHER
    return None


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint."""

    path: Path
    """File it was read from."""
    iteration: int
    """Training iterations completed when it was written."""
    learner: dict[str, Any]
    """The learner's ``state_dict()``, tensors on the CPU (``load_state_dict`` methods copy them to their device)."""
    config: Any
    """The run configuration as plain data (dicts, lists, scalars)."""
    layout: dict[str, str]
    """The layout description it was written with (a string layout is stored as ``{"layout": s}``)."""
    extra: dict[str, Any]
    """The caller's extra state (sampler, curriculum, env), NumPy arrays restored as NumPy."""


def layout_digest(layout: Layout) -> str:
    """SHA-256 hex digest of a layout description (a string, or a mapping hashed as sorted canonical JSON)."""
    return hashlib.sha256(json.dumps(_layout_dict(layout), sort_keys=True).encode()).hexdigest()


def save_checkpoint(path: str | os.PathLike, *, iteration: int, learner: Mapping[str, Any], layout: Layout,
                    config: Any = None, extra: Mapping[str, Any] | None = None) -> Path:
    """Write a checkpoint atomically (temporary file, fsync, ``os.replace``). With several processes each rank writes
    its own file (:func:`unitracker.learn.runs.rank_checkpoint`).

    Args:
        path: Target file; its directory is created if missing.
        iteration: Training iterations completed.
        learner: The learner's ``state_dict()``.
        layout: Observation layout / joint-order description the checkpoint is valid for.
        config: The run configuration (a dataclass, a mapping or plain data).
        extra: More state to resume: sampler, curriculum, env (plain data, tensors, NumPy arrays).

    Returns:
        The path written.

    Raises:
        TypeError: if some value is not storable as plain data (the message names its key path); nothing is
            written then.
    """
    path = Path(path)
    state = {
        "format": _FORMAT,
        "iteration": int(iteration),
        "learner": _encode(learner, "learner"),
        "rng": _global_rng_state(),
        "config": _encode(config, "config"),
        "layout": _layout_dict(layout),
        "layout_digest": layout_digest(layout),
        "extra": _encode(dict(extra or {}), "extra"),
    }
    return write_atomic(path, lambda file: torch.save(state, file))


def read_checkpoint(path: str | os.PathLike, *, kind: CheckpointKind | None = None) -> dict[str, Any]:
    """The stored state of a checkpoint file, as :func:`save_checkpoint` wrote it (tensors on the CPU, NumPy arrays
    still encoded), after checking that it is one. The one reader of checkpoint files: every loader goes through it.

    ``latest`` pointers in ``path`` are followed (:func:`unitracker.fileio.resolve_latest`).

    Args:
        kind: The kind the caller needs; another kind raises :class:`CheckpointMismatchError` naming both.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is a directory, empty, truncated, not a torch file, holds pickled objects,
            is not a unitracker checkpoint or of another format (the message names the file and the problem).
    """
    path = resolve_latest(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    if not path.is_file():
        raise CheckpointError(f"{path} is a directory, not a checkpoint file (its checkpoint.pt?)")
    with open(path, "rb") as file:
        head = file.read(len(_ZIP_MAGIC))
    if not head:
        raise CheckpointError(f"{path} is empty (0 bytes): not a checkpoint (a copy or save that was cut off?)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        if head != _ZIP_MAGIC:
            raise CheckpointError(f"{path} is not a torch checkpoint file (it does not start as one)") from None
        # torch's message would advise weights_only=False, which runs whatever code the file holds: never do that.
        raise CheckpointError(f"{path} holds pickled Python objects besides tensors and plain data: not a unitracker "
                              "checkpoint (it is not unpickled, which could run code from the file)") from None
    except Exception as error:  # noqa: BLE001 -- a damaged archive or stray bytes raise many types inside torch.load
        if head == _ZIP_MAGIC:
            raise CheckpointError(f"{path} is truncated or damaged: a torch archive that cannot be read "
                                  f"({type(error).__name__}); the run's previous save or a copy may be whole") from None
        raise CheckpointError(f"{path} is not a torch checkpoint file (it does not start as one)") from None
    if not isinstance(state, dict) or "format" not in state:
        held = f"keys {sorted(map(str, state))[:6]}" if isinstance(state, dict) else f"a {type(state).__name__}"
        raise CheckpointError(f"{path} is a torch file but not a unitracker checkpoint (it holds {held})")
    if state["format"] != _FORMAT:
        raise CheckpointError(f"{path} is a checkpoint of format {state['format']!r}; this version reads format "
                              f"{_FORMAT}")
    missing = [key for key in _KEYS if key not in state]
    if missing or not isinstance(state["layout"], dict):
        raise CheckpointError(f"{path} is not a whole unitracker checkpoint (it lacks {missing or ['layout']})")
    stored = layout_kind(state["layout"])
    if kind is not None and stored is not kind:
        what = stored.describe() if stored is not None else "not a checkpoint of a training script"
        raise CheckpointMismatchError(f"{path} is {what}; {kind.describe()} is needed here")
    return state


def load_checkpoint(path: str | os.PathLike, *, layout: Layout, restore_global_rng: bool = True) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`, refusing one of another layout.

    Args:
        path: Checkpoint file (``latest`` pointers are followed).
        layout: The layout description of the code loading it; must equal the stored one.
        restore_global_rng: Set the global torch (CPU and saved CUDA devices) and NumPy generators to their
            saved states.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointMismatchError: if the stored layout differs from ``layout`` (the message names the kinds when a
            checkpoint of one script is loaded by another, else lists the differing entries).
        CheckpointError: if the file is not a checkpoint of this format (:func:`read_checkpoint`).
    """
    expected = _layout_dict(layout)
    state = read_checkpoint(path, kind=layout_kind(expected))
    path = resolve_latest(path)
    if state["layout_digest"] != layout_digest(expected):
        stored = state["layout"]
        differing = sorted(key for key in stored.keys() | expected.keys() if stored.get(key) != expected.get(key))
        lines = [f"  {key}: checkpoint {stored.get(key, '<missing>')!r}, expected {expected.get(key, '<missing>')!r}"
                 for key in differing]
        raise CheckpointMismatchError(f"checkpoint {path} was written for another layout (observation windows, "
                                      "joint order or architecture); differing entries:\n" + "\n".join(lines))
    if restore_global_rng:
        _set_global_rng_state(state["rng"])
    return _decoded(path, state)


def open_checkpoint(path: str | os.PathLike, *, kind: CheckpointKind | None = None) -> Checkpoint:
    """A checkpoint of whatever layout, decoded (NumPy arrays restored); the global generators are left alone.

    For code that copies a checkpoint whatever it holds (:mod:`unitracker.learn.shipping`); a policy loads through
    :func:`load_checkpoint`, which checks the layout.
    """
    state = read_checkpoint(path, kind=kind)
    return _decoded(resolve_latest(path), state)


def _decoded(path: Path, state: Mapping[str, Any]) -> Checkpoint:
    return Checkpoint(path=path, iteration=int(state["iteration"]), learner=_decode(state["learner"]),
                      config=_decode(state["config"]), layout=dict(state["layout"]), extra=_decode(state["extra"]))


# Plain data -------------------------------------------------------------------------------------------------------


def plain(value: Any) -> Any:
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


def from_plain(cls: type, values: Mapping[str, Any]) -> Any:
    """The frozen config dataclass ``cls`` from its :func:`plain` data: lists back to tuples, enum values back to
    enums (fields whose default is an enum). Keys that are not fields of ``cls`` are ignored, missing fields keep
    their defaults, so a config written before a field was added or removed still loads."""
    kwargs = {}
    for field in dataclasses.fields(cls):
        if field.name not in values:
            continue
        value = values[field.name]
        if isinstance(field.default, enum.Enum):
            value = type(field.default)(value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[field.name] = value
    return cls(**kwargs)


# Layouts of the three kinds ---------------------------------------------------------------------------------------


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


def adapt_layout(obs_layout, *, from_scratch: bool) -> dict[str, str]:
    """What an adaptation checkpoint's inputs and outputs mean (``adapt``: ``residual`` on a student or ``scratch``)."""
    return {"obs": json.dumps(obs_layout.describe(), sort_keys=True), "actions": ",".join(robot.ACTUATED_JOINT_NAMES),
            "adapt": "scratch" if from_scratch else "residual", "actor_obs": "student", "critic_obs": "critic"}


# Readers of the three kinds ---------------------------------------------------------------------------------------


def checkpoint_kind(path: str | os.PathLike) -> CheckpointKind:
    """What a checkpoint holds, read from its layout.

    Raises:
        CheckpointError: if ``path`` is not a checkpoint of one of the training scripts (naming the problem).
    """
    kind = layout_kind(read_checkpoint(path)["layout"])
    if kind is None:
        raise CheckpointMismatchError(f"{path} is a checkpoint, but of none of train/teacher.py, train/student.py and "
                                      "train/adapt.py")
    return kind


def load_teacher(path: str | os.PathLike, obs_layout, device: torch.device | str):
    """The frozen PPO teacher of a ``train/teacher.py`` checkpoint, and a digest of its weights and normalisers.

    Only the actor-critic and the normalisers are loaded, into a PPO of one env: ``act_inference`` (the action
    mean on the normalised oracle observation) needs nothing else, and the optimiser and episode buffers of the
    teacher's run are sized for its env count.

    Returns:
        ``(ppo, digest)``: act with ``ppo.act_inference(obs)``.
    """
    from unitracker.learn.models import ActorCritic, ActorCriticConfig
    from unitracker.learn.ppo import PPO, PPOConfig

    checkpoint = load_checkpoint(path, layout=teacher_layout(obs_layout), restore_global_rng=False)
    args = checkpoint.config["args"]
    model = from_plain(ActorCriticConfig, args["model"])
    ppo_config = dataclasses.replace(from_plain(PPOConfig, args["ppo"]), steps_per_env=1, mini_batch_count=1)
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


def load_student(path: str | os.PathLike, obs_layout, device: torch.device | str):
    """The deployable student of a ``train/student.py`` checkpoint: ``forward(student_obs) -> action``.

    The CVAE acts through its prior mean (deterministic); the MLP baseline directly.
    """
    from unitracker.learn.cvae import CVAEConfig
    from unitracker.learn.normalizer import ObsNormalizer
    from unitracker.learn.student import DeployableStudent, MLPStudentConfig, StudentArch, build_student_network

    arch = StudentArch(read_checkpoint(path, kind=CheckpointKind.STUDENT)["layout"]["arch"])
    checkpoint = load_checkpoint(path, layout=student_layout(obs_layout, arch), restore_global_rng=False)
    args = checkpoint.config["args"]
    network = build_student_network(
        arch, teacher_obs_dim=obs_layout.teacher_size, student_obs_dim=obs_layout.student_size,
        proprio_dim=obs_layout.history_length * obs_layout.proprio_size, action_dim=obs_layout.joint_count,
        cvae=from_plain(CVAEConfig, args["cvae"]), mlp=from_plain(MLPStudentConfig, args["mlp"]),
        generator=torch.Generator(), device=device)
    normalized = any(key.startswith("student.") for key in checkpoint.learner["normalizers"])
    normalizer = ObsNormalizer(obs_layout.student_size, clip=args["dagger"]["obs_clip"], device=device) \
        if normalized else None
    student = DeployableStudent(network, normalizer)
    student.load_learner_state(checkpoint.learner)
    return student.eval()


def load_adapted(path: str | os.PathLike, obs_layout, device: torch.device | str):
    """The adapted policy (:class:`~unitracker.learn.residual.ResidualPolicy`) of a ``train/adapt.py`` checkpoint,
    its frozen student rebuilt from the checkpoint alone.

    ``policy(obs["student"])`` plays ``a_final``; ``policy.student(obs["student"])`` the student alone.
    """
    from unitracker.learn.residual import ResidualConfig, ResidualPolicy, student_from_record

    mode = read_checkpoint(path, kind=CheckpointKind.ADAPTED)["layout"]["adapt"]
    if mode not in ("residual", "scratch"):
        raise CheckpointMismatchError(f"{path} is an adaptation checkpoint of an unknown mode {mode!r}")
    checkpoint = load_checkpoint(path, layout=adapt_layout(obs_layout, from_scratch=mode == "scratch"),
                                 restore_global_rng=False)
    record = checkpoint.extra["student"]
    student = None if record is None else student_from_record(record, obs_layout, device)
    config = from_plain(ResidualConfig, checkpoint.config["args"]["residual"])
    policy = ResidualPolicy(student, obs_layout.student_size, obs_layout.critic_size, obs_layout.joint_count,
                            config, generator=torch.Generator(), device=device)
    policy.load_state_dict(checkpoint.learner["actor_critic"])
    return policy.eval()


def load_deployable(path: str | os.PathLike, obs_layout, device: torch.device | str):
    """The deployable policy of a student or adaptation checkpoint: ``forward(student_obs [N, D]) -> action [N, 23]``
    (a student's prior mean, or the student plus its residual decoder, ``a + ã``), on the deployable observation only.

    Raises:
        ValueError: for a teacher checkpoint (it reads the oracle observation, which no robot has).
    """
    kind = checkpoint_kind(path)
    if kind is CheckpointKind.ADAPTED:
        return load_adapted(path, obs_layout, device)
    if kind is CheckpointKind.STUDENT:
        return load_student(path, obs_layout, device)
    raise ValueError(f"{path} is a teacher checkpoint: it reads the oracle observation and is not deployable")


# What a policy was trained with ------------------------------------------------------------------------------------


def trained_env_config(base, checkpoint: str | os.PathLike):
    """``base`` (an :class:`~unitracker.env.EnvConfig`) with the settings a checkpoint's policy was trained with that
    decide what it observes and what its actions do: the history and future windows, the PD gain scale, the action
    clip and scale. The rest (rewards, randomisation, sampling) reaches neither a deterministic evaluation nor an
    exported policy's contract.

    Raises:
        CheckpointError: if the checkpoint holds no env config (not written by a training script).
    """
    try:
        env = read_checkpoint(checkpoint)["config"]["env"]
    except (KeyError, TypeError):
        raise CheckpointError(f"{checkpoint} holds no env config (not written by a training script)") from None
    return dataclasses.replace(
        base,
        obs=dataclasses.replace(base.obs, history_length=env["obs"]["history_length"]),
        reference=dataclasses.replace(base.reference, future_count=env["reference"]["future_count"]),
        sim=dataclasses.replace(base.sim, gain_scale=env["sim"]["gain_scale"]),
        action=dataclasses.replace(base.action, clip=env["action"]["clip"],
                                   scale_multiplier=env["action"]["scale_multiplier"]),
    )


def trained_dataset(checkpoint: str | os.PathLike) -> dict[str, Any]:
    """The dataset settings a checkpoint's run trained on, as plain data (``seed_count``, ``families``, ``real``,
    ...; empty for a checkpoint written by no training script). Runs nest them as ``args["dataset"]``; checkpoints
    written before kept them flat in ``args``, and their other keys come along."""
    args = (read_checkpoint(checkpoint)["config"] or {}).get("args", {})
    return args.get("dataset", args)


def _layout_dict(layout: Layout) -> dict[str, str]:
    if isinstance(layout, str):
        return {"layout": layout}
    if not isinstance(layout, Mapping) or not all(isinstance(k, str) and isinstance(v, str)
                                                  for k, v in layout.items()):
        raise TypeError("a checkpoint layout is a string or a mapping of strings to strings")
    return dict(layout)


def _encode(value: Any, where: str) -> Any:
    """``value`` as data ``torch.load(weights_only=True)`` accepts (see the module docstring)."""
    if value is None or type(value) in (bool, int, float, str) or isinstance(value, (torch.Tensor, torch.Size)):
        return value
    if isinstance(value, enum.Enum):  # before the int/str subclass check: IntEnum, StrEnum
        return _encode(value.value, where)
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise TypeError(f"{where}: NumPy array of dtype {value.dtype} cannot be stored in a checkpoint")
        return {_NUMPY_TAG: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return _encode(value.item(), where)
    for plain in (int, float, str):  # other subclasses of the plain types
        if isinstance(value, plain):
            return plain(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _encode({f.name: getattr(value, f.name) for f in dataclasses.fields(value)}, where)
    if isinstance(value, Mapping):
        encoded = {}
        for key, item in value.items():
            if not isinstance(key, (str, int)):
                raise TypeError(f"{where}: key {key!r} of type {type(key).__name__} cannot be stored in a checkpoint")
            encoded[key] = _encode(item, f"{where}.{key}")
        return encoded
    if isinstance(value, (list, tuple)):
        items = [_encode(item, f"{where}[{i}]") for i, item in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    raise TypeError(f"{where}: value of type {type(value).__name__} cannot be stored in a checkpoint")


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if value.keys() == {_NUMPY_TAG}:
            return value[_NUMPY_TAG].numpy()
        return {key: _decode(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_decode(item) for item in value]
    if isinstance(value, tuple):
        return tuple(_decode(item) for item in value)
    return value


def _global_rng_state() -> dict[str, Any]:
    kind, key, pos, has_gauss, cached_gaussian = np.random.get_state(legacy=True)
    state: dict[str, Any] = {
        "torch_cpu": torch.get_rng_state(),
        "numpy": {"kind": kind, "key": torch.from_numpy(key.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(cached_gaussian)},
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["torch_cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_global_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch_cpu"])
    numpy_state = state["numpy"]
    np.random.set_state((numpy_state["kind"], numpy_state["key"].numpy().astype(np.uint32), numpy_state["pos"],
                         numpy_state["has_gauss"], numpy_state["cached_gaussian"]))
    if "torch_cuda" in state and torch.cuda.is_available():
        saved = state["torch_cuda"]
        for index in range(min(len(saved), torch.cuda.device_count())):
            torch.cuda.set_rng_state(saved[index], device=index)
