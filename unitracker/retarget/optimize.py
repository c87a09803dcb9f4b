"""Stage 2 of the paper's retargeting: per-sequence gradient descent over the G1's root and joints.

For each sequence of 16 target points (:data:`~unitracker.retarget.correspondence.CORRESPONDENCES`, 50 Hz, world
frame, z up, ground at z = 0), Adam minimises over the root translation ``x_t``, the root orientation ``r_t``
(continuous 6-D parameterisation) and the joint positions ``q_t`` of every frame::

    L = w_link · Σ_k w_k ‖p_k(x_t, r_t, q_t) − target_k,t‖²                 link distances (differentiable FK)
      + w_limit · Σ_j relu(q_j − hi_j)² + relu(lo_j − q_j)²                   soft barrier at the MJCF ranges
      + w_vel · ‖q̇‖² + w_acc · (‖q̈‖² + ‖ẍ‖²)                                  temporal smoothness
      + w_ground · Σ_soles relu(r − z)²                                       no sole below the ground
      + w_slip · Σ_planted feet ‖v_xy(sole points)‖²                          planted feet do not slide
      + w_flat · Σ_planted feet var(sole heights)                             planted feet are flat
      + w_posture · ‖q − q_default‖²                                          resolves what the 16 points leave free

summed over the valid frames. One Adam optimiser runs two phases: the first fits with the link, range, flatness,
posture and velocity terms (the weak velocity term keeps neighbouring frames on the same branch where a pose is
ambiguous, e.g. the hip yaw of a nearly straight leg); the second adds acceleration, ground and slip, which would
slow the first phase's convergence if present from the start. Sequences are batched (padded to the longest with
their last frame, masked). Planted feet come from the targets: a foot is planted where its ankle and toe targets
move slower than :attr:`RetargetConfig.contact_speed` and are within :attr:`RetargetConfig.contact_height` of the
ground. The wrist joints are held at zero (the simulator welds them). The result is clamped to the joint ranges.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from unitracker import robot
from unitracker.retarget.correspondence import CORRESPONDENCES, correspondence_index, sole_geometry
from unitracker.retarget.kinematics import (
    TorchG1Kinematics,
    matrix_from_rot6d,
    quat_xyzw_from_matrix,
    rot6d_from_matrix,
)

__all__ = ["RetargetConfig", "RetargetResult", "align_ground", "contact_labels", "g1_targets", "resample_positions",
           "retarget"]

FPS = 50.0
"""Rate [Hz] of targets and results (unitracker's clip rate)."""


@dataclass(frozen=True)
class RetargetConfig:
    """Settings of :func:`retarget`.

    Loss weights are per frame and per unit of the term's physical unit: the loss sums its terms over the frames
    of a sequence (and averages over the sequences of a batch)."""

    iterations: int = 200
    """Adam steps of the first phase: link distances, joint ranges, planted-foot flatness, posture, velocity."""
    smooth_iterations: int = 100
    """Adam steps of the second phase, continuing the first: every term (acceleration, ground, slip added)."""
    learning_rate: float = 0.06
    """Initial Adam step (rad for joints, per unit of the 6-D root parameters); one optimiser runs both phases
    and its step decays exponentially to :attr:`final_learning_rate_fraction` of this by the end."""
    root_learning_rate: float = 0.02
    """Initial Adam step of the root translation [m], decaying likewise."""
    final_learning_rate_fraction: float = 0.01
    """Step at the last iteration, as a fraction of the initial one."""
    adam_betas: tuple[float, float] = (0.9, 0.95)
    """Adam's moment decay rates; a short second-moment memory (0.95 rather than torch's 0.999) converges ~2x
    closer in the same steps here, because the gradient scale shrinks by orders of magnitude as the fit
    tightens and when the smoothness terms switch on."""
    adam_eps: float = 1e-8
    """Adam's denominator floor, in loss units per parameter unit and frame (the loss sums over frames)."""
    link_weight: float = 1.0
    """Per m² of the weighted mean squared target distance."""
    limit_weight: float = 100.0
    """Per rad² beyond a joint range."""
    velocity_weight: float = 1e-6
    """Per (rad/s)² of joint speed."""
    acceleration_weight: float = 2e-8
    """Per (rad/s²)² of joint and (m/s²)² of root acceleration."""
    ground_weight: float = 100.0
    """Per m² of sole penetration."""
    slip_weight: float = 1e-3
    """Per (m/s)² of horizontal sole speed on planted feet."""
    flat_weight: float = 1.0
    """Per m² of the variance of the sole heights of a planted foot (planted feet are flat)."""
    posture_weight: float = 1e-5
    """Per rad² from :data:`unitracker.robot.DEFAULT_JOINT_POS`."""
    contact_speed: float = 0.15
    """[m/s]: targets of a planted foot move slower than this."""
    contact_height: float = 0.05
    """[m]: targets of a planted foot are at most this far above their height on a flat foot at z = 0."""
    locked_joints: tuple[str, ...] = robot.LOCKED_JOINT_NAMES
    """Joints held at zero."""
    limit_tolerance: float = 1e-3
    """[rad]: a joint within this of its range's end (or past it) before clamping counts as a limit hit."""


@dataclass(frozen=True)
class RetargetResult:
    """One retargeted sequence at 50 Hz."""

    root_pos: np.ndarray
    """Pelvis positions [m], shape [T, 3], world frame."""
    root_quat_xyzw: np.ndarray
    """Pelvis orientations (x, y, z, w), shape [T, 4], world frame, sign-continuous."""
    joint_pos: np.ndarray
    """Joint positions [rad], shape [T, 29], :data:`unitracker.robot.JOINT_NAMES` order, within the ranges."""
    targets: np.ndarray
    """The targets fitted [m], shape [T, 16, 3]."""
    contact: np.ndarray
    """Planted feet, shape [T, 2] bool (left, right)."""
    link_error_mm: float
    """Mean distance [mm] of the 16 G1 points from their targets."""
    foot_skating_mm: float
    """Mean horizontal travel [mm per frame] of the ankle-roll links over planted frames (0 if none)."""
    joint_limit_hits: int
    """(frame, joint) entries at or past a range end before clamping."""
    penetration_mm: float
    """Deepest sole penetration [mm] below z = 0."""


def resample_positions(positions: np.ndarray, fps_in: float, fps_out: float = FPS) -> np.ndarray:
    """Positions [T, ...] lerped to frames ``k / fps_out`` within the input's duration."""
    positions = np.asarray(positions, dtype=np.float64)
    if abs(fps_in - fps_out) < 1e-9:
        return positions
    count = positions.shape[0]
    out_count = int(np.floor((count - 1) / fps_in * fps_out + 1e-6)) + 1
    where = np.arange(out_count) / fps_out * fps_in
    i0 = np.clip(np.floor(where + 1e-9).astype(int), 0, count - 1)
    i1 = np.minimum(i0 + 1, count - 1)
    alpha = np.clip(where - i0, 0.0, 1.0).reshape(-1, *([1] * (positions.ndim - 1)))
    return positions[i0] + alpha * (positions[i1] - positions[i0])


@lru_cache(maxsize=1)
def _flat_foot_heights() -> tuple[float, float]:
    """Heights [m] above the ground of the ankle and toe points when a foot stands flat (the legs of the G1's
    rest pose are those of its zero pose)."""
    from unitracker.retarget.shape_fit import g1_rest_points

    points = g1_rest_points()
    sole = sole_geometry()
    sole_bottom = points[correspondence_index("left_ankle"), 2] + np.min(sole.offset[:, 2] - sole.radius)
    return (float(points[correspondence_index("left_ankle"), 2] - sole_bottom),
            float(points[correspondence_index("left_foot"), 2] - sole_bottom))


_FOOT_TARGETS = (("left_ankle", "left_foot"), ("right_ankle", "right_foot"))


def _foot_heights(targets: np.ndarray) -> np.ndarray:
    """Height [m] of each foot's targets above a flat foot on the ground, shape [T, 2]."""
    ankle_flat, toe_flat = _flat_foot_heights()
    heights = []
    for ankle, toe in _FOOT_TARGETS:
        heights.append(np.minimum(targets[:, correspondence_index(ankle), 2] - ankle_flat,
                                  targets[:, correspondence_index(toe), 2] - toe_flat))
    return np.stack(heights, axis=1)


def align_ground(targets: np.ndarray) -> np.ndarray:
    """Targets shifted vertically so that the lowest foot of the whole sequence stands on z = 0."""
    targets = np.array(targets, dtype=np.float64)
    targets[..., 2] -= np.min(_foot_heights(targets))
    return targets


def contact_labels(targets: np.ndarray, *, config: RetargetConfig = RetargetConfig(), fps: float = FPS
                   ) -> np.ndarray:
    """Planted feet [T, 2] (left, right) from the targets (see :class:`RetargetConfig`)."""
    targets = np.asarray(targets, dtype=np.float64)
    if targets.shape[0] < 2:
        return np.zeros((targets.shape[0], 2), dtype=bool)
    speed = np.linalg.norm(np.gradient(targets, 1.0 / fps, axis=0), axis=-1)  # [T, 16]
    low = _foot_heights(targets) < config.contact_height
    slow = np.stack([np.maximum(speed[:, correspondence_index(a)], speed[:, correspondence_index(t)])
                     for a, t in _FOOT_TARGETS], axis=1) < config.contact_speed
    return low & slow


def g1_targets(clip, kinematics: TorchG1Kinematics | None = None) -> np.ndarray:
    """The 16 correspondence points [T, 16, 3] of a G1 clip: "human" targets the G1 can match exactly.

    Retargeting them must give the clip back, which makes them the ground truth of tests and benchmarks.
    """
    from scipy.spatial.transform import Rotation

    kin = kinematics or TorchG1Kinematics(dtype=torch.float64)
    as_tensor = lambda a: torch.as_tensor(np.asarray(a), dtype=kin.dtype, device=kin.device)  # noqa: E731
    points, _ = kin.points(
        as_tensor(clip.root_pos_w), as_tensor(Rotation.from_quat(clip.root_quat_w).as_matrix()),
        as_tensor(clip.joint_pos), [robot.BODY_NAMES.index(c.body) for c in CORRESPONDENCES],
        as_tensor([c.offset for c in CORRESPONDENCES]))
    return points.cpu().numpy()


def _initial_root(targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Root position [B, T, 3] and rotation [B, T, 3, 3] from the pelvis, hip and shoulder targets."""
    t = {c.name: targets[..., i, :] for i, c in enumerate(CORRESPONDENCES)}
    left = t["left_hip"] - t["right_hip"] + t["left_shoulder"] - t["right_shoulder"]
    up = 0.5 * (t["left_shoulder"] + t["right_shoulder"]) - t["pelvis"]
    y = torch.nn.functional.normalize(left, dim=-1)
    z = torch.nn.functional.normalize(up - (up * y).sum(-1, keepdim=True) * y, dim=-1)
    x = torch.cross(y, z, dim=-1)
    return t["pelvis"].clone(), torch.stack([x, y, z], dim=-1)


def _frame_sum(value: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum of ``value`` [B, T', ...] over the frames where ``mask`` [B, T'] holds, divided by B.

    A sum over frames (not a mean) keeps each frame's gradient independent of the sequence's length, so
    :attr:`RetargetConfig.adam_eps` means the same for every sequence."""
    value = value.reshape(*mask.shape, -1).sum(-1)
    return (value * mask).sum() / mask.shape[0]


class _Problem:
    """The padded batch, its variables and the loss of :func:`retarget`."""

    def __init__(self, targets: list[np.ndarray], contact: list[np.ndarray], config: RetargetConfig,
                 kin: TorchG1Kinematics):
        device, dtype = kin.device, kin.dtype
        self.config, self.kin = config, kin
        self.lengths = [int(np.shape(t)[0]) for t in targets]
        self.batch, self.frames = len(targets), max(self.lengths)

        def padded(arrays, edge: bool):
            """[B, T, ...]: each array padded to T frames with its last frame (``edge``) or zeros."""
            rows = [np.concatenate([a, np.repeat(a[-1:], self.frames - len(a), axis=0) if edge else
                                    np.zeros((self.frames - len(a), *a.shape[1:]))]) for a in arrays]
            return torch.as_tensor(np.stack(rows), device=device, dtype=dtype)

        self.target = padded([np.asarray(t, dtype=np.float64) for t in targets], True)  # [B, T, 16, 3]
        self.planted = padded([np.asarray(c, dtype=np.float64) for c in contact], False)  # [B, T, 2]
        self.valid = padded([np.ones(n) for n in self.lengths], False)  # [B, T]
        self.step_valid = self.valid[:, 1:] * self.valid[:, :-1]
        self.acc_valid = self.step_valid[:, 1:] * self.step_valid[:, :-1]
        self.planted_step = self.planted[:, 1:] * self.planted[:, :-1] * self.step_valid[..., None]
        weight = torch.as_tensor([c.weight for c in CORRESPONDENCES], device=device, dtype=dtype)
        self.pair_weight = weight / weight.sum()
        sole = sole_geometry()
        self.point_body = [robot.BODY_NAMES.index(c.body) for c in CORRESPONDENCES] + list(sole.body_index)
        self.point_offset = torch.as_tensor(np.concatenate([[c.offset for c in CORRESPONDENCES], sole.offset]),
                                            device=device, dtype=dtype)
        self.sole_radius = torch.as_tensor(sole.radius, device=device, dtype=dtype)
        self.sole_of_foot = [torch.as_tensor(np.flatnonzero(sole.foot == f), device=device) for f in range(2)]
        self.sole_foot = torch.as_tensor(sole.foot, device=device)
        self.default = torch.as_tensor([robot.DEFAULT_JOINT_POS.get(n, 0.0) for n in robot.JOINT_NAMES],
                                       device=device, dtype=dtype)
        free = [j for j, n in enumerate(robot.JOINT_NAMES) if n not in config.locked_joints]
        # Locked joints stay 0: q = q_free · S with S [F, 29] selecting the free ones (cheaper than a scatter).
        self.select = torch.zeros(len(free), len(robot.JOINT_NAMES), device=device, dtype=dtype)
        self.select[torch.arange(len(free), device=device), torch.as_tensor(free, device=device)] = 1.0
        root_pos, root_rot = _initial_root(self.target)
        self.root_pos = root_pos.clone().requires_grad_(True)
        self.root_6d = rot6d_from_matrix(root_rot).clone().requires_grad_(True)
        self.joint_free = self.default[free].expand(self.batch, self.frames, -1).clone().requires_grad_(True)

    def joint_pos(self) -> torch.Tensor:
        """All 29 joints [B, T, 29] (locked ones zero)."""
        return self.joint_free @ self.select

    def loss(self, smooth: bool) -> torch.Tensor:
        """The first phase's terms, plus acceleration, ground and slip when ``smooth`` (see the module docstring)."""
        c, b, t = self.config, self.batch, self.frames
        joint_pos = self.joint_pos()
        points, _ = self.kin.points(self.root_pos.reshape(-1, 3), matrix_from_rot6d(self.root_6d).reshape(-1, 3, 3),
                                    joint_pos.reshape(b * t, -1), self.point_body, self.point_offset)
        points = points.reshape(b, t, -1, 3)
        pairs, soles = points[:, :, :len(CORRESPONDENCES)], points[:, :, len(CORRESPONDENCES):]
        lower, upper = self.kin.joint_limits[:, 0], self.kin.joint_limits[:, 1]
        link = _frame_sum((pairs - self.target).square().sum(-1) * self.pair_weight, self.valid)
        limit = _frame_sum(torch.relu(joint_pos - upper).square() + torch.relu(lower - joint_pos).square(),
                           self.valid)
        posture = _frame_sum((joint_pos - self.default).square(), self.valid)
        flat = sum(_frame_sum(soles[..., index, 2].var(-1, unbiased=False) * self.planted[..., f], self.valid)
                   for f, index in enumerate(self.sole_of_foot))
        velocity = _frame_sum((joint_pos[:, 1:] - joint_pos[:, :-1]).square() * FPS**2, self.step_valid)
        loss = (c.link_weight * link + c.limit_weight * limit + c.posture_weight * posture + c.flat_weight * flat
                + c.velocity_weight * velocity)
        if not smooth:
            return loss
        joint_acc = joint_pos[:, 2:] - 2.0 * joint_pos[:, 1:-1] + joint_pos[:, :-2]
        root_acc = self.root_pos[:, 2:] - 2.0 * self.root_pos[:, 1:-1] + self.root_pos[:, :-2]
        acceleration = _frame_sum(torch.cat([joint_acc, root_acc], -1).square() * FPS**4, self.acc_valid)
        ground = _frame_sum(torch.relu(self.sole_radius - soles[..., 2]).square(), self.valid)
        sole_step = (soles[:, 1:, :, :2] - soles[:, :-1, :, :2]).square().sum(-1) * FPS**2  # [B, T-1, P]
        slip = _frame_sum(sole_step * self.planted_step[..., self.sole_foot], self.step_valid)
        return loss + c.acceleration_weight * acceleration + c.ground_weight * ground + c.slip_weight * slip


def retarget(targets: list[np.ndarray], *, config: RetargetConfig = RetargetConfig(),
             kinematics: TorchG1Kinematics | None = None, contact: list[np.ndarray] | None = None
             ) -> list[RetargetResult]:
    """Retarget a batch of target sequences to the G1 (see the module docstring).

    Args:
        targets: Per sequence, the 16 targets [T_i, 16, 3] at 50 Hz [m], world frame, ground at z = 0
            (see :func:`align_ground`); at least 3 frames each.
        config: Weights and optimiser settings.
        kinematics: The torch FK; its device and dtype are the optimisation's (default: CPU, float32).
        contact: Planted feet per sequence [T_i, 2] (default :func:`contact_labels`).

    Returns:
        One result per sequence, in order.
    """
    kin = kinematics or TorchG1Kinematics()
    if not targets or min(int(np.shape(t)[0]) for t in targets) < 3:
        raise ValueError("retarget needs at least one sequence, each of at least 3 frames")
    contact = contact if contact is not None else [contact_labels(t, config=config) for t in targets]
    problem = _Problem(targets, contact, config, kin)
    optimizer = torch.optim.Adam([{"params": [problem.root_pos], "lr": config.root_learning_rate},
                                  {"params": [problem.root_6d, problem.joint_free], "lr": config.learning_rate}],
                                 betas=config.adam_betas, eps=config.adam_eps)
    total = config.iterations + config.smooth_iterations
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda i: config.final_learning_rate_fraction ** (i / max(total - 1, 1)))
    for step in range(total):
        optimizer.zero_grad(set_to_none=True)
        problem.loss(smooth=step >= config.iterations).backward()
        optimizer.step()
        schedule.step()
    return _results(problem, targets, contact)


def _results(problem: _Problem, targets: list[np.ndarray], contact: list[np.ndarray]) -> list[RetargetResult]:
    """Clamp the joints, then measure each sequence on float64 FK of what will be written."""
    from unitracker.motion.clip import quat_continuous

    config, kin = problem.config, problem.kin
    with torch.no_grad():
        raw = problem.joint_pos()
        lower, upper = kin.joint_limits[:, 0], kin.joint_limits[:, 1]
        hits = ((raw > upper - config.limit_tolerance) | (raw < lower + config.limit_tolerance)).cpu().numpy()
        joint_pos = torch.maximum(torch.minimum(raw, upper), lower).cpu().numpy().astype(np.float64)
        root_rot = matrix_from_rot6d(problem.root_6d).cpu().numpy().astype(np.float64)
        root = problem.root_pos.cpu().numpy().astype(np.float64)
    locked = [j for j, n in enumerate(robot.JOINT_NAMES) if n in config.locked_joints]
    hits[..., locked] = False  # held at zero, which may be a range end; not a hit
    body_pos, points, soles = _clamped_fk(root, root_rot, joint_pos)
    feet = [robot.BODY_NAMES.index(b) for b in robot.FEET_BODY_NAMES]
    radius = sole_geometry().radius
    results = []
    for b, n in enumerate(problem.lengths):
        target = np.asarray(targets[b], dtype=np.float64)
        error = np.linalg.norm(points[b, :n] - target, axis=-1)
        planted = np.asarray(contact[b], dtype=bool)[:n]
        both = planted[1:] & planted[:-1]
        travel = np.linalg.norm(np.diff(body_pos[b, :n][:, feet, :2], axis=0), axis=-1)  # [n-1, 2]
        results.append(RetargetResult(
            root_pos=root[b, :n], root_quat_xyzw=quat_continuous(quat_xyzw_from_matrix(root_rot[b, :n])),
            joint_pos=joint_pos[b, :n], targets=target, contact=planted, link_error_mm=float(error.mean() * 1e3),
            foot_skating_mm=float(travel[both].mean() * 1e3) if both.any() else 0.0,
            joint_limit_hits=int(hits[b, :n].sum()),
            penetration_mm=float(max(0.0, np.max(radius - soles[b, :n, :, 2])) * 1e3)))
    return results


def _clamped_fk(root: np.ndarray, root_rot: np.ndarray, joint_pos: np.ndarray):
    """Link positions [B, T, 30, 3], target points [B, T, 16, 3] and sole points [B, T, P, 3] by float64 FK."""
    kin64 = TorchG1Kinematics(dtype=torch.float64)
    batch, frames = joint_pos.shape[:2]
    sole = sole_geometry()
    body = [robot.BODY_NAMES.index(c.body) for c in CORRESPONDENCES] + list(sole.body_index)
    offset = torch.as_tensor(np.concatenate([[c.offset for c in CORRESPONDENCES], sole.offset]))
    points, pos = kin64.points(torch.as_tensor(root.reshape(-1, 3)), torch.as_tensor(root_rot.reshape(-1, 3, 3)),
                               torch.as_tensor(joint_pos.reshape(-1, joint_pos.shape[-1])), body, offset)
    points = points.reshape(batch, frames, -1, 3).numpy()
    pair_count = len(CORRESPONDENCES)
    return pos.reshape(batch, frames, -1, 3).numpy(), points[:, :, :pair_count], points[:, :, pair_count:]
