"""Imports point one way: a module of ``unitracker`` imports only from layers below its own, or from its own package.

Every module is parsed (not imported), so function-local imports and imports under ``TYPE_CHECKING`` count too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "unitracker"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("fileio", "fetch", "robot"),  # helpers and the G1 tables, importing nothing of unitracker
    ("asset", "layout"),  # the G1's USD and MJCF files; the vector layouts, both built from the robot table
    ("motion",),
    ("kernels", "sim"),  # independent of each other
    ("env",),
    ("learn",),
    ("eval", "export"),
    ("retarget",),  # human motion to G1 clips; its feasibility check plays them through env and eval
    ("checks", "cli"),  # what the train/ scripts and the command line stand on
    ("__main__",),  # python -m unitracker
)
"""The layers from the bottom. Packages of one layer do not import each other."""

KNOWN_EXCEPTIONS: set[tuple[str, str]] = set()
"""``(module, package it imports)`` edges against the layers that are allowed for now."""

_LAYER_OF = {package: index for index, layer in enumerate(LAYERS) for package in layer}


def _modules() -> list[tuple[str, Path]]:
    modules = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules.append((".".join(parts), path))
    return modules


def _package(module: str) -> str:
    """``unitracker.learn.ppo`` -> ``learn``; ``unitracker.fileio`` -> ``fileio``; the root -> ``unitracker``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imported(module: str, path: Path) -> list[tuple[str, int]]:
    """The ``unitracker`` modules a module imports, with their line numbers (relative imports resolved)."""
    is_package = path.name == "__init__.py"
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            # ``from unitracker import robot`` imports the module unitracker.robot.
            found += [(f"{name}.{alias.name}" if name == "unitracker" else name, node.lineno) for alias in node.names]
    unique = dict.fromkeys(found)  # one entry per module and line, in order
    return [(name, line) for name, line in unique if name == "unitracker" or name.startswith("unitracker.")]


def test_every_package_has_a_layer():
    packages = {_package(module) for module, _ in _modules()} - {"unitracker"}
    assert packages <= _LAYER_OF.keys(), f"give these a layer in LAYERS: {sorted(packages - _LAYER_OF.keys())}"


def test_imports_point_down_the_layers():
    wrong = []
    for module, path in _modules():
        source = _package(module)
        for name, line in _imported(module, path):
            target = _package(name)
            if target in (source, "unitracker") or (module, target) in KNOWN_EXCEPTIONS:
                continue
            if source == "unitracker" or _LAYER_OF.get(target, len(LAYERS)) >= _LAYER_OF[source]:
                where = f"{path.relative_to(PACKAGE.parent)}:{line}"
                wrong.append(f"{where}: {module} ({source}) imports {name} ({target})")
    assert not wrong, "imports against the layers (see LAYERS):\n" + "\n".join(wrong)


def test_known_exceptions_are_still_needed():
    edges = {(module, _package(name)) for module, path in _modules() for name, _ in _imported(module, path)}
    stale = KNOWN_EXCEPTIONS - edges
    assert not stale, f"these exceptions no longer occur, delete them: {sorted(stale)}"


@pytest.mark.parametrize("source, expected", [
    ("from unitracker.eval.sweep import sweep\n", ["unitracker.eval.sweep"]),
    ("def f():\n    from unitracker import robot\n", ["unitracker.robot"]),
    ("import unitracker.kernels.math as m\n", ["unitracker.kernels.math"]),
    ("from . import ppo\nfrom ..env import TrackingEnv\n", ["unitracker.learn", "unitracker.env"]),
])
def test_the_parser_finds_module_level_function_local_and_relative_imports(tmp_path, source, expected):
    path = tmp_path / "module.py"
    path.write_text(source)
    assert [name for name, _ in _imported("unitracker.learn.module", path)] == expected
