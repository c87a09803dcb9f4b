"""The ``unitracker`` command: one subcommand per ``train/`` script, and flag names that agree across every job."""

from __future__ import annotations

import dataclasses
import re
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

from unitracker import cli

KEBAB = re.compile(r"--[a-z0-9]+(?:-[a-z0-9]+)*(?:\.[a-z0-9]+(?:-[a-z0-9]+)*)*")
RETIRED = {
    "--num-envs": "--env-count", "--eval-env-count": "--env-count", "--policy": "--checkpoint or --onnx",
    "--policies": "--onnx", "--motion": "--motions", "--usd": "--out", "--latent-dim": "--cvae.latent-dim",
    "--kl-weight": "--cvae.kl-weight",
}
"""Flags no job has any more (their names meant different things in different jobs), and what replaced them."""
SUBCOMMANDS = {"dataset": ("list", "show")}


def _help(job: str, *sub: str, capsys, monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", "240")  # one flag per line, never wrapped
    with pytest.raises(SystemExit) as exit_info:
        cli.main([job, *sub, "--help"])
    assert exit_info.value.code in (0, None)
    return capsys.readouterr().out


def test_every_train_script_is_a_job(capsys):
    scripts = sorted(p.stem for p in cli.SCRIPTS_DIR.glob("*.py"))
    assert [j.replace("-", "_") for j in cli.job_names()] == scripts and "export-usd" in cli.job_names()
    cli.main(["--help"])
    listed = capsys.readouterr().out
    for job in cli.job_names():
        assert re.search(rf"^  {re.escape(job)} +\S", listed, flags=re.M), job
    with pytest.raises(SystemExit, match="no job 'export_usd'; jobs: ablate, adapt"):
        cli.main(["export_usd"])


def test_python_m_unitracker_lists_the_jobs_without_heavy_imports():
    code = "import sys, runpy; runpy.run_module('unitracker', run_name='__main__'); print(sorted(m for m in " \
           "('torch', 'warp', 'newton') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code, "--help"], capture_output=True, text=True, check=True,
                         timeout=60).stdout
    assert "teacher" in out and out.strip().endswith("[]")


def test_every_job_flag_follows_the_names(capsys, monkeypatch):
    flags_of: dict[str, set[str]] = {}
    for job in cli.job_names():
        for sub in SUBCOMMANDS.get(job, ("",)):
            text = _help(job, *([sub] if sub else []), capsys=capsys, monkeypatch=monkeypatch)
            assert "usage:" in text, job
            flags = set(re.findall(r"(?<![\w`-])--[A-Za-z0-9_.\-]*[A-Za-z0-9]", text))
            flags_of[f"{job} {sub}".strip()] = flags
            bad = sorted(f for f in flags if not KEBAB.fullmatch(f))
            assert not bad, f"{job}: flags not in kebab-case: {bad}"
            retired = sorted(f for f in flags if f in RETIRED)
            assert not retired, f"{job}: retired flags {[(f, RETIRED[f]) for f in retired]}"
    # The shared names are where the issue put them.
    for job in ("teacher", "student", "adapt", "evaluate", "demo", "replay", "ablate", "bench"):
        assert "--env-count" in flags_of[job], job
    for job in ("sim2sim", "paths"):
        assert "--onnx" in flags_of[job] and "--motions" in flags_of[job] and "--clips" in flags_of[job], job
    assert {"--teacher", "--cvae.latent-dim", "--mlp.hidden-dims", "--dagger.ema-decay"} <= flags_of["student"]
    assert {"--student", "--clips"} <= flags_of["adapt"] and "--checkpoint" in flags_of["bench"]
    assert "--output-joints" in flags_of["export"] and "--replay" in flags_of["evaluate"]


def _script_dataclasses(job: str) -> list[type]:
    script = cli.job_script(job)
    sys.path.insert(0, str(script.parent))
    try:
        namespace = runpy.run_path(str(script), run_name=f"_flags_{job}")
    finally:
        sys.path.remove(str(script.parent))
    return [v for v in namespace.values() if dataclasses.is_dataclass(v) and isinstance(v, type)
            and v.__module__ == f"_flags_{job}"]


def test_output_folders_are_out_dir_and_files_out():
    seen = 0
    for job in cli.job_names():
        for args in _script_dataclasses(job):
            for field in dataclasses.fields(args):
                name, default = field.name, field.default
                if name.endswith("env_count") or name.startswith(("num_", "n_")):
                    assert name == "env_count", f"{job}: {name}"
                if name == "out" or name.startswith(("out_", "output")):
                    seen += 1
                    assert name in ("out", "out_dir", "output_joints"), f"{job}: {name}"
                    if name == "out" and isinstance(default, Path):
                        assert default.suffix, f"{job}: --out {default} is a folder: call it --out-dir"
                    if name == "out_dir" and isinstance(default, Path):
                        assert not default.suffix, f"{job}: --out-dir {default} is a file: call it --out"
    assert seen >= 10


def test_defaults_reproduce_the_shipped_student():
    (student,) = [a for a in _script_dataclasses("student") if a.__name__ == "Args"]
    args = student()
    assert args.dagger.ema_decay == 0.95 and args.teacher == Path("checkpoints/teacher.pt")
    (ship,) = _script_dataclasses("ship")
    assert ship(source=Path("a"), target=Path("b")).ema
