"""Sim-to-sim evaluation: an exported policy drives one G1 in plain MuJoCo (CPU), with deployable observations only.

The model is ``assets/mjcf/g1.xml`` with the six wrist joint elements removed from the XML text before compiling
(the wrist links stay bodies, welded to their parents, as the Newton simulator locks them), the policy file's
armature on every hinge, and one position actuator per hinge with the file's gains,
``τ = clip(kp · (q* − q) − kd · q̇, ±effort_limit)`` (the form Newton's MuJoCo solver builds), a ground plane, and
physics at the file's physics rate (``timestep`` 0.005 s at 200 Hz) with the training solver's settings (implicitfast,
pyramidal cone, 10 iterations, 20 line-search iterations). Contacts: robot–ground only (no self-collision, as in
training); the ground's friction is below the robot's and MuJoCo takes the larger, so ``friction`` decides.

Each clip is played as :func:`unitracker.eval.sweep.sweep` plays it in Newton: reference state initialisation from
its first frame (root pose, root and joint velocities, joint positions); then per control step the observation of
:mod:`unitracker.eval.mujoco_obs`, the ONNX policy, the PD targets held for ``decimation`` physics steps, the motion
time advanced one control step; failure when ``|g_x|`` or ``|g_y|`` of the projected gravity exceeds 0.8, when the
mean keypoint distance to the reference exceeds 0.5 m (:mod:`unitracker.kernels.terminations`) or when the state
stops being finite; the rollout ends at the clip's last frame. Metrics are
:func:`unitracker.eval.metrics.evaluate_clip`.
"""

from __future__ import annotations

import csv
import math
import time
import xml.etree.ElementTree as ElementTree
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from unitracker.asset import G1_MJCF_PATH
from unitracker.eval.metrics import ClipMetrics, evaluate_clip, heading_yaw
from unitracker.eval.mujoco_obs import (
    ReferenceFrames,
    ReferenceMotion,
    StudentObservationBuilder,
    projected_gravity,
    quat_to_matrix,
    robot_proprio_state,
)
from unitracker.motion.clip import MotionClip

GROUND_FRICTION = 1e-3
"""Sliding friction of the ground plane, as ``unitracker.sim.builder.GROUND_FRICTION`` (repeated so that the host side
imports no Warp): below the robot's, so MuJoCo's larger-of-two rule lets the robot's geoms decide."""

__all__ = [
    "ClipRollout",
    "GROUND_FRICTION",
    "MujocoSimConfig",
    "MujocoTracker",
    "RenderUnavailableError",
    "add_reference_ghost",
    "build_mujoco_model",
    "check_clip",
    "evaluate_clips",
    "format_clip_table",
    "format_gap_table",
    "frame_both",
    "g1_mjcf_text",
    "gap_table",
    "ghost_offset_w",
    "render_clip_video",
]


@dataclass(frozen=True)
class MujocoSimConfig:
    """Physics and termination settings of the MuJoCo sim-to-sim loop (rates and gains come from the policy file)."""

    friction: float = 1.0
    """Sliding friction of the robot's collision geoms (the training default; the ground's is lower)."""
    integrator: str = "implicitfast"
    """MuJoCo integrator (Newton's SolverMuJoCo default)."""
    cone: str = "pyramidal"
    """Friction cone (Newton's SolverMuJoCo default)."""
    iterations: int = 10
    """Constraint solver iterations (SimConfig.iterations)."""
    ls_iterations: int = 20
    """Line-search iterations (SimConfig.ls_iterations)."""
    early_termination: bool = True
    """Stop a clip at the first failure (off: play every clip to its end, failures still count)."""
    gravity_xy_limit: float = 0.8
    """Fall when ``|g_x|`` or ``|g_y|`` of the root-frame projected gravity exceeds this."""
    keypoint_distance_limit: float = 0.5
    """[m]: fail when the mean keypoint distance to the reference exceeds this."""
    reset_height_offset: float = 0.0
    """[m] added to the reference root height at reference state initialisation."""


def g1_mjcf_text(contract, config: MujocoSimConfig = MujocoSimConfig(), *, mjcf_path: Path = G1_MJCF_PATH) -> str:
    """The MJCF of the sim-to-sim G1: locked joints removed, armature, actuators, ground, solver options.

    Args:
        contract: The policy's :class:`unitracker.export.contract.PolicyContract` (joints, gains, rates).

    Raises:
        ValueError: if the MJCF lacks a joint to lock, or its remaining hinges differ from the contract's joints.
    """
    root = ElementTree.fromstring(Path(mjcf_path).read_text())
    root.find("compiler").set("meshdir", str((Path(mjcf_path).parent / "meshes").resolve()))
    parents = {child: parent for parent in root.iter() for child in parent}
    joints = {j.get("name"): j for j in root.iter("joint")}
    for name in contract.locked_joint_names:
        if name not in joints:
            raise ValueError(f"{mjcf_path}: no joint {name!r} to lock")
        parents[joints[name]].remove(joints[name])
    hinges = tuple(j.get("name") for j in root.iter("joint"))
    if hinges != tuple(contract.joint_names):
        raise ValueError(f"{mjcf_path}: hinges {hinges} after locking differ from the policy's joints "
                         f"{tuple(contract.joint_names)}")
    for joint in root.iter("joint"):
        joint.set("armature", repr(contract.armature[contract.joint_names.index(joint.get("name"))]))

    dt = 1.0 / contract.physics_rate_hz
    ElementTree.SubElement(root, "option", timestep=repr(dt), integrator=config.integrator, cone=config.cone,
                           iterations=str(config.iterations), ls_iterations=str(config.ls_iterations))
    visual = ElementTree.SubElement(root, "visual")
    ElementTree.SubElement(visual, "global", offwidth="1280", offheight="720")
    asset = root.find("asset")
    ElementTree.SubElement(asset, "texture", name="ground", type="2d", builtin="checker", rgb1="0.25 0.3 0.35",
                           rgb2="0.15 0.2 0.25", width="256", height="256")
    ElementTree.SubElement(asset, "material", name="ground", texture="ground", texrepeat="8 8", reflectance="0.1")
    world = root.find("worldbody")
    world.insert(0, ElementTree.Element("geom", name="ground", type="plane", size="0 0 0.05", material="ground",
                                        friction=f"{GROUND_FRICTION!r} 0.005 0.0001", contype="1", conaffinity="1"))
    world.insert(0, ElementTree.Element("light", pos="0 0 4", dir="0 0 -1", directional="true"))
    actuators = ElementTree.SubElement(root, "actuator")
    for j, name in enumerate(contract.joint_names):
        kp, kd, effort = contract.kp[j], contract.kd[j], contract.effort_limit[j]
        ElementTree.SubElement(actuators, "general", name=name, joint=name, gaintype="fixed", biastype="affine",
                               gainprm=repr(kp), biasprm=f"0 {-kp!r} {-kd!r}", forcelimited="true",
                               forcerange=f"{-effort!r} {effort!r}")
    return ElementTree.tostring(root, encoding="unicode")


def build_mujoco_model(contract, config: MujocoSimConfig = MujocoSimConfig(), *, mjcf_path: Path = G1_MJCF_PATH):
    """The compiled ``mujoco.MjModel`` of :func:`g1_mjcf_text`, robot geoms colliding with the ground only.

    Raises:
        ValueError: if the compiled body order differs from the contract's.
    """
    import mujoco

    model = mujoco.MjModel.from_xml_string(g1_mjcf_text(contract, config, mjcf_path=mjcf_path))
    bodies = tuple(model.body(b).name for b in range(1, model.nbody))
    if bodies != tuple(contract.body_names):
        raise ValueError(f"{mjcf_path}: bodies {bodies} differ from the policy's {tuple(contract.body_names)}")
    robot_geoms = (model.geom_bodyid > 0) & (model.geom_contype > 0)
    # A robot geom meets the ground (conaffinity 1) but no other robot geom (conaffinity 0).
    model.geom_conaffinity[robot_geoms] = 0
    model.geom_friction[robot_geoms, 0] = config.friction
    return model


def check_clip(clip: MotionClip, contract) -> None:
    """Refuse a clip the policy cannot track as trained.

    Raises:
        ValueError: naming the clip, if its joints or bodies differ from the policy's in name or order, or its frame
            rate differs from the policy's control rate (one reference frame per control step).
    """
    for what, found, expected in (("joints", tuple(clip.joint_names), tuple(contract.all_joint_names)),
                                  ("bodies", tuple(clip.body_names), tuple(contract.body_names))):
        if found != expected:
            diff = next((f"position {i}: {a!r} vs {b!r}" for i, (a, b) in enumerate(zip(found, expected)) if a != b),
                        f"{len(found)} vs {len(expected)} entries")
            raise ValueError(f"clip {clip.name!r}: {what} differ from the policy's ({diff})")
    if abs(clip.fps - contract.control_rate_hz) > 1e-6:
        raise ValueError(f"clip {clip.name!r} is at {clip.fps:g} Hz, the policy runs at {contract.control_rate_hz:g} "
                         f"Hz: resample it (unitracker.motion.io.resample_clip)")


@dataclass(frozen=True)
class ClipRollout:
    """One clip played in MuJoCo."""

    metrics: ClipMetrics
    """The clip's metrics; ``metrics.failure``: ``""`` (none), ``"fall"``, ``"tracking"`` or ``"nonfinite"``, the
    first failure seen."""
    step_ms: np.ndarray
    """Host time [ms] of each control step's observation build plus policy call, shape [control steps]."""
    failure_step: int | None = None
    """The control step (1 = the first after the reset) at which ``metrics.failure`` was first seen; None
    without a failure."""


class MujocoTracker:
    """One G1 in MuJoCo following a clip under an exported policy.

    Attributes:
        contract: The policy's contract (gains, rates, layout).
        reference: The clip being played; reference_now: it at the motion time :attr:`time` [s] (one frame).
        model, data: The MuJoCo model and data.
        builder: The observation builder (holds the proprio history).
        decimation: Physics steps per control step.
    """

    def __init__(self, policy, *, contract=None, config: MujocoSimConfig = MujocoSimConfig()):
        """
        Args:
            policy: ``obs [N, D] -> (action [N, 23], joint_target [N, 23])``, e.g. an
                :class:`unitracker.export.onnx.OnnxPolicy`.
            contract: The policy's contract (default: ``policy.contract``).
        """
        import mujoco

        self.policy = policy
        self.contract = contract if contract is not None else policy.contract
        self.config = config
        self.decimation = self.contract.decimation
        self.model = build_mujoco_model(self.contract, config)
        self.data = mujoco.MjData(self.model)
        self.builder = StudentObservationBuilder.for_contract(self.contract)
        self._keypoints = np.array([self.contract.body_names.index(b) for b in self.contract.keypoint_body_names]) + 1
        self._actuated = np.array([self.contract.all_joint_names.index(j) for j in self.contract.joint_names])
        self._control_dt = 1.0 / self.contract.control_rate_hz
        self._future_offsets = self._control_dt * np.arange(self.contract.future_count + 1)
        self._clip = np.float32(self.contract.action_clip)
        self.reference: ReferenceMotion | None = None
        self.reference_now: ReferenceFrames | None = None
        self.time = 0.0
        self.last_action = np.zeros(len(self.contract.joint_names), np.float32)

    def reset(self, clip: MotionClip) -> None:
        """Reference state initialisation from the clip's first frame, and a fresh proprio history."""
        import mujoco

        check_clip(clip, self.contract)
        self.reference = ReferenceMotion(clip)
        self.time = 0.0
        frame = self.reference_now = self.reference.frames(np.zeros(1))
        d = self.data
        mujoco.mj_resetData(self.model, d)
        quat = frame.body_quat_w[0, 0]
        d.qpos[0:3] = frame.body_pos_w[0, 0]
        d.qpos[2] += self.config.reset_height_offset
        d.qpos[3:7] = quat[[3, 0, 1, 2]]
        d.qpos[7:] = frame.joint_pos[0, self._actuated]
        d.qvel[0:3] = frame.body_lin_vel_w[0, 0]  # MuJoCo's free joint takes the origin velocity, as clips store it
        d.qvel[3:6] = quat_to_matrix(quat).T @ frame.body_ang_vel_w[0, 0]
        d.qvel[6:] = frame.joint_vel[0, self._actuated]
        d.ctrl[:] = d.qpos[7:]
        mujoco.mj_forward(self.model, d)
        self.last_action[:] = 0.0
        self.builder.reset(self._proprio())

    def _proprio(self) -> np.ndarray:
        quat, joint_pos, joint_vel, ang_vel = robot_proprio_state(self.data.qpos, self.data.qvel)
        return self.builder.proprio(quat, joint_pos, joint_vel, ang_vel, self.last_action)

    def observation(self) -> np.ndarray:
        """The deployable observation now [D], float32."""
        frames = self.reference.future(self.time + self._future_offsets[1:])
        return self.builder.observation(self.data.qpos[[4, 5, 6, 3]], frames)

    def step(self) -> float:
        """One control step: observe, act, ``decimation`` physics steps, advance the motion time, push the history.

        Returns:
            Host time [ms] of the observation build plus the policy call.
        """
        import mujoco

        begin = time.perf_counter()
        action, target = self.policy(self.observation()[None])
        elapsed_ms = 1e3 * (time.perf_counter() - begin)
        self.last_action[:] = np.clip(action[0], -self._clip, self._clip)
        self.data.ctrl[:] = target[0]
        for _ in range(self.decimation):
            mujoco.mj_step(self.model, self.data)
        # mj_step leaves the body poses (xpos, xquat) at the state before its integration, 5 ms behind qpos; the
        # metrics, the termination and Newton's body state are of the state now.
        mujoco.mj_kinematics(self.model, self.data)
        self.time += self._control_dt
        self.reference_now = self.reference.frames(np.array([self.time]))
        self.builder.push(self._proprio())
        return elapsed_ms

    def failure(self) -> str:
        """The failure of the current state against the reference now: ``""``, ``"nonfinite"``, ``"fall"`` or
        ``"tracking"``."""
        import mujoco

        d = self.data
        # On a non-finite state MuJoCo resets the data to its default pose and raises one of these warnings.
        warning = mujoco.mjtWarning
        diverged = (warning.mjWARN_BADQACC, warning.mjWARN_BADQPOS, warning.mjWARN_BADQVEL)
        if (not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
                or any(d.warning[kind].number > 0 for kind in diverged)):
            return "nonfinite"
        c = self.config
        gravity = projected_gravity(d.qpos[[4, 5, 6, 3]])
        if np.abs(gravity[:2]).max() > c.gravity_xy_limit:
            return "fall"
        if self.keypoint_distance() > c.keypoint_distance_limit:
            return "tracking"
        return ""

    def keypoint_distance(self) -> float:
        """Mean keypoint distance [m] to the reference now (world frame)."""
        ref = self.reference_now.body_pos_w[0, self._keypoints - 1]
        return float(np.linalg.norm(self.data.xpos[self._keypoints] - ref, axis=-1).mean())

    def run_clip(self, clip: MotionClip, *, on_frame: Callable[[MujocoTracker], None] | None = None) -> ClipRollout:
        """Play ``clip`` from its first frame to its last (or the first failure) and measure it.

        Args:
            on_frame: Called after the reset and after every control step (e.g. a video recorder).
        """
        self.reset(clip)
        records = {k: [] for k in ("body", "ref_body", "ref_yaw", "joint_vel", "ref_joint_vel")}

        def record() -> None:
            ref = self.reference_now
            records["body"].append(self.data.xpos[self._keypoints].copy())
            records["ref_body"].append(ref.body_pos_w[0, self._keypoints - 1])
            records["ref_yaw"].append(heading_yaw(ref.body_quat_w[0, self._keypoints[0] - 1]))
            records["joint_vel"].append(self.data.qvel[6:].copy())
            records["ref_joint_vel"].append(ref.joint_vel[0, self._actuated])

        record()
        if on_frame is not None:
            on_frame(self)
        failure, failure_step, step_ms = "", None, []
        for step in range(1, clip.frame_count):
            step_ms.append(self.step())
            record()
            if on_frame is not None:
                on_frame(self)
            if not failure:
                failure = self.failure()
                failure_step = step if failure else None
            if failure == "nonfinite" or (failure and self.config.early_termination) or self.reference.done(self.time):
                break
        stacked = {k: np.stack(v) for k, v in records.items()}
        metrics = evaluate_clip(clip.name, body_pos_w=stacked["body"], ref_body_pos_w=stacked["ref_body"],
                                joint_vel=stacked["joint_vel"], ref_joint_vel=stacked["ref_joint_vel"],
                                fps=self.contract.control_rate_hz, frame_count=clip.frame_count, failure=failure,
                                ref_yaw=stacked["ref_yaw"])
        return ClipRollout(metrics=metrics, step_ms=np.asarray(step_ms), failure_step=failure_step)


def evaluate_clips(policy, clips: Sequence[MotionClip], *, contract=None, config: MujocoSimConfig = MujocoSimConfig(),
                   on_clip: Callable[[ClipRollout], None] | None = None,
                   progress: str | None = None) -> list[ClipRollout]:
    """Play every clip once from its start (one MuJoCo robot, reused) and return the rollouts in order; with
    ``progress``, under a tqdm bar of that label over the clips (on stderr)."""
    tracker = MujocoTracker(policy, contract=contract, config=config)
    if progress is not None:
        from tqdm import tqdm

        clips = tqdm(clips, desc=progress, unit="clip", leave=False)
    rollouts = []
    for clip in clips:
        rollouts.append(tracker.run_clip(clip))
        if on_clip is not None:
            on_clip(rollouts[-1])
    return rollouts


def format_clip_table(rollouts: Sequence[ClipRollout]) -> str:
    """A fixed-width per-clip table: frames tracked, success, failure, MPKPE, Vel-Dist, Acc-Dist."""
    width = max([len("clip")] + [len(r.metrics.name) for r in rollouts])
    lines = [f"{'clip':<{width}}  {'frames':>9}  ok  {'failure':<9}  {'mpkpe_mm':>9}  {'vel_dist':>8}  {'acc_dist':>8}"]
    for r in rollouts:
        m = r.metrics
        lines.append(f"{m.name:<{width}}  {m.frames_tracked:>4}/{m.frame_count:<4}  {'y' if m.success else 'n':>2}  "
                     f"{m.failure or '-':<9}  {m.mpkpe_mm:>9.1f}  {m.vel_dist:>8.3f}  {m.acc_dist:>8.2f}")
    return "\n".join(lines)


def _read_newton_csv(path: Path) -> dict[str, dict[str, str]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    needed = {"clip", "success", "mpkpe_mm", "vel_dist", "acc_dist", "frames_tracked"}
    if not rows or not needed <= set(rows[0]):
        raise ValueError(f"{path}: not a per-clip CSV of unitracker.eval.report (needs columns {sorted(needed)})")
    return {row["clip"]: row for row in rows}


def gap_table(metrics: Sequence[ClipMetrics], newton_csv: str | Path) -> list[dict]:
    """Per-clip Newton-vs-MuJoCo comparison for the clips present in both.

    Args:
        metrics: MuJoCo metrics per clip.
        newton_csv: ``clips.csv`` written by :func:`unitracker.eval.report.write_report` for the Newton evaluation.

    Returns:
        One row per shared clip: ``clip``, ``success_newton``, ``success_mujoco`` (bool), and for ``mpkpe_mm``,
        ``vel_dist``, ``acc_dist`` the Newton value, the MuJoCo value and ``*_gap`` (MuJoCo minus Newton).
    """
    newton = _read_newton_csv(Path(newton_csv))
    rows = []
    for m in metrics:
        if m.name not in newton:
            continue
        n = newton[m.name]
        row = {"clip": m.name, "success_newton": bool(int(n["success"])), "success_mujoco": m.success}
        for key in ("mpkpe_mm", "vel_dist", "acc_dist"):
            ours, theirs = float(getattr(m, key)), float(n[key])
            row |= {f"{key}_newton": theirs, f"{key}_mujoco": ours, f"{key}_gap": ours - theirs}
        rows.append(row)
    return rows


def format_gap_table(rows: Sequence[dict]) -> str:
    """:func:`gap_table` rows as fixed-width text, with the mean gaps and success agreement last."""
    width = max([len("clip")] + [len(r["clip"]) for r in rows])
    lines = [f"{'clip':<{width}}  SR n/m  {'mpkpe n':>8} {'mpkpe m':>8} {'gap':>8}  {'vel gap':>8}  {'acc gap':>8}"]
    for r in rows:
        lines.append(f"{r['clip']:<{width}}  {int(r['success_newton'])}/{int(r['success_mujoco'])}     "
                     f"{r['mpkpe_mm_newton']:>8.1f} {r['mpkpe_mm_mujoco']:>8.1f} {r['mpkpe_mm_gap']:>+8.1f}  "
                     f"{r['vel_dist_gap']:>+8.3f}  {r['acc_dist_gap']:>+8.2f}")
    if rows:
        agree = np.mean([r["success_newton"] == r["success_mujoco"] for r in rows])
        lines.append(f"{'mean':<{width}}  agree {100 * agree:.0f}%  {'':>8} {'':>8} "
                     f"{np.nanmean([r['mpkpe_mm_gap'] for r in rows]):>+8.1f}  "
                     f"{np.nanmean([r['vel_dist_gap'] for r in rows]):>+8.3f}  "
                     f"{np.nanmean([r['acc_dist_gap'] for r in rows]):>+8.2f}")
    return "\n".join(lines)


GHOST_RGBA = (0.3, 0.65, 1.0, 0.45)
"""Colour and opacity of the reference ghost in videos."""


def add_reference_ghost(scene, model, body_pos_w: np.ndarray, *, radius: float = 0.03,
                        rgba: tuple[float, float, float, float] = GHOST_RGBA) -> int:
    """Append the reference pose to a MuJoCo scene as a ghost: a sphere per body and a capsule to each parent.

    Args:
        scene: A ``mujoco.MjvScene`` after ``mjv_updateScene`` (``Renderer.scene`` after ``update_scene``).
        model: The ``MjModel`` whose bodies ``1..`` are the reference's (the tracker's: world is body 0).
        body_pos_w: Reference link-origin positions [m], shape [body_count, 3], world frame.
        radius: Sphere radius [m] (the bones are half as thick).
        rgba: Colour and opacity.

    Returns:
        The geoms added (fewer when the scene is full).
    """
    import mujoco

    rgba = np.asarray(rgba, np.float32)
    eye = np.eye(3).reshape(-1)
    points = np.asarray(body_pos_w, np.float64)
    parents = model.body_parentid[1:len(points) + 1] - 1
    bones = [(parent, child) for child, parent in enumerate(parents)
             if parent >= 0 and np.linalg.norm(points[child] - points[parent]) > 1e-3]
    added = 0
    for kind, item in [("body", p) for p in points] + [("bone", b) for b in bones]:
        if scene.ngeom >= scene.maxgeom:
            break
        geom = scene.geoms[scene.ngeom]
        if kind == "body":
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, radius), item, eye, rgba)
        else:
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), eye, rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, radius / 2, points[item[0]], points[item[1]])
        geom.category = mujoco.mjtCatBit.mjCAT_DECOR
        scene.ngeom += 1
        added += 1
    return added


class RenderUnavailableError(RuntimeError):
    """No offscreen OpenGL context (set ``MUJOCO_GL=egl`` or ``osmesa`` before starting Python) or no video writer."""


VIDEO_AZIMUTH_DEG = 147.0
"""Direction the video camera looks [deg about z, MuJoCo's free-camera azimuth]: at the robot from its front right
(a clip starts facing +x), as the MJCF's ``tracking`` camera."""
VIDEO_ELEVATION_DEG = -10.0
"""Video camera elevation [deg] (negative: looking down)."""
VIDEO_LOOKAT_HEIGHT = 0.65
"""Height [m] the video camera looks at (about the standing G1's hips), fixed so the view does not bob."""


def ghost_offset_w(offset: float, *, azimuth_deg: float = VIDEO_AZIMUTH_DEG) -> np.ndarray:
    """The world-frame shift [m], shape [3], that draws the ghost ``offset`` metres to the right of the robot in a
    video looking along ``azimuth_deg``: the camera's horizontal right axis, so robot and ghost stand side by side."""
    azimuth = np.radians(azimuth_deg)
    return offset * np.array([np.sin(azimuth), -np.cos(azimuth), 0.0])


def frame_both(camera, robot_pos_w: np.ndarray, ghost_pos_w: np.ndarray, *, min_distance: float = 2.6) -> None:
    """Point a free ``mujoco.MjvCamera`` at the middle of the robot's and the ghost's roots [m, world frame], from far
    enough that both stay in view as they part (a robot left behind by its walking reference)."""
    import mujoco

    middle = 0.5 * (np.asarray(robot_pos_w, np.float64) + np.asarray(ghost_pos_w, np.float64))
    apart = float(np.linalg.norm(np.asarray(robot_pos_w)[:2] - np.asarray(ghost_pos_w)[:2]))
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (middle[0], middle[1], VIDEO_LOOKAT_HEIGHT)
    camera.distance = max(min_distance, 0.9 * apart + 1.6)  # 45 deg fovy at 4:3: 0.55 m of width per metre away
    camera.azimuth = VIDEO_AZIMUTH_DEG
    camera.elevation = VIDEO_ELEVATION_DEG


def render_clip_video(tracker: MujocoTracker, clip: MotionClip, path: str | Path, *, width: int = 640,
                      height: int = 480, fps: float = 25.0, ghost: bool = True, ghost_offset: float = 0.9,
                      after_failure_s: float | None = None, shadows: bool = False) -> ClipRollout:
    """Play ``clip`` and write an mp4 of it from MuJoCo's offscreen renderer, at ``fps`` (every control step whose
    time falls on a video frame; at most the control rate); with ``ghost`` the reference pose is drawn as a ghost
    (:func:`add_reference_ghost`) ``ghost_offset`` metres to the robot's right in the picture
    (:func:`ghost_offset_w`; 0: over the robot), the camera following the two (:func:`frame_both`). The rollout plays
    as ``tracker.config`` says (with ``early_termination`` it ends at the first failure); ``after_failure_s`` ends
    the video that long after the first failure. No reflections, and no shadows unless ``shadows``: on a CPU renderer
    (llvmpipe) a frame of the G1's meshes took 150 ms with both and 40 ms without.

    Raises:
        RenderUnavailableError: when imageio (with imageio-ffmpeg) is missing or no GL context can be created.
    """
    import mujoco

    try:
        import imageio
    except ImportError as e:
        raise RenderUnavailableError("mp4 output needs imageio and imageio-ffmpeg (pip install 'unitracker[video]')"
                                     ) from e
    try:
        renderer = mujoco.Renderer(tracker.model, height, width)
    except Exception as e:  # EGL, OSMesa and GLFW each fail with their own exception types
        raise RenderUnavailableError(f"no offscreen OpenGL context ({type(e).__name__}); set MUJOCO_GL=egl or "
                                     f"MUJOCO_GL=osmesa before starting Python") from e
    frames, camera = [], mujoco.MjvCamera()
    shift = ghost_offset_w(ghost_offset if ghost else 0.0)
    stride = max(1, round(tracker.contract.control_rate_hz / fps))
    steps = iter(range(clip.frame_count))
    end_s = math.inf

    def capture(t: MujocoTracker) -> None:
        nonlocal end_s
        if after_failure_s is not None and end_s == math.inf and t.failure():
            end_s = t.time + after_failure_s
        if next(steps) % stride or t.time > end_s:
            return
        reference = t.reference_now.body_pos_w[0] + shift
        frame_both(camera, t.data.qpos[:3], reference[0])
        renderer.update_scene(t.data, camera=camera)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        if ghost:
            add_reference_ghost(renderer.scene, t.model, reference)
        frames.append(renderer.render().copy())

    try:
        rollout = tracker.run_clip(clip, on_frame=capture)
    finally:
        renderer.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimwrite(path, frames, fps=tracker.contract.control_rate_hz / stride)
    return rollout
