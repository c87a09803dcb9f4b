"""Every script checks its arguments and output locations before any work and ends an error with one line."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest
import torch

from scripts import REPO
from unitracker import checks


def _no_work(*args, **kwargs):
    raise AssertionError("work started before the arguments were checked")


_FLAT = ("run", "dataset")
"""The nested configs whose fields are flags without a prefix (``--env-count``, ``--seed-count``)."""


def _replace(args, **changes):
    """``args`` with each change made where its flag lives: a field of ``args`` or of a nested :data:`_FLAT`
    config."""
    nested = {name: {} for name in _FLAT if hasattr(args, name)}
    own = {}
    for key, value in changes.items():
        holder = next((name for name in nested if hasattr(getattr(args, name), key)), None)
        (own if holder is None or hasattr(args, key) else nested[holder])[key] = value
    own |= {name: dataclasses.replace(getattr(args, name), **fields) for name, fields in nested.items() if fields}
    return dataclasses.replace(args, **own)


def _device(args_type) -> str:
    """The default ``--device`` of a script's ``Args``."""
    fields = args_type.__dataclass_fields__
    return fields["device"].default if "device" in fields else fields["run"].default.device


@pytest.mark.parametrize("script, changes, message", [
    ("teacher", {"env_count": -4}, "--env-count must be greater than 0, got -4"),
    ("teacher", {"env_count": 0}, "--env-count must be greater than 0"),
    ("teacher", {"save_every": 0}, "--save-every must be greater than 0"),
    ("teacher", {"iterations": -3}, "--iterations must be greater than 0"),
    ("teacher", {"eval_every": -1}, "--eval-every must be 0 or more"),
    ("student", {"noise_level": 7}, r"--noise-level must lie in \[0, 2\], got 7"),
    ("student", {"keep_every": 3, "save_every": 2}, "not a multiple of --save-every"),
    ("adapt", {"clips": ("a",), "noise_level": -1}, "--noise-level"),
    ("adapt", {"clips": ("a",), "worst": 0}, "--worst must be greater than 0"),
    ("evaluate", {"replay": True, "env_count": 0}, "--env-count"),
    ("evaluate", {"replay": True, "noise_level": 3}, "--noise-level"),
])
def test_bad_arguments_stop_before_the_work(script, changes, message, train_script, monkeypatch, tmp_path):
    module = train_script(script)
    monkeypatch.setattr("unitracker.motion.dataset.default_dataset", _no_work)
    if hasattr(module, "default_dataset"):
        monkeypatch.setattr(module, "default_dataset", _no_work)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(checks.UsageError, match=message):
        module.main(_replace(module.Args(), device="cpu", **changes))


@pytest.mark.parametrize("where", ["file", "under_file"])
def test_evaluate_refuses_an_unwritable_out_dir_before_the_sweep(where, train_script, monkeypatch, tmp_path):
    module = train_script("evaluate")
    monkeypatch.setattr("unitracker.motion.dataset.default_dataset", _no_work)
    blocker = tmp_path / "results.txt"
    blocker.write_text("not a directory")
    out_dir = blocker if where == "file" else blocker / "eval"
    with pytest.raises(checks.UsageError, match="--out-dir"):
        module.main(_replace(module.Args(), replay=True, device="cpu", out_dir=out_dir))


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_auto_is_the_cpu_here_and_cuda_is_refused_with_the_way_out():
    assert checks.resolve_device("auto") == "cpu"
    with pytest.raises(checks.UsageError, match="pass --device cpu"):
        checks.resolve_device("cuda")


def test_every_training_script_defaults_to_auto(train_script):
    for name in ("teacher", "student", "adapt", "evaluate", "demo", "replay", "export_usd", "retarget", "bench"):
        assert _device(train_script(name).Args) == checks.AUTO_DEVICE, name


def test_an_error_is_one_line_and_debug_shows_the_traceback(capsys):
    result = subprocess.run([sys.executable, str(REPO / "train" / "teacher.py"), "--device", "cpu", "--env-count", "0"],
                            capture_output=True, text=True, cwd=REPO, timeout=120,
                            env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == "error: --env-count must be greater than 0, got 0"
    assert "Traceback" not in result.stderr

    @dataclasses.dataclass(frozen=True)
    class Args:
        debug: bool = False

    def main(args):
        raise KeyError("boom")

    with pytest.raises(SystemExit) as exited:
        checks.run_script(main, Args())
    assert exited.value.code == 1
    assert capsys.readouterr().err == "error: KeyError: 'boom' (pass --debug for the traceback)\n"
    with pytest.raises(KeyError):
        checks.run_script(main, Args(debug=True))


def test_an_empty_split_says_which_clips_went_where(train_script, env_clips, tmp_path):
    """The issue's probe: ``--split test --motions my_files`` whose every clip hashes into train evaluated nothing."""
    from unitracker.motion.io import save_clip

    module = train_script("evaluate")
    clip = dataclasses.replace(env_clips[0], name="walk")  # this name's hash puts it in train
    save_clip(clip, tmp_path / "walk.npz")
    args = _replace(module.Args(), replay=True, device="cpu", split="test", families=(),
                    motions=(tmp_path / "walk.npz",), out_dir=tmp_path / "eval")
    expected = r"the test split is empty: of 1 clips, 1 train, 0 test.*walk .*-> train"
    with pytest.raises(checks.UsageError, match=expected):
        module.main(args)
