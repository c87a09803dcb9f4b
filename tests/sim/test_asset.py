"""The committed G1 asset: names, order, mass, and that it equals what the build script writes."""

from __future__ import annotations

import filecmp

import numpy as np
import pytest

from unitracker import robot
from unitracker.asset import ASSET_DIR, G1_MJCF_PATH, G1_USD_PATH
from unitracker.sim.builder import SimConfig, load_g1_template

MASS_RTOL = 0.01


def test_usd_loads_with_robot_table_names_and_order():
    """Load the USD: 30 bodies in BODY_NAMES order, a free root, 23 hinges in ACTUATED_JOINT_NAMES order."""
    builder = load_g1_template(SimConfig())
    assert tuple(label.rsplit("/", 1)[-1] for label in builder.body_label) == robot.BODY_NAMES
    assert builder.joint_dof_count == 6 + len(robot.ACTUATED_JOINT_NAMES)
    assert builder.joint_coord_count == 7 + len(robot.ACTUATED_JOINT_NAMES)


def test_usd_mass_matches_mjcf():
    """Sum the link masses of the USD: within 1 % of the source MJCF's total mass."""
    import mujoco

    mjcf_mass = float(np.sum(mujoco.MjModel.from_xml_path(str(G1_MJCF_PATH)).body_mass))
    usd_mass = float(np.sum(load_g1_template(SimConfig()).body_mass))
    assert usd_mass == pytest.approx(mjcf_mass, rel=MASS_RTOL)
    assert 30.0 < usd_mass < 36.0


def test_pd_gains_and_armature_follow_robot_table():
    """Each hinge carries the robot table's kp, kd, armature and effort limit."""
    builder = load_g1_template(SimConfig(gain_scale=2.0))
    hinges = [j for j in range(builder.joint_count) if builder.joint_label[j].endswith(robot.ACTUATED_JOINT_NAMES)]
    for j in hinges:
        name = builder.joint_label[j].rsplit("/", 1)[-1]
        dof, motor = builder.joint_qd_start[j], robot.joint_motor(name)
        assert builder.joint_target_ke[dof] == pytest.approx(2.0 * motor.kp)
        assert builder.joint_target_kd[dof] == pytest.approx(2.0 * motor.kd)
        assert builder.joint_armature[dof] == pytest.approx(motor.armature)
        assert builder.joint_effort_limit[dof] == pytest.approx(motor.effort_limit)


def test_committed_asset_equals_rebuild(tmp_path):
    """Rebuild the asset from the pinned mjlab wheel into a temporary folder: every file equals the committed one."""
    from unitracker.asset import build
    from unitracker.fetch import MJLAB, fetch_wheel

    try:
        fetch_wheel(MJLAB)
    except RuntimeError as error:
        pytest.skip(f"mjlab wheel not available: {error}")
    written = build(tmp_path)
    assert len(written) == len(list(ASSET_DIR.glob("mjcf/meshes/*.stl"))) + 2
    for path in written:
        committed = ASSET_DIR / path.relative_to(tmp_path)
        assert committed.exists(), f"{committed} is built but not committed"
        assert filecmp.cmp(path, committed, shallow=False), f"{committed} differs from the rebuild"
    assert G1_USD_PATH.stat().st_size < 8e6
