"""A Newton model of N G1 worlds built from ``assets/usd/g1.usda``.

The wrists are locked at load (their revolute joints become fixed joints in a session layer, so the welded links
stay bodies and the body axis keeps the 30 links of :data:`unitracker.robot.BODY_NAMES`). The 23 remaining hinges
get PD position actuation from the robot table. Every world is a copy of one template; worlds do not collide with
each other; one ground plane is shared.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.asset import G1_USD_PATH
from unitracker.layout import ROOT_COORD_COUNT

__all__ = ["RobotLayout", "SimConfig", "build_model", "load_g1_template"]

GROUND_FRICTION = 1e-3
"""Friction of the ground plane: below any robot value, above MuJoCo's minimum (1e-5)."""


@dataclass(frozen=True)
class SimConfig:
    """Physics configuration of the G1 worlds."""

    world_count: int = 16
    """Number of G1 worlds (one robot each)."""
    physics_dt: float = 1.0 / 200.0
    """Physics step [s]."""
    decimation: int = 4
    """Physics steps per control step (50 Hz control at 200 Hz physics)."""
    njmax: int = 256
    """Constraint rows per world (MuJoCo-Warp ``njmax``)."""
    nconmax: int = 64
    """Contacts per world (MuJoCo-Warp ``nconmax``); a standing G1 uses 34."""
    iterations: int = 10
    """Newton-solver iterations of MuJoCo."""
    ls_iterations: int = 20
    """Line-search iterations of MuJoCo."""
    gain_scale: float = 1.0
    """Multiplier on the robot table's kp and kd (tests use stiff gains to make the robot stand)."""
    friction: float = 1.0
    """Sliding friction coefficient of the robot's collision shapes (the MJCF's default). The ground's is
    :data:`GROUND_FRICTION`: MuJoCo takes the larger coefficient of two touching geoms, so the robot's shapes alone
    set (and randomise) the contact friction."""
    root_height: float = robot.DEFAULT_ROOT_HEIGHT
    """Initial pelvis height [m] of every world."""
    visuals: bool = False
    """Load the visual meshes (needed for USD rollouts, not for training)."""
    strict: bool = False
    """Raise on capacity overflow after every control step (one host sync per step; tests and evaluation)."""

    def solver_settings(self) -> str:
        """The physics settings in one line (for logs and benchmark reports)."""
        return (f"SolverMuJoCo (MuJoCo-Warp), dt {self.physics_dt * 1e3:g} ms x {self.decimation} substeps, "
                f"njmax {self.njmax}, nconmax {self.nconmax}, iterations {self.iterations}, "
                f"ls_iterations {self.ls_iterations}, gain scale {self.gain_scale:g}")


@dataclass(frozen=True)
class RobotLayout:
    """Per-world index maps of the G1 inside the flat Newton arrays, resolved once from names."""

    body_count: int
    """Bodies per world (30)."""
    joint_coord_count: int
    """Entries of ``joint_q`` per world (7 + 23)."""
    joint_dof_count: int
    """Entries of ``joint_qd`` per world (6 + 23)."""
    actuated_joint_names: tuple[str, ...]
    """Hinge names in coordinate order (equals :data:`unitracker.robot.ACTUATED_JOINT_NAMES`)."""
    body_names: tuple[str, ...]
    """Body names in body order (equals :data:`unitracker.robot.BODY_NAMES`)."""
    keypoint_body_indices: tuple[int, ...]
    """Body indices of :data:`unitracker.robot.KEYPOINT_BODY_NAMES`."""
    feet_body_indices: tuple[int, ...]
    """Body indices of :data:`unitracker.robot.FEET_BODY_NAMES`."""
    shape_count: int
    """Shapes per world (collision shapes, plus visuals when loaded)."""


def _locked_wrist_stage(usd_path: Path):
    """The asset's stage with the wrist joints turned into fixed joints in its session layer."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(usd_path))
    stage.SetEditTarget(stage.GetSessionLayer())
    for name in robot.LOCKED_JOINT_NAMES:
        prim = stage.GetPrimAtPath(f"/g1/joints/{name}")
        if not prim.IsValid():
            raise ValueError(f"{usd_path}: joint {name} not found at /g1/joints/{name}")
        prim.SetTypeName("PhysicsFixedJoint")
    return stage


def _short(label: str) -> str:
    return label.rsplit("/", 1)[-1]


def load_g1_template(config: SimConfig, *, usd_path: Path = G1_USD_PATH):
    """One G1 in a ``newton.ModelBuilder``, wrists locked, PD actuated, in the default pose.

    Raises:
        ValueError: if the asset's joints or bodies differ from the robot table in name or order.
    """
    import newton

    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    builder.default_shape_cfg.mu = config.friction
    builder.add_usd(
        _locked_wrist_stage(usd_path),
        enable_self_collisions=False,
        load_visual_shapes=config.visuals,
        load_sites=False,
    )
    body_names = tuple(_short(label) for label in builder.body_label)
    if body_names != robot.BODY_NAMES:
        raise ValueError(f"{usd_path}: bodies {body_names} differ from robot.BODY_NAMES {robot.BODY_NAMES}")
    hinges = [j for j, t in enumerate(builder.joint_type) if t == newton.JointType.REVOLUTE]
    hinge_names = tuple(_short(builder.joint_label[j]) for j in hinges)
    if hinge_names != robot.ACTUATED_JOINT_NAMES:
        raise ValueError(f"{usd_path}: hinges {hinge_names} differ from robot.ACTUATED_JOINT_NAMES")
    if builder.joint_type[0] != newton.JointType.FREE:
        raise ValueError(f"{usd_path}: the first joint is {builder.joint_type[0]}, not a free joint")

    builder.joint_q[0:ROOT_COORD_COUNT] = [0.0, 0.0, config.root_height, 0.0, 0.0, 0.0, 1.0]
    for j, name in zip(hinges, hinge_names):
        dof, coord = builder.joint_qd_start[j], builder.joint_q_start[j]
        motor = robot.joint_motor(name)
        builder.joint_target_ke[dof] = motor.kp * config.gain_scale
        builder.joint_target_kd[dof] = motor.kd * config.gain_scale
        builder.joint_armature[dof] = motor.armature
        builder.joint_effort_limit[dof] = motor.effort_limit
        builder.joint_target_mode[dof] = int(newton.JointTargetMode.POSITION)
        builder.joint_q[coord] = robot.DEFAULT_JOINT_POS.get(name, 0.0)
        builder.joint_target_q[coord] = builder.joint_q[coord]
    return builder


def build_model(config: SimConfig, *, device=None):
    """The finalized Newton model of ``config.world_count`` G1 worlds plus a ground plane, and its layout."""
    import newton

    template = load_g1_template(config)
    scene = newton.ModelBuilder()
    scene.replicate(template, config.world_count)
    ground = newton.ModelBuilder.ShapeConfig(mu=GROUND_FRICTION)
    scene.add_ground_plane(cfg=ground)
    model = scene.finalize(device=device)
    layout = RobotLayout(
        body_count=template.body_count,
        joint_coord_count=template.joint_coord_count,
        joint_dof_count=template.joint_dof_count,
        actuated_joint_names=robot.ACTUATED_JOINT_NAMES,
        body_names=robot.BODY_NAMES,
        keypoint_body_indices=tuple(robot.index_of(robot.BODY_NAMES, robot.KEYPOINT_BODY_NAMES)),
        feet_body_indices=tuple(robot.index_of(robot.BODY_NAMES, robot.FEET_BODY_NAMES)),
        shape_count=template.shape_count,
    )
    assert model.body_count == layout.body_count * config.world_count
    assert np.all(model.joint_q.numpy().reshape(config.world_count, -1)[:, 2] == config.root_height)
    return model, layout
