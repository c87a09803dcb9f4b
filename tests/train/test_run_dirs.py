"""Run directories: a new run never overwrites another's checkpoint; default directories are new per run, with a
``latest`` pointer that checkpoint paths read through."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from unitracker.fileio import LATEST_NAME, resolve_latest
from unitracker.learn.checkpoint import save_checkpoint
from unitracker.learn.runs import RunDirError, announce_run_dir, prepare_run_dir


class _Log:
    def __init__(self):
        self.lines = []

    def print(self, message: str) -> None:
        self.lines.append(message)


def _held(run_dir: Path) -> Path:
    return save_checkpoint(run_dir / "checkpoint.pt", iteration=30, learner={}, layout="x")


def test_a_run_dir_with_a_checkpoint_is_refused_unless_resumed_or_overwritten(tmp_path):
    run_dir = tmp_path / "R"
    assert prepare_run_dir(run_dir, root=tmp_path, resume=None, overwrite=False) == run_dir  # empty: fine
    checkpoint = _held(run_dir)
    with pytest.raises(RunDirError, match=r"R holds the checkpoint.*--resume .*checkpoint.pt.*--overwrite"):
        prepare_run_dir(run_dir, root=tmp_path, resume=None, overwrite=False)
    other = _held(tmp_path / "other")
    with pytest.raises(RunDirError):  # resuming another run into this one would replace this one's checkpoint
        prepare_run_dir(run_dir, root=tmp_path, resume=other, overwrite=False)
    assert prepare_run_dir(run_dir, root=tmp_path, resume=checkpoint, overwrite=False) == run_dir
    assert prepare_run_dir(None, root=tmp_path, resume=checkpoint, overwrite=False) == run_dir  # continues there
    assert prepare_run_dir(run_dir, root=tmp_path, resume=None, overwrite=True) == run_dir
    log = _Log()
    announce_run_dir(run_dir, overwrite=True, defaulted=False, log=log)
    assert any("--overwrite" in line and "checkpoint.pt" in line for line in log.lines)  # it says so
    with pytest.raises(RunDirError, match="is a file"):
        prepare_run_dir(checkpoint, root=tmp_path, resume=None, overwrite=False)


def test_default_run_dirs_are_new_per_run_and_latest_points_at_the_newest(tmp_path):
    root = tmp_path / "runs" / "teacher"
    made = []
    for _ in range(3):  # within one second: suffixes keep them apart
        run_dir = prepare_run_dir(None, root=root, resume=None, overwrite=False)
        announce_run_dir(run_dir, overwrite=False, defaulted=True, log=_Log())
        _held(run_dir)
        made.append(run_dir)
    assert len(set(made)) == 3 and all(d.parent == root for d in made)
    assert (root / LATEST_NAME).is_file() and not (root / LATEST_NAME).is_symlink()  # a text file: every OS
    assert resolve_latest(root / LATEST_NAME / "checkpoint.pt") == made[-1] / "checkpoint.pt"
    assert prepare_run_dir(None, root=root, resume=root / LATEST_NAME / "checkpoint.pt", overwrite=False) == made[-1]


def test_the_teacher_script_refuses_before_any_work(tmp_path, train_script, monkeypatch):
    """The issue's probe: a second run into a run dir with a checkpoint used to replace it silently."""
    module = train_script("teacher")
    checkpoint = _held(tmp_path / "R")
    before = checkpoint.read_bytes()

    def no_work(*args, **kwargs):
        raise AssertionError("the dataset was built before the run dir was checked")

    monkeypatch.setattr(module, "default_dataset", no_work)
    with pytest.raises(RunDirError):
        module.main(module.Args(run=module.RunConfig(device="cpu", env_count=8, iterations=2, save_every=1,
                                                     run_dir=tmp_path / "R")))
    assert checkpoint.read_bytes() == before
    monkeypatch.chdir(tmp_path)
    assert module.Args().run.run_dir is None and module.RUNS_ROOT == Path("runs/teacher")
    assert not os.path.exists("runs")  # nothing was made by building Args
