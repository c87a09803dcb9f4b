"""The launchers stay narrow: every public function of the kernel modules takes at most 8 parameters.

A launcher reads the structs it needs (tracking model, tracking data, robot state, reference) instead of their
arrays one by one, as mujoco_warp's ``kinematics(m, d)`` does.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest
import warp as wp

import unitracker.kernels

MAX_PARAMETERS = 8
MODULES = [importlib.import_module(f"unitracker.kernels.{info.name}")
           for info in pkgutil.iter_modules(unitracker.kernels.__path__)]


def _public_functions(module) -> list:
    """Functions defined in ``module`` (not imported into it), not private, not Warp kernels or device functions."""
    return [value for name, value in vars(module).items()
            if inspect.isfunction(value) and value.__module__ == module.__name__ and not name.startswith("_")]


def test_every_kernel_module_is_inspected():
    """The modules with kernels are found, and each has launchers to inspect (the test below tests something)."""
    names = {module.__name__.rsplit(".", 1)[-1] for module in MODULES}
    assert {"actions", "observations", "randomization", "reference", "reset", "rewards", "sampling", "state",
            "terminations"} <= names
    for module in MODULES:
        kernels = [v for v in vars(module).values() if isinstance(v, wp.Kernel) and v.module.name == module.__name__]
        if kernels:
            assert _public_functions(module), f"{module.__name__} has kernels but no public launcher"


@pytest.mark.parametrize("function", [f for module in MODULES for f in _public_functions(module)],
                         ids=lambda f: f"{f.__module__.rsplit('.', 1)[-1]}.{f.__name__}")
def test_launcher_takes_at_most_eight_parameters(function):
    parameters = inspect.signature(function).parameters
    assert len(parameters) <= MAX_PARAMETERS, (
        f"{function.__module__}.{function.__name__} takes {len(parameters)} parameters ({', '.join(parameters)}); "
        f"pass a struct (unitracker.kernels.types) instead of its arrays")
