"""Atomic training checkpoints that hold everything needed to resume bitwise, and refuse a foreign layout.

A checkpoint is one ``torch.save`` file holding::

    {"format": 1, "iteration": int, "learner": learner.state_dict(), "rng": {...}, "config": {...},
     "layout": {...}, "layout_digest": str, "extra": {...}}

``learner`` is the learner's own state (for :class:`~unitracker.learn.ppo.PPO`: networks, optimiser moments,
normalisers, its generator, learning rate); ``rng`` the global generators (torch CPU, every initialised CUDA device,
NumPy's legacy global state), restored on load for code outside the learner that draws from them; ``config`` the
run's configuration as plain data; ``extra`` whatever else the caller must resume (sampler, curriculum, env state).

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
naming the entries that differ, or the kinds (:class:`CheckpointKind`: teacher, student, adapted) when a checkpoint
of one script is given to another.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import os
import pickle
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from unitracker.fileio import resolve_latest, write_atomic
from unitracker.learn.normalizer import ObsNormalizer

__all__ = ["INFERENCE_EXTRA", "INFERENCE_LEARNER", "Checkpoint", "CheckpointError", "CheckpointKind",
           "CheckpointMismatchError", "average_checkpoints", "keep_checkpoint", "layout_digest", "layout_kind",
           "load_checkpoint", "read_checkpoint", "save_checkpoint", "strip_checkpoint"]

_FORMAT = 1
_NUMPY_TAG = "__numpy__"
_KEYS = ("format", "iteration", "learner", "rng", "config", "layout", "layout_digest", "extra")
_ZIP_MAGIC = b"PK\x03\x04"  # torch.save writes a zip archive

Layout = str | Mapping[str, str]


class CheckpointError(ValueError):
    """A file that is not a readable unitracker checkpoint; the message names the file and what is wrong."""


class CheckpointMismatchError(CheckpointError):
    """A checkpoint was written for another observation layout, joint order or script than the one loading it."""


class CheckpointKind(enum.Enum):
    """Which training script wrote a checkpoint, read from its layout."""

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
    """The kind of a checkpoint layout (:func:`unitracker.learn.runs.teacher_layout`, ``student_layout``,
    :func:`unitracker.learn.residual.adapt_layout`), or None for a layout of none of the scripts."""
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
    return Checkpoint(path=path, iteration=int(state["iteration"]), learner=_decode(state["learner"]),
                      config=_decode(state["config"]),
                      layout=dict(state["layout"]), extra=_decode(state["extra"]))


INFERENCE_LEARNER = ("actor_critic", "network", "normalizers")
"""Learner entries a policy needs to act: the networks (PPO's ``actor_critic``, DAgger's ``network``) and the
observation normalisers."""
INFERENCE_EXTRA = ("student", "teacher_digest", "averaged_iterations", "ema")
"""Extra entries a policy needs to act or be identified: an adapted policy's frozen student, a student's teacher, the
iterations an averaged policy's weights come from, the decay and length of a moving average shipped instead of the
weights."""
_NETWORKS = ("actor_critic", "network")


def keep_checkpoint(path: str | os.PathLike, iteration: int) -> Path:
    """Keep the checkpoint of ``iteration`` at ``path`` as ``<its directory>/kept/<iteration>.pt`` beside the latest.

    A hard link where the file system allows it (no copy; the next :func:`save_checkpoint` replaces ``path`` with a new
    file and leaves the kept one alone), else a copy. Returns the kept file's path.
    """
    path = Path(path)
    kept = path.parent / "kept" / f"{iteration}.pt"
    kept.parent.mkdir(exist_ok=True)
    kept.unlink(missing_ok=True)
    try:
        os.link(path, kept)
    except OSError:
        shutil.copyfile(path, kept)
    return kept


def strip_checkpoint(source: str | os.PathLike, target: str | os.PathLike, *,
                     drop_network: tuple[str, ...] = (), half: bool = False, ema: bool = False) -> Path:
    """Write a copy of a checkpoint that holds only what its policy needs to act, to ship or to commit.

    The optimiser moments, episode buffers, generators and env state go (a stripped checkpoint is not resumable);
    the iteration, config and layout stay, so every loader of the full checkpoint loads the stripped one.

    Args:
        drop_network: Name prefixes of ``learner["network"]`` entries to leave out as well (a CVAE student's
            ``training_only`` encoder: its deployable loader accepts their absence).
        half: Store the networks' floating-point weights as float16 (half the file; ``load_state_dict`` casts them
            back to the module's float32, so the policy acts with weights rounded to 11 significant bits). The
            normalisers keep their precision, also those inside a network (an adapted policy's).
        ema: Ship the moving average of the weights kept in training (a student's, ``DAggerConfig.ema_decay``; an
            adapted policy's decoder, ``train/adapt.py --ema-decay``) in their place, with ``extra["ema"]`` holding
            its decay and the updates averaged.

    Raises:
        ValueError: if ``source`` is not a checkpoint of this format, or holds no networks, or (with ``ema``) no
            moving average.
    """
    source = Path(source)
    state = _read(source)
    if ema:
        average = state["learner"].get("ema")
        if average is None:
            raise ValueError(f"{source} keeps no moving average of its weights (train with --dagger.ema-decay, "
                             "or train/adapt.py --ema-decay)")
        key = next(key for key in _NETWORKS if key in state["learner"])
        network = dict(state["learner"][key], **average["weights"])  # the average may cover part of the network
        state = dict(state, learner=dict(state["learner"], **{key: network}),
                     extra=dict(state["extra"], ema={"decay": average["decay"], "count": average["count"]}))
    return _write_inference(state, source, target, drop_network, half)


def average_checkpoints(sources: list[str | os.PathLike], target: str | os.PathLike, *,
                        drop_network: tuple[str, ...] = (), half: bool = False) -> Path:
    """Write a stripped checkpoint (as :func:`strip_checkpoint`) whose networks are the mean of several checkpoints'.

    Weight averaging over checkpoints of one run some iterations apart, as in stochastic weight averaging: late in
    training, single checkpoints a few iterations apart can differ by several clips of success while the loss barely
    moves, and their mean is a point between them that is often better than each (measured in
    ``docs/results/README.md``). Every floating-point network weight is averaged (in float64, then cast back; one
    source comes back unchanged); the normalisers (also those inside a network), iteration, config and extra come
    from the last source, and
    ``extra["averaged_iterations"]`` lists the sources' iterations.

    Raises:
        ValueError: if no source is given, a source is not a checkpoint, or the sources' networks differ in names,
            shapes or non-float entries, or their frozen student or teacher differ.
        CheckpointMismatchError: if the sources were written for different layouts.
    """
    sources = [Path(source) for source in sources]
    if not sources:
        raise ValueError("average_checkpoints needs at least one checkpoint")
    states = [_read(source) for source in sources]
    last = states[-1]
    for source, state in zip(sources[:-1], states[:-1]):
        if state["layout_digest"] != last["layout_digest"]:
            raise CheckpointMismatchError(f"{source} and {sources[-1]} were written for different layouts")
        if _frozen(state) != _frozen(last):
            raise ValueError(f"{source} and {sources[-1]} come from different teachers or frozen students: not "
                             "checkpoints of one run")
    learner = dict(last["learner"])
    for key in _NETWORKS:
        if key not in learner:
            continue
        networks = [state["learner"].get(key) or {} for state in states]
        if any(network.keys() != learner[key].keys() for network in networks):
            raise ValueError(f"the checkpoints' {key} hold different entries: not one architecture")
        averaged = {}
        for name, value in learner[key].items():
            if any(network[name].shape != value.shape for network in networks):
                raise ValueError(f"the checkpoints' {key} differ at {name!r}: not one architecture")
            if value.is_floating_point() and not _is_statistic(name):
                mean = sum(network[name].double() for network in networks) / len(networks)
                averaged[name] = mean.to(value.dtype)
            elif _is_statistic(name) or all(torch.equal(network[name], value) for network in networks):
                averaged[name] = value
            else:
                raise ValueError(f"the checkpoints' {key} differ in the non-float entry {name!r}")
        learner[key] = averaged
    state = dict(last, learner=learner,
                 extra=dict(last["extra"], averaged_iterations=[int(state["iteration"]) for state in states]))
    return _write_inference(state, sources[-1], target, drop_network, half)


def _read(source: Path) -> dict[str, Any]:
    return read_checkpoint(source)


def _write_inference(state: dict[str, Any], source: Path, target: str | os.PathLike,
                     drop_network: tuple[str, ...], half: bool) -> Path:
    learner = {key: value for key, value in state["learner"].items() if key in INFERENCE_LEARNER}
    if drop_network and "network" in learner:
        learner["network"] = {k: v for k, v in learner["network"].items() if not k.startswith(drop_network)}
    if half:
        for key in _NETWORKS:
            if key in learner:
                learner[key] = {k: v.half() if v.is_floating_point() and not _is_statistic(k) else v
                                for k, v in learner[key].items()}
    if not learner.keys() - {"normalizers"}:
        raise ValueError(f"{source} holds no networks (learner entries {sorted(state['learner'])})")
    return save_checkpoint(target, iteration=state["iteration"], learner=learner,
                           layout=state["layout"], config=_decode(state["config"]),
                           extra={k: v for k, v in _decode(state["extra"]).items() if k in INFERENCE_EXTRA})


def _is_statistic(name: str) -> bool:
    """Whether a network entry is a normaliser's statistic (an adapted policy keeps its normalisers in its module)."""
    return name.rsplit(".", 1)[-1] in ObsNormalizer.STATISTICS


def _frozen(state: dict[str, Any]) -> tuple[Any, Any]:
    """What a checkpoint's policy was trained from: its teacher's digest and its frozen student's digest (or None)."""
    student = state["extra"].get("student")
    return state["extra"].get("teacher_digest"), None if student is None else student["digest"]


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
