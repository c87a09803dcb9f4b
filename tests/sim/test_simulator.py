"""The Newton simulator of N G1 worlds: standing, masked resets, overflow, graph capture, zero-copy views."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import warp as wp

from unitracker.sim import SimConfig, Simulator
from unitracker.sim.engine import convergence_bits

STIFF = 10.0
"""Gain scale at which the G1 holds its default pose unactuated (nominal gains do not; that is physics)."""


@pytest.fixture(scope="module")
def standing(device) -> Simulator:
    """8 stiff-gain worlds holding the default pose, captured as a graph."""
    sim = Simulator(SimConfig(world_count=8, gain_scale=STIFF, strict=True), device=device)
    sim.capture()
    return sim


def _snapshot(sim: Simulator) -> dict[str, np.ndarray]:
    return {"joint_q": sim.state.joint_q.numpy().copy(), "joint_qd": sim.state.joint_qd.numpy().copy(),
            "body_q": sim.state.body_q.numpy().copy()}


def test_every_world_stands_for_two_seconds(standing):
    """Hold the default pose for 2 s in 8 worlds: every pelvis stays at standing height, the feet carry the
    weight."""
    views = standing.torch_views()
    for _ in range(100):
        standing.step()
    pelvis_z = views.joint_q[:, 2].numpy()
    assert np.all(np.abs(pelvis_z - 0.755) < 0.02), pelvis_z
    weight = float(np.sum(standing.model.body_mass.numpy()[:30])) * 9.81
    feet_z = views.feet_force[..., 2].sum(dim=1).numpy()
    np.testing.assert_allclose(feet_z, weight, rtol=0.05)
    assert np.all(views.overflow.numpy() == 0)


def test_views_alias_warp_memory(standing):
    """Write through a torch view: the Warp array sees it, and the pointers are the Warp arrays' own."""
    views = standing.torch_views()
    assert views.joint_q.data_ptr() == standing.state.joint_q.ptr
    assert views.joint_target_q.data_ptr() == standing.control.joint_target_q.ptr
    before = views.hinge_target[3, 0].item()
    views.hinge_target[3, 0] += 0.25
    assert standing.control.joint_target_q.numpy().reshape(8, 30)[3, 7] == pytest.approx(before + 0.25)
    views.hinge_target[3, 0] -= 0.25


def test_graph_step_equals_eager_step(device):
    """Step one simulator through its captured graph and an identical one eagerly: the states agree."""
    config = SimConfig(world_count=2, gain_scale=STIFF)
    eager, graphed = Simulator(config, device=device), Simulator(config, device=device)
    graphed.capture()
    for sim in (eager, graphed):
        target = sim.torch_views().hinge_target
        target[:, 3] += 0.3  # bend the left knee so the step does real work
        for _ in range(20):
            sim.step()
    a, b = _snapshot(eager), _snapshot(graphed)
    for key in a:
        np.testing.assert_allclose(a[key], b[key], atol=1e-6, err_msg=key)


def test_masked_reset_changes_only_selected_worlds(device):
    """Reset worlds 1 and 3 of 4 mid-run: they take the new state and drop their feet's contact force reading; worlds
    0 and 2 equal an untouched run bitwise."""
    config = SimConfig(world_count=4, gain_scale=STIFF)
    reset_run, clean_run = Simulator(config, device=device), Simulator(config, device=device)
    for sim in (reset_run, clean_run):
        sim.capture()
        sim.torch_views().hinge_target[:, 0] += 0.2
        for _ in range(10):
            sim.step()
    mask = wp.array([False, True, False, True], dtype=wp.bool, device=device)
    new_q = reset_run.model.joint_q.numpy().reshape(4, 30).copy()
    new_q[:, 2] = 0.9
    new_qd = np.zeros((4, 29), dtype=np.float32)
    new_qd[:, 0] = 0.5
    feet_force = reset_run.feet_force.numpy().reshape(4, -1, 3).copy()
    assert np.all(np.abs(feet_force).sum(axis=(1, 2)) > 0.0)  # all four stand on the ground
    reset_run.reset_worlds(mask, wp.array(new_q, device=device), wp.array(new_qd, device=device))

    after = _snapshot(reset_run)
    feet_after = reset_run.feet_force.numpy().reshape(4, -1, 3)
    assert np.all(feet_after[[1, 3]] == 0.0)  # the old contact reading goes with the old state
    np.testing.assert_array_equal(feet_after[[0, 2]], feet_force[[0, 2]])
    joint_q = after["joint_q"].reshape(4, 30)
    np.testing.assert_array_equal(joint_q[[1, 3]], new_q[[1, 3]])
    np.testing.assert_allclose(after["body_q"].reshape(4, 30, 7)[[1, 3], 0, 2], 0.9, atol=1e-6)
    for _ in range(10):
        reset_run.step()
        clean_run.step()
    a, b = _snapshot(reset_run), _snapshot(clean_run)
    for key, width in (("joint_q", 30), ("joint_qd", 29), ("body_q", 30 * 7)):
        np.testing.assert_array_equal(a[key].reshape(4, width)[[0, 2]], b[key].reshape(4, width)[[0, 2]], err_msg=key)
        assert not np.array_equal(a[key].reshape(4, width)[[1, 3]], b[key].reshape(4, width)[[1, 3]])


def test_too_small_nconmax_is_detected(device):
    """Drop robots from 1 m with room for 4 contacts per world: every world flags overflow and strict mode raises."""
    config = SimConfig(world_count=2, nconmax=4, root_height=1.0)
    sim = Simulator(config, device=device)
    sim.capture()
    flagged = np.zeros(2, dtype=bool)
    for _ in range(40):
        sim.step()
        flagged |= sim.overflow.numpy() != 0
    assert flagged.all()
    strict = Simulator(dataclasses.replace(config, strict=True), device=device)
    with pytest.raises(RuntimeError, match="capacity overflow"):
        for _ in range(40):
            strict.step()


def test_exhausted_iteration_budget_is_not_an_overflow(device):
    """One solver iteration and one line-search step: the solver flags its budget in its own bits, the simulator's
    overflow stays clear (the step is valid)."""
    config = SimConfig(world_count=2, root_height=0.9, iterations=1, ls_iterations=1)
    sim = Simulator(config, device=device)
    raw = 0
    for _ in range(20):
        sim.step()
        raw |= int(np.bitwise_or.reduce(sim._observe_last.overflow.numpy()))
        assert np.all(sim.overflow.numpy() == 0)
    assert raw & convergence_bits()
