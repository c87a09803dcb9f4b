"""The one checkpoint reader: each broken or foreign file is refused with its path and its problem, never with the
advice to unpickle it; temporary files of interrupted saves are removed by the next save; files follow the umask."""

from __future__ import annotations

import os
import socket
import time

import pytest
import torch

from unitracker.learn.checkpoint import (
    CheckpointError,
    CheckpointKind,
    CheckpointMismatchError,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)

TEACHER = {"obs": "{}", "actions": "a,b", "actor_obs": "teacher", "critic_obs": "critic"}
STUDENT = {"obs": "{}", "actions": "a,b", "arch": "cvae", "teacher_obs": "teacher", "student_obs": "student"}


class _Pickled:
    """Not plain data: a weights-only load refuses it."""


@pytest.fixture()
def teacher_checkpoint(tmp_path):
    return save_checkpoint(tmp_path / "teacher.pt", iteration=3, learner={"w": torch.arange(4096.0)}, layout=TEACHER)


def _broken_files(tmp_path, good):
    whole = good.read_bytes()
    files = {"truncated": whole[: len(whole) // 2], "empty": b"", "not a torch": os.urandom(4096)}
    paths = {}
    for problem, data in files.items():
        paths[problem] = tmp_path / f"{problem.replace(' ', '_')}.pt"
        paths[problem].write_bytes(data)
    paths["not a unitracker"] = tmp_path / "dict.pt"
    torch.save({"a": 1}, paths["not a unitracker"])
    paths["pickled"] = tmp_path / "pickled.pt"
    torch.save({"format": 1, "object": _Pickled()}, paths["pickled"])
    paths["format"] = tmp_path / "format.pt"
    torch.save({"format": 99}, paths["format"])
    paths["directory"] = tmp_path / "run"
    paths["directory"].mkdir()
    return paths


def test_each_broken_file_names_itself_and_its_problem(tmp_path, teacher_checkpoint):
    for problem, path in _broken_files(tmp_path, teacher_checkpoint).items():
        with pytest.raises(CheckpointError) as error:
            load_checkpoint(path, layout=TEACHER)
        message = str(error.value)
        assert str(path) in message, problem
        assert problem.split()[-1] in message, (problem, message)
        assert "weights_only" not in message, problem
        chained = error.value.__cause__ or (None if error.value.__suppress_context__ else error.value.__context__)
        assert chained is None, problem  # no torch traceback under ours
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        read_checkpoint(tmp_path / "missing.pt")


def test_another_kind_is_named(tmp_path, teacher_checkpoint):
    with pytest.raises(CheckpointMismatchError, match=r"teacher checkpoint \(train/teacher.py\).*student checkpoint"):
        load_checkpoint(teacher_checkpoint, layout=STUDENT)
    with pytest.raises(CheckpointMismatchError, match="teacher.pt is a teacher checkpoint"):
        read_checkpoint(teacher_checkpoint, kind=CheckpointKind.ADAPTED)
    with pytest.raises(CheckpointMismatchError, match="another layout.*obs"):
        load_checkpoint(teacher_checkpoint, layout=dict(TEACHER, obs='{"history": 3}'))
    assert read_checkpoint(teacher_checkpoint, kind=CheckpointKind.TEACHER)["iteration"] == 3


def test_latest_pointer_is_followed(tmp_path):
    from unitracker.fileio import write_latest

    run = tmp_path / "runs" / "20261222-120000"
    save_checkpoint(run / "checkpoint.pt", iteration=5, learner={}, layout=TEACHER)
    write_latest(run)
    assert load_checkpoint(tmp_path / "runs" / "latest" / "checkpoint.pt", layout=TEACHER).iteration == 5


def test_next_save_removes_orphaned_temporaries_and_files_follow_the_umask(tmp_path, teacher_checkpoint):
    host = "".join(c if c.isalnum() or c in "_." else "_" for c in socket.gethostname())
    dead = tmp_path / f".teacher.pt.{host}-{2**22 + 12345}-0badc0de.tmp.pt"  # above Linux's default pid_max
    legacy = tmp_path / ".teacher.pt.k3j2h1g0.tmp"  # a name of tempfile.mkstemp's (earlier versions)
    old = tmp_path / f".teacher.pt.otherhost-{os.getpid()}-0badc0de.tmp.pt"  # another host's, two days old
    other = tmp_path / ".other.pt.x.tmp"  # another target's: left alone
    writing = tmp_path / ".teacher.pt.otherhost-1-0badc0de.tmp.pt"  # another host's, young: it may be writing
    for orphan in (dead, legacy, old, other, writing):
        orphan.write_bytes(b"half a checkpoint")
    os.utime(old, (time.time() - 2 * 86400,) * 2)
    umask = os.umask(0o022)
    try:
        save_checkpoint(teacher_checkpoint, iteration=4, learner={}, layout=TEACHER)
    finally:
        os.umask(umask)
    assert not dead.exists() and not legacy.exists() and not old.exists() and other.exists() and writing.exists()
    assert teacher_checkpoint.stat().st_mode & 0o777 == 0o644
    assert read_checkpoint(teacher_checkpoint)["iteration"] == 4
