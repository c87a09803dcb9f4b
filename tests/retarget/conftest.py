"""Fixtures of the retargeting tests: a synthetic SMPL model, the torch FK, a known G1 motion, the demo data."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(scope="session")
def smpl_arrays():
    """The arrays of a synthetic SMPL-topology model (tests/retarget/synthetic_smpl.py)."""
    pytest.importorskip("smplx", reason="the SMPL path needs smplx (pip install 'unitracker[retarget]')")
    from synthetic_smpl import synthetic_smpl_arrays

    return synthetic_smpl_arrays()


@pytest.fixture(scope="session")
def smpl(smpl_arrays):
    """An ``smplx.SMPL`` layer on the synthetic model."""
    from unitracker.retarget.body_model import smpl_layer

    return smpl_layer(smpl_arrays)


@pytest.fixture(scope="session")
def kinematics64():
    """The torch FK in float64 on the CPU."""
    from unitracker.retarget.kinematics import TorchG1Kinematics

    return TorchG1Kinematics(dtype=torch.float64)


@pytest.fixture(scope="session")
def stepping_clip():
    """A smooth procedural G1 motion with planted and swinging feet (proc/steps/000, ~7 s)."""
    from unitracker.motion.generator import generate_clip

    return generate_clip("steps", 0)


@pytest.fixture(scope="session")
def demo():
    """holosoma-retargeting's demo joint data, or a skip with the reason it cannot be fetched."""
    from unitracker.retarget.demo_data import demo_sequences

    data = demo_sequences()
    if data.unavailable_reason:
        pytest.skip(f"demo data unavailable: {data.unavailable_reason}")
    return data


@pytest.fixture(scope="module", autouse=True)
def single_thread():
    """The retargeter's ops are small and many: one torch thread is faster than two on the 2-core CI machine (and
    far faster when another process holds a core)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
