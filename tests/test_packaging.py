"""The install the README gives sets up training too, and installs the ``unitracker`` command.

A real fresh-venv install of the README command (what ``.ci/run`` does once per CI run) takes minutes, too slow for
a unit test; this reads what it would install from ``pyproject.toml`` instead.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def _requirement_names(extra: str | None, project: dict) -> set[str]:
    """Distribution names a ``pip install -e ".[extra]"`` pulls in directly (self-references resolved)."""
    names: set[str] = set()
    pending = [None] if extra is None else [None, extra]
    seen: set[str | None] = set()
    while pending:
        current = pending.pop()
        if current in seen:
            continue
        seen.add(current)
        entries = project["dependencies"] if current is None else project["optional-dependencies"][current]
        for entry in entries:
            name, extras = re.match(r"\s*([A-Za-z0-9_.\-]+)\s*(?:\[([^\]]*)\])?", entry).groups()
            if name.lower() == project["name"]:
                pending += [e.strip() for e in (extras or "").split(",") if e.strip()]
            else:
                names.add(name.lower())
    return names


def test_the_readme_installs_include_what_training_imports():
    project = _pyproject()["project"]
    for extra in ("demo", "test"):
        names = _requirement_names(extra, project)
        assert {"tensorboard", "tqdm", "torch", "warp-lang", "newton", "tyro"} <= names, extra
    assert {"onnx", "onnxruntime", "imageio", "pytest"} <= _requirement_names("test", project)
    assert _requirement_names(None, project) >= {"tensorboard", "tqdm"}, "the logger's imports are base dependencies"


def test_readme_has_two_set_up_commands_and_the_python_version():
    project = _pyproject()["project"]
    assert project["requires-python"] == ">=3.11"
    readme = (REPO / "README.md").read_text()
    setup = readme.split("## Set up and run", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```bash\n(.*?)\n```", setup, flags=re.S)
    assert len(commands) == 2
    assert 'pip install -e ".[demo]"' in commands[0] and 'pip install -e ".[test]"' in commands[1]
    assert all(c.startswith("python3 -m venv .venv") for c in commands)
    assert "Python ≥ 3.11" in setup and "download.pytorch.org/whl/cu" in setup
    ci = (REPO / ".ci" / "run").read_text()
    assert commands[1] in ci, ".ci/run runs the README's test command"


def test_the_unitracker_command_is_declared_and_resolves():
    import importlib

    target = _pyproject()["project"]["scripts"]["unitracker"]
    module, function = target.split(":")
    assert callable(getattr(importlib.import_module(module), function))


def test_this_install_imports_what_training_logs_with():
    """Under ``.ci/run`` this suite runs in a fresh venv made by the README's test command: that install imports the
    logger's packages (``train/teacher.py`` opens a tensorboard writer and a progress bar)."""
    import importlib

    for name in ("tensorboard", "torch.utils.tensorboard", "tqdm"):
        importlib.import_module(name)
