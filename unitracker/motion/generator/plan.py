"""Motion plans: what the IK is asked to do in each frame, and the builder the families write them with.

A plan is a per-frame target for the whole robot: a joint posture, a pelvis orientation, a pose for each foot
(planted feet are held exactly, lifted feet follow a spline), and a ground point for the centre of mass. The
families never set the pelvis position: the IK finds it from the feet and the centre of mass, which is what keeps
stance feet planted and the robot balanced.

Feet are indexed as :data:`unitracker.robot.FEET_BODY_NAMES` (0 = left, 1 = right). The *heading frame* of a
frame is the world frame turned by the mean yaw of the two feet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unitracker import robot
from unitracker.motion.generator.geometry import RobotGeometry
from unitracker.motion.generator.profiles import bump, minimum_jerk, plateau, rotz

__all__ = ["SINGLE_SUPPORT_INSET", "MotionBuilder", "Plan", "default_posture"]

SINGLE_SUPPORT_INSET = 0.01
"""How far [m] inside a stance sole's centre, towards the other foot, the CoM target sits in single support."""


@dataclass(frozen=True, eq=False)
class Plan:
    """Per-frame targets for :func:`unitracker.motion.generator.ik.solve_plan`; T frames at ``fps``."""

    fps: float
    """Frame rate [Hz]."""
    joint_target: np.ndarray
    """Posture [rad], shape [T, 29], :data:`unitracker.robot.JOINT_NAMES` order. Arms, waist and wrists are
    applied exactly; the legs are a soft target (the feet and the centre of mass come first)."""
    root_rpy: np.ndarray
    """Pelvis roll, pitch, yaw target [rad], shape [T, 3], as ``Rz(yaw) · Ry(pitch) · Rx(roll)`` in world frame."""
    foot_pos: np.ndarray
    """Foot link origin targets [m], shape [T, 2, 3], world frame."""
    foot_rpy: np.ndarray
    """Foot link orientation targets [rad], shape [T, 2, 3] (roll, pitch, yaw as for ``root_rpy``)."""
    planted: np.ndarray
    """Whether each foot is on the ground and held still, shape [T, 2], bool."""
    orientation_release: np.ndarray
    """How free each foot's orientation is, shape [T, 2], in [0, 1]: 0 holds it to ``foot_rpy`` as firmly as a
    planted foot (steps keep the sole flat), 1 makes it a soft target (a kick may point the foot)."""
    com_xy: np.ndarray
    """Target ground projection of the centre of mass [m], shape [T, 2], world frame."""
    com_z: np.ndarray | None = None
    """Target height of the centre of mass [m], shape [T] (``None``: free, the legs' posture decides it)."""
    kept: tuple[int, int] | None = None
    """Frames ``(start, stop)`` the clip keeps of the solved plan (``None``: all). The IK solves every frame, so
    that a clip cut from a longer periodic motion starts on the solution the IK has settled into rather than on a
    cold start."""

    @property
    def frame_count(self) -> int:
        """Number of frames."""
        return int(self.joint_target.shape[0])

    def frames(self, start: int, stop: int) -> Plan:
        """The plan of frames ``start .. stop - 1``."""
        cut = slice(start, stop)
        return Plan(fps=self.fps, joint_target=self.joint_target[cut], root_rpy=self.root_rpy[cut],
                    foot_pos=self.foot_pos[cut], foot_rpy=self.foot_rpy[cut], planted=self.planted[cut],
                    orientation_release=self.orientation_release[cut], com_xy=self.com_xy[cut],
                    com_z=None if self.com_z is None else self.com_z[cut])


def default_posture() -> np.ndarray:
    """The knees-bent default posture [rad], shape [29] (:data:`unitracker.robot.DEFAULT_JOINT_POS`)."""
    return np.array([robot.DEFAULT_JOINT_POS.get(n, 0.0) for n in robot.JOINT_NAMES])


def _joint_index(names: tuple[str, ...] | list[str]) -> list[int]:
    return robot.index_of(robot.JOINT_NAMES, names)


class MotionBuilder:
    """Appends frames of a plan phase by phase, then lets families add posture and centre-of-mass offsets.

    Phases (:meth:`hold`, :meth:`shift`, :meth:`step`, :meth:`lift`) move the feet and the support weight and
    return the slice of frames they appended; offsets (:meth:`add_joints`, :meth:`add_root`, :meth:`add_com`)
    are added to any slice afterwards. The first frame is the initial stance at rest.
    """

    def __init__(self, geometry: RobotGeometry, fps: float, *, half_width: float, toe_out: float,
                 origin_xy: tuple[float, float] = (0.0, 0.0), heading: float = 0.0):
        """Start in double support with the feet ``half_width`` [m] either side of ``origin_xy`` across the
        ``heading`` [rad], toes turned out by ``toe_out`` [rad], the weight in the middle."""
        self.geometry = geometry
        self.fps = float(fps)
        side = np.array([1.0, -1.0])  # left foot on +y of the heading frame
        across = rotz(heading)[:2, 1]
        self._foot_xy = np.asarray(origin_xy, dtype=np.float64)[None] + (side * half_width)[:, None] * across[None]
        self._foot_yaw = heading + side * toe_out
        self._support = 0.5
        self._xy: list[np.ndarray] = [self._foot_xy[None].copy()]
        self._z: list[np.ndarray] = [np.zeros((1, 2))]
        self._yaw: list[np.ndarray] = [self._foot_yaw[None].copy()]
        self._pitch: list[np.ndarray] = [np.zeros((1, 2))]
        self._planted: list[np.ndarray] = [np.ones((1, 2), dtype=bool)]
        self._release: list[np.ndarray] = [np.zeros((1, 2))]
        self._weight: list[np.ndarray] = [np.full(1, self._support)]
        self._frame_count = 1
        self._edits: list[tuple[str, slice, list[int] | None, np.ndarray]] = []

    # --- timing ---------------------------------------------------------------------------------------------
    @property
    def frame_count(self) -> int:
        """Frames appended so far (including the initial one)."""
        return self._frame_count

    @property
    def duration(self) -> float:
        """Time [s] of the last frame appended."""
        return (self._frame_count - 1) / self.fps

    @property
    def heading(self) -> float:
        """Mean yaw of the feet [rad] at the last frame."""
        return float(np.mean(self._foot_yaw))

    @property
    def stance_centre(self) -> np.ndarray:
        """Midpoint of the two feet's link origins [m], shape [2], world frame, at the last frame."""
        return self._foot_xy.mean(axis=0)

    @property
    def feet_xy(self) -> np.ndarray:
        """Foot link origins [m], shape [2 (feet), 2], world frame, at the last frame (a copy)."""
        return self._foot_xy.copy()

    @property
    def feet_yaw(self) -> np.ndarray:
        """Foot yaws [rad], shape [2], at the last frame (a copy)."""
        return self._foot_yaw.copy()

    @property
    def half_width(self) -> float:
        """Half the distance [m] between the two foot link origins at the last frame."""
        return 0.5 * float(np.linalg.norm(self._foot_xy[0] - self._foot_xy[1]))

    def support(self, frames: slice) -> np.ndarray:
        """Support weight (0 = all on the left foot, 1 = all on the right) over ``frames`` already appended."""
        return np.concatenate(self._weight)[frames]

    def foot_lift(self, frames: slice) -> np.ndarray:
        """Height [m] of each foot above its planted height over ``frames`` already appended, shape [n, 2]."""
        return np.concatenate(self._z)[frames]

    def times(self, frames: slice) -> np.ndarray:
        """Times [s] of a slice of frames, from the start of the plan."""
        return np.arange(frames.start, frames.stop) / self.fps

    def _frames(self, duration: float) -> np.ndarray:
        """Phases (k / n for k = 1..n) of a phase lasting ``duration`` [s]; at least one frame."""
        n = max(1, int(round(duration * self.fps)))
        return np.arange(1, n + 1) / n

    def _append(self, xy, z, yaw, pitch, planted, weight, release=None) -> slice:
        n = len(weight)
        start = self._frame_count
        self._release.append(np.zeros((n, 2)) if release is None else release)
        self._xy.append(xy)
        self._z.append(z)
        self._yaw.append(yaw)
        self._pitch.append(pitch)
        self._planted.append(planted)
        self._weight.append(weight)
        self._frame_count += n
        self._foot_xy = xy[-1].copy()
        self._foot_yaw = yaw[-1].copy()
        self._support = float(weight[-1])
        return slice(start, start + n)

    # --- phases ---------------------------------------------------------------------------------------------
    def hold(self, duration: float) -> slice:
        """Both feet planted, nothing moves for ``duration`` [s]."""
        s = self._frames(duration)
        n = len(s)
        return self._append(np.repeat(self._foot_xy[None], n, 0), np.zeros((n, 2)),
                            np.repeat(self._foot_yaw[None], n, 0), np.zeros((n, 2)), np.ones((n, 2), dtype=bool),
                            np.full(n, self._support))

    def shift(self, duration: float, support: float) -> slice:
        """Move the weight in double support to ``support`` (0 = all on the left foot, 1 = all on the right)."""
        s = self._frames(duration)
        n = len(s)
        weight = self._support + (support - self._support) * minimum_jerk(s)
        return self._append(np.repeat(self._foot_xy[None], n, 0), np.zeros((n, 2)),
                            np.repeat(self._foot_yaw[None], n, 0), np.zeros((n, 2)), np.ones((n, 2), dtype=bool),
                            weight)

    def _check_unloaded(self, foot: int) -> None:
        loaded = self._support if foot == 1 else 1.0 - self._support
        if loaded > 1e-9:
            raise ValueError(f"foot {robot.FEET_BODY_NAMES[foot]} still carries weight {loaded:.2f}: shift first")

    def step(self, foot: int, to_xy: np.ndarray, to_yaw: float, duration: float, height: float) -> slice:
        """Lift the unloaded ``foot``, carry it flat to ``to_xy`` [m] (world) and ``to_yaw`` [rad], put it down.

        The foot rises first and moves across only once it is clear of the ground (and stops before it lands),
        so its sole never slides along the floor.
        """
        self._check_unloaded(foot)
        s = self._frames(duration)
        n = len(s)
        across = minimum_jerk((s - 0.15) / 0.7)
        xy = np.repeat(self._foot_xy[None], n, 0)
        yaw = np.repeat(self._foot_yaw[None], n, 0)
        z = np.zeros((n, 2))
        xy[:, foot] = self._foot_xy[foot] + across[:, None] * (np.asarray(to_xy) - self._foot_xy[foot])
        yaw[:, foot] = self._foot_yaw[foot] + across * (to_yaw - self._foot_yaw[foot])
        z[:, foot] = height * bump(s)
        planted = np.ones((n, 2), dtype=bool)
        planted[:-1, foot] = False
        return self._append(xy, z, yaw, np.zeros((n, 2)), planted, np.full(n, self._support))

    def lift(self, foot: int, offset_h: np.ndarray, duration: float, *, hold: float = 0.0, pitch: float = 0.0,
             free_orientation: bool = False) -> slice:
        """Lift the unloaded ``foot`` by ``offset_h`` = (forward, left, up) [m] in its own heading frame and bring
        it back to where it was; ``hold`` is the fraction of the phase spent at the far point, ``pitch`` [rad]
        the foot pitch target there (positive turns the toes down). With ``free_orientation`` the foot's
        orientation becomes a soft target while it is away from the ground (kicks); otherwise it stays flat."""
        self._check_unloaded(foot)
        s = self._frames(duration)
        n = len(s)
        rise = 0.5 * (1.0 - hold)
        up = plateau(s, rise)
        # The foot leaves the ground vertically before it moves across, and lands the same way.
        across = plateau(s, 0.65 * rise, start=0.35 * rise)
        offset_w = rotz(self._foot_yaw[foot]) @ np.asarray(offset_h, dtype=np.float64)
        xy = np.repeat(self._foot_xy[None], n, 0)
        z = np.zeros((n, 2))
        pitch_t = np.zeros((n, 2))
        release = np.zeros((n, 2))
        xy[:, foot] += across[:, None] * offset_w[None, :2]
        z[:, foot] = up * offset_w[2]
        pitch_t[:, foot] = across * pitch
        if free_orientation:
            release[:, foot] = across
        planted = np.ones((n, 2), dtype=bool)
        planted[:-1, foot] = False
        return self._append(xy, z, np.repeat(self._foot_yaw[None], n, 0), pitch_t, planted,
                            np.full(n, self._support), release)

    # --- offsets --------------------------------------------------------------------------------------------
    def add_joints(self, frames: slice, offsets: dict[str, np.ndarray]) -> None:
        """Add joint offsets [rad] (each of shape [len(frames)] or scalar) to the default posture."""
        names = list(offsets)
        values = np.stack([np.broadcast_to(np.asarray(offsets[n], dtype=np.float64), (frames.stop - frames.start,))
                           for n in names], axis=-1)
        self._edits.append(("joints", frames, _joint_index(names), values))

    def add_root(self, frames: slice, roll: np.ndarray | float = 0.0, pitch: np.ndarray | float = 0.0) -> None:
        """Add pelvis roll and pitch [rad] (about the heading frame's x and y) to the upright target."""
        n = frames.stop - frames.start
        self._edits.append(("root", frames, None, np.stack([np.broadcast_to(roll, (n,)),
                                                             np.broadcast_to(pitch, (n,))], axis=-1)))

    def add_com(self, frames: slice, offset_h: np.ndarray) -> None:
        """Add an offset [m], shape [len(frames), 2] (forward, left) in the heading frame, to the CoM target."""
        self._edits.append(("com", frames, None, np.asarray(offset_h, dtype=np.float64)))

    # --- output ---------------------------------------------------------------------------------------------
    def build(self) -> Plan:
        """The plan of every frame appended, with every offset applied."""
        geometry = self.geometry
        xy = np.concatenate(self._xy)
        z = np.concatenate(self._z) + geometry.sole_height
        yaw = np.concatenate(self._yaw)
        pitch = np.concatenate(self._pitch)
        planted = np.concatenate(self._planted)
        release = np.concatenate(self._release)
        weight = np.concatenate(self._weight)
        frame_count = len(weight)
        heading = yaw.mean(axis=1)

        joints = np.repeat(default_posture()[None], frame_count, 0)
        root_rp = np.zeros((frame_count, 2))
        com_h = np.zeros((frame_count, 2))
        for kind, frames, index, values in self._edits:
            if kind == "joints":
                joints[frames, index] += values
            elif kind == "root":
                root_rp[frames] += values
            else:
                com_h[frames] += values

        # Sole centres of both feet on the ground, blended by the support weight.
        centre_b = geometry.sole_centre_b[:, :2]  # [2 feet, 2]
        centres = xy + np.einsum("tfij,fj->tfi", rotz(yaw)[..., :2, :2], centre_b)
        # With all the weight on one foot the CoM goes a little inside that sole's centre, towards the other
        # foot: the support margin stays, and the stance ankle needs less roll (the G1 has only ±0.26 rad).
        spacing = np.linalg.norm(centres[:, 1] - centres[:, 0], axis=-1)
        inset = np.minimum(SINGLE_SUPPORT_INSET / np.maximum(spacing, 1e-9), 0.5)
        weight = inset + (1.0 - 2.0 * inset) * weight
        com = (1.0 - weight)[:, None] * centres[:, 0] + weight[:, None] * centres[:, 1]
        com += np.einsum("tij,tj->ti", rotz(heading)[:, :2, :2], com_h)

        # The pelvis leans in its heading frame: roll about the heading x, pitch about the heading y.
        root_rpy = np.stack([root_rp[:, 0], root_rp[:, 1], heading], axis=-1)
        foot_pos = np.concatenate([xy, z[..., None]], axis=-1)
        foot_rpy = np.stack([np.zeros_like(pitch), pitch, yaw], axis=-1)
        return Plan(fps=self.fps, joint_target=joints, root_rpy=root_rpy, foot_pos=foot_pos, foot_rpy=foot_rpy,
                    planted=planted, orientation_release=release, com_xy=com)
