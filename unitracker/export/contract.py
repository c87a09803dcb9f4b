"""The policy contract: what a deployed policy takes and produces, what it expects of the robot, and its metadata.

A :class:`PolicyContract` holds the joint and body orders, the default pose, the PD gains ``kp``/``kd``, the armature
and the effort limits per joint, the action scale and clip, the control and physics rates and the observation's
history and future lengths; :func:`contract_from_env_config` builds it from a training env's config. The observation
is the student observation of :mod:`unitracker.layout`, described field by field with units and frames by
:func:`observation_layout` and identified by that layout's SHA-256 hash (:func:`layout_hash`). :class:`OutputJoints`
names the joints the exported graph's outputs cover: the 23 actuated joints, or all 29 with the wrists held.

:meth:`PolicyContract.to_metadata` writes the contract as ONNX ``metadata_props``, which
:func:`unitracker.export.onnx.export_policy_onnx` stores in the file, in two dialects side by side:

- unitracker's contract, one JSON object under ``unitracker_contract`` (and ``unitracker_format``): the joint order
  (the 23 actuated joints and the full 29, the locked 6), the body order, the default pose, the PD gains
  ``kp``/``kd``, the armature and the effort limits per joint, the action scale and clip, the control and physics
  rates, the quaternion and velocity conventions, the observation layout (:func:`observation_layout`) and its
  SHA-256 hash, and the graph's output joints. :func:`read_contract` parses it and checks all of it against this
  code (:func:`unitracker.export.onnx.load_policy_onnx` does so before it runs anything), and a robot controller can
  build its whole PD loop from it without unitracker.
- the keys the deploy code of mjlab and BeyondMimic reads, each a comma-separated string over the graph's output
  joints: ``joint_names``, ``default_joint_pos`` [rad], ``joint_stiffness`` [N·m/rad], ``joint_damping``
  [N·m·s/rad], ``action_scale`` [rad per action unit; 0 for a held wrist, so ``default + scale · action`` holds it
  whatever the action], and ``observation_names``, one name per contiguous block of the observation in input order
  (``joint_pos_rel[t-24]`` .. ``last_action[t-0]``, then ``ref_root_height[t+1]`` ..; sizes in the contract's
  layout); besides, ``anchor_body_name`` (``pelvis``: the frame the reference terms are expressed in) and
  ``body_names`` (the 30 bodies of the per-body reference terms, in order). Such a stack computes
  ``default + scale · action`` itself; the graph's ``joint_target`` also applies the clip at ``±action_clip`` (10 by
  default, far outside what trained policies output).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from enum import Enum

from unitracker import robot
from unitracker.layout import FUTURE_FIELDS, FUTURE_FRAME_SIZE, PROPRIO_FIELDS, PROPRIO_SIZE

__all__ = [
    "FORMAT_VERSION",
    "INPUT_NAME",
    "OUTPUT_NAMES",
    "OutputJoints",
    "PolicyContract",
    "PolicyFileError",
    "contract_from_env_config",
    "layout_hash",
    "observation_layout",
    "observation_names",
    "read_contract",
]

FORMAT_VERSION = 2
"""Version of the metadata schema written by :meth:`PolicyContract.to_metadata` (2: the contract under one key,
beside the deploy stacks' comma-separated keys; 1: one JSON value per contract entry, under names that now hold
those)."""
INPUT_NAME = "obs"
"""Name of the exported graph's input, the observation."""
OUTPUT_NAMES = ("action", "joint_target")
"""Names of the exported graph's outputs, in output order."""
QUATERNION_CONVENTION = "xyzw"
VELOCITY_CONVENTION = (
    "reference linear velocities are link-origin velocities (not centre of mass) in world frame and reference "
    "angular velocities are in world frame, as stored in motion clips; the proprio root angular velocity is the "
    "pelvis angular velocity expressed in the pelvis frame; joint velocities are hinge rates [rad/s]"
)


def _fields(starts: tuple[int, ...], size: int, described: tuple[tuple[str, str, str], ...]) -> tuple:
    """``(name, size, unit, frame)`` per field of a block of ``size`` entries whose fields start at ``starts``."""
    stops = starts[1:] + (size,)
    return tuple((name, stop - start, unit, frame)
                 for start, stop, (name, unit, frame) in zip(starts, stops, described, strict=True))


_PROPRIO_FIELDS = _fields(PROPRIO_FIELDS, PROPRIO_SIZE, (
    ("joint_pos_rel", "rad", "joint space: q - default_joint_pos, joint_names order"),
    ("joint_vel", "rad/s", "joint space: hinge rates, joint_names order"),
    ("root_ang_vel_b", "rad/s", "root (pelvis) frame: R_root^T w_root"),
    ("projected_gravity_b", "1", "root frame: R_root^T (0, 0, -1)"),
    ("last_action", "action", "the clipped action the policy output at the previous control step, before any "
                              "actuation delay (0 after a reset)"),
))
_FUTURE_FIELDS = _fields(FUTURE_FIELDS, FUTURE_FRAME_SIZE, (
    ("ref_root_height", "m", "world z of the reference pelvis"),
    ("ref_root_rot_6d", "1", "current root frame: first then second column of the rotation matrix of "
                             "q_root^-1 * q_ref_root"),
    ("ref_root_lin_vel_b", "m/s", "current root frame: R_root^T v_ref_root (link-origin velocity)"),
    ("ref_root_ang_vel_b", "rad/s", "current root frame: R_root^T w_ref_root"),
    ("ref_body_pos_r", "m", "reference root frame: R_ref_root^T (p_ref_b - p_ref_root) for each body in "
                            "body_names order, 3 entries per body"),
))


class OutputJoints(Enum):
    """Which joints the exported graph's outputs cover."""

    ACTUATED = "actuated"
    """The 23 joints the policy drives (:data:`unitracker.robot.ACTUATED_JOINT_NAMES`)."""
    ALL = "all"
    """All 29 joints (:data:`unitracker.robot.JOINT_NAMES`), the six wrists held at their default."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The output joints, in output order."""
        return robot.ACTUATED_JOINT_NAMES if self is OutputJoints.ACTUATED else robot.JOINT_NAMES


class PolicyFileError(ValueError):
    """An ONNX policy file lacks the unitracker metadata, or its contract differs from what this code expects."""


def observation_layout(history_length: int, future_count: int, *, control_rate_hz: float) -> dict:
    """The student observation's layout as plain data: order, fields, sizes, units and frames.

    Args:
        history_length: Proprio steps, oldest first; the last one is the current step.
        future_count: Reference frames ``k = 1..K`` after now, ``k / control_rate_hz`` seconds ahead.
        control_rate_hz: Control rate [Hz] (the spacing of the future frames).
    """
    if history_length < 1 or future_count < 0:
        raise ValueError(f"need history_length >= 1 and future_count >= 0, got {history_length}, {future_count}")
    proprio = sum(size for _, size, _, _ in _PROPRIO_FIELDS)
    future = sum(size for _, size, _, _ in _FUTURE_FIELDS)
    return {
        "order": "history steps oldest first (the last is now), then future frames k = 1..future_count",
        "history_length": history_length,
        "future_count": future_count,
        "future_frame_dt": 1.0 / control_rate_hz,
        "proprio_fields": [{"name": n, "size": s, "unit": u, "frame": f} for n, s, u, f in _PROPRIO_FIELDS],
        "future_fields": [{"name": n, "size": s, "unit": u, "frame": f} for n, s, u, f in _FUTURE_FIELDS],
        "proprio_size": proprio,
        "future_frame_size": future,
        "size": history_length * proprio + future_count * future,
        "joint_names": list(robot.ACTUATED_JOINT_NAMES),
        "body_names": list(robot.BODY_NAMES),
        "quaternion_convention": QUATERNION_CONVENTION,
        "rotation_6d": "first two columns of the rotation matrix, column by column",
    }


def layout_hash(layout: dict) -> str:
    """SHA-256 (hex) of the canonical JSON of an observation layout."""
    return hashlib.sha256(json.dumps(layout, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def observation_names(layout: dict) -> list[str]:
    """One name per contiguous block of the observation, in input order: ``field[t-k]`` for the proprio step ``k``
    control steps ago, ``field[t+k]`` for the future reference frame ``k`` (the sizes are the layout's fields')."""
    history = [f"{f['name']}[t-{k}]" for k in range(layout["history_length"] - 1, -1, -1)
               for f in layout["proprio_fields"]]
    future = [f"{f['name']}[t+{k}]" for k in range(1, layout["future_count"] + 1) for f in layout["future_fields"]]
    return history + future


def _csv(values) -> str:
    """Comma-separated, floats at full precision (shortest round-trip form)."""
    return ",".join(repr(float(v)) if isinstance(v, float) else str(v) for v in values)


@dataclass(frozen=True)
class PolicyContract:
    """What a deployed policy expects of the robot and produces for it (per-joint tuples in ``joint_names`` order)."""

    history_length: int
    """Proprio steps in the observation."""
    future_count: int
    """Future reference frames in the observation."""
    default_joint_pos: tuple[float, ...]
    """Default joint positions [rad] (action offsets from them)."""
    kp: tuple[float, ...]
    """PD stiffness [N·m/rad]."""
    kd: tuple[float, ...]
    """PD damping [N·m·s/rad]."""
    armature: tuple[float, ...]
    """Reflected rotor inertia [kg·m²]."""
    effort_limit: tuple[float, ...]
    """Torque limit [N·m] of the PD output."""
    action_scale: tuple[float, ...]
    """[rad per action unit]."""
    action_clip: float
    """Bound on each action entry before scaling."""
    locked_kp: tuple[float, ...]
    """PD stiffness [N·m/rad] to hold the locked joints with on a robot whose wrists move (``locked_joint_names``
    order): the robot table's, at the training env's gain scale."""
    locked_kd: tuple[float, ...]
    """PD damping [N·m·s/rad] of the locked joints, as ``locked_kp``."""
    control_rate_hz: float = 50.0
    """Policy rate [Hz]."""
    physics_rate_hz: float = 200.0
    """Rate [Hz] at which the PD law is applied (physics step of training)."""
    joint_names: tuple[str, ...] = robot.ACTUATED_JOINT_NAMES
    """The 23 actuated joints: order of actions, targets and the joint terms of the observation."""
    all_joint_names: tuple[str, ...] = robot.JOINT_NAMES
    """The robot's 29 joints (motion-file order)."""
    locked_joint_names: tuple[str, ...] = robot.LOCKED_JOINT_NAMES
    """Joints held at 0 (welded in training)."""
    body_names: tuple[str, ...] = robot.BODY_NAMES
    """Body order of the observation's per-body terms."""
    keypoint_body_names: tuple[str, ...] = robot.KEYPOINT_BODY_NAMES
    """Bodies of the tracking metrics and the keypoint termination."""

    @property
    def layout(self) -> dict:
        """The observation layout (:func:`observation_layout`)."""
        return observation_layout(self.history_length, self.future_count, control_rate_hz=self.control_rate_hz)

    @property
    def obs_size(self) -> int:
        """Entries of one observation."""
        return self.layout["size"]

    @property
    def decimation(self) -> int:
        """Physics steps per control step.

        Raises:
            PolicyFileError: if the physics rate is not a whole multiple of the control rate.
        """
        ratio = self.physics_rate_hz / self.control_rate_hz
        if not math.isclose(ratio, round(ratio), abs_tol=1e-9) or round(ratio) < 1:
            raise PolicyFileError(f"physics rate {self.physics_rate_hz} Hz is not a whole multiple of the control rate "
                                  f"{self.control_rate_hz} Hz")
        return int(round(ratio))

    def to_metadata(self, output_joints: OutputJoints = OutputJoints.ACTUATED) -> dict[str, str]:
        """The contract as ONNX ``metadata_props``: unitracker's JSON and the deploy stacks' comma-separated keys
        over the graph's output joints (see the module docstring)."""
        layout = self.layout
        outputs = output_joints.joint_names
        contract = {
            "joint_names": list(self.joint_names),
            "all_joint_names": list(self.all_joint_names),
            "locked_joint_names": list(self.locked_joint_names),
            "body_names": list(self.body_names),
            "keypoint_body_names": list(self.keypoint_body_names),
            "default_joint_pos": list(self.default_joint_pos),
            "kp": list(self.kp),
            "kd": list(self.kd),
            "armature": list(self.armature),
            "effort_limit": list(self.effort_limit),
            "action_scale": list(self.action_scale),
            "action_clip": self.action_clip,
            "locked_kp": list(self.locked_kp),
            "locked_kd": list(self.locked_kd),
            "control_rate_hz": self.control_rate_hz,
            "physics_rate_hz": self.physics_rate_hz,
            "quaternion_convention": QUATERNION_CONVENTION,
            "velocity_convention": VELOCITY_CONVENTION,
            "pd_law": "tau = clip(kp * (joint_target - q) - kd * qd, -effort_limit, effort_limit) at physics_rate_hz",
            "input": {"name": INPUT_NAME, "shape": ["batch", layout["size"]], "dtype": "float32"},
            "outputs": {"action": ["batch", len(outputs)], "joint_names": list(outputs),
                        "joint_target": "default_joint_pos + action_scale * clip(action, -action_clip, action_clip)",
                        "held_joints": [n for n in outputs if n not in self.joint_names]},
            "observation_layout": layout,
            "observation_layout_hash": layout_hash(layout),
        }
        table = self._output_table(outputs)
        return {
            "unitracker_format": json.dumps(FORMAT_VERSION),
            "unitracker_contract": json.dumps(contract),
            "joint_names": _csv(outputs),
            "default_joint_pos": _csv(table["default_joint_pos"]),
            "joint_stiffness": _csv(table["kp"]),
            "joint_damping": _csv(table["kd"]),
            "action_scale": _csv(table["action_scale"]),
            "observation_names": _csv(observation_names(layout)),
            "anchor_body_name": robot.ROOT_BODY_NAME,
            "body_names": _csv(self.body_names),
        }

    def _output_table(self, outputs: tuple[str, ...]) -> dict[str, list[float]]:
        """Default pose, gains and action scale per output joint; a locked joint is held at 0 rad, scale 0."""
        table: dict[str, list[float]] = {"default_joint_pos": [], "kp": [], "kd": [], "action_scale": []}
        for name in outputs:
            if name in self.joint_names:
                j = self.joint_names.index(name)
                row = (self.default_joint_pos[j], self.kp[j], self.kd[j], self.action_scale[j])
            else:
                j = self.locked_joint_names.index(name)
                row = (0.0, self.locked_kp[j], self.locked_kd[j], 0.0)
            for key, value in zip(table, row):
                table[key].append(float(value))
        return table

    @classmethod
    def from_metadata(cls, metadata: dict[str, str], *, origin: str) -> PolicyContract:
        """Parse :meth:`to_metadata`'s output (no checks against this code; :func:`read_contract` does those).

        Raises:
            PolicyFileError: naming ``origin`` when the unitracker metadata is absent, malformed or incomplete.
        """
        if "unitracker_format" not in metadata:
            raise PolicyFileError(f"{origin}: no unitracker metadata (metadata_props holds {sorted(metadata)}); "
                                  f"export the policy with unitracker.export.onnx.export_policy_onnx")
        try:
            version = json.loads(metadata["unitracker_format"])
            if version != FORMAT_VERSION:
                raise PolicyFileError(f"{origin}: metadata format {version}, this unitracker reads format "
                                      f"{FORMAT_VERSION} (export the policy again)")
            values = json.loads(metadata.get("unitracker_contract", "{}"))
        except json.JSONDecodeError as e:
            raise PolicyFileError(f"{origin}: unitracker metadata is not JSON ({e})") from e
        layout = values.get("observation_layout", {})
        try:
            return cls(
                history_length=int(layout["history_length"]), future_count=int(layout["future_count"]),
                default_joint_pos=tuple(map(float, values["default_joint_pos"])), kp=tuple(map(float, values["kp"])),
                kd=tuple(map(float, values["kd"])), armature=tuple(map(float, values["armature"])),
                effort_limit=tuple(map(float, values["effort_limit"])),
                action_scale=tuple(map(float, values["action_scale"])), action_clip=float(values["action_clip"]),
                locked_kp=tuple(map(float, values["locked_kp"])), locked_kd=tuple(map(float, values["locked_kd"])),
                control_rate_hz=float(values["control_rate_hz"]), physics_rate_hz=float(values["physics_rate_hz"]),
                joint_names=tuple(values["joint_names"]), all_joint_names=tuple(values["all_joint_names"]),
                locked_joint_names=tuple(values["locked_joint_names"]), body_names=tuple(values["body_names"]),
                keypoint_body_names=tuple(values["keypoint_body_names"]),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise PolicyFileError(f"{origin}: incomplete unitracker metadata (missing or bad {e})") from e


def contract_from_env_config(config) -> PolicyContract:
    """The contract of a policy trained in an env of ``config`` (:class:`unitracker.env.config.EnvConfig`):
    the robot table's gains times ``sim.gain_scale``, its action scale times ``action.scale_multiplier``."""
    names = robot.ACTUATED_JOINT_NAMES
    motors = [robot.joint_motor(n) for n in names]
    locked = [robot.joint_motor(n) for n in robot.LOCKED_JOINT_NAMES]
    sim = config.sim
    control_dt = sim.physics_dt * sim.decimation
    if not math.isclose(config.reference.step_dt, control_dt, rel_tol=1e-9):
        raise ValueError(f"reference step {config.reference.step_dt} s differs from the control step {control_dt} s")
    return PolicyContract(
        history_length=config.obs.history_length, future_count=config.reference.future_count,
        default_joint_pos=tuple(robot.DEFAULT_JOINT_POS.get(n, 0.0) for n in names),
        kp=tuple(m.kp * sim.gain_scale for m in motors), kd=tuple(m.kd * sim.gain_scale for m in motors),
        armature=tuple(m.armature for m in motors), effort_limit=tuple(m.effort_limit for m in motors),
        action_scale=tuple(robot.ACTION_SCALE[n] * config.action.scale_multiplier for n in names),
        action_clip=float(config.action.clip), locked_kp=tuple(m.kp * sim.gain_scale for m in locked),
        locked_kd=tuple(m.kd * sim.gain_scale for m in locked), control_rate_hz=1.0 / control_dt,
        physics_rate_hz=1.0 / sim.physics_dt,
    )


def read_contract(metadata: dict[str, str], *, origin: str, control_rate_hz: float,
                  physics_rate_hz: float) -> PolicyContract:
    """The contract stored in a policy file's metadata, checked against this code.

    Args:
        metadata: The file's ``metadata_props``, key to value.
        origin: What the errors name (the file).
        control_rate_hz: Control rate [Hz] the caller runs the policy at.
        physics_rate_hz: Physics rate [Hz] the caller applies the PD law at.

    Raises:
        PolicyFileError: naming ``origin``, for metadata without unitracker's contract or with a malformed one, a
            stored observation layout that does not match its stored hash, another joint or body order than
            :mod:`unitracker.robot`, other rates, inconsistent per-joint tables or another observation layout (hash)
            than this code's.
    """
    contract = PolicyContract.from_metadata(metadata, origin=origin)
    values = json.loads(metadata["unitracker_contract"])
    stored_hash = values.get("observation_layout_hash")
    if layout_hash(values["observation_layout"]) != stored_hash:
        raise PolicyFileError(f"{origin}: the stored observation layout does not match its layout hash {stored_hash}")
    _check_contract(contract, stored_hash, origin, control_rate_hz=control_rate_hz, physics_rate_hz=physics_rate_hz)
    return contract


def _first_difference(found: tuple, expected: tuple) -> str:
    """Where the name order ``found`` first departs from ``expected``, for an error message."""
    for i, (a, b) in enumerate(zip(found, expected)):
        if a != b:
            return f"position {i} holds {a!r}, expected {b!r}"
    return f"{len(found)} entries, expected {len(expected)}"


def _check_contract(contract: PolicyContract, stored_hash, origin: str, *, control_rate_hz: float,
                    physics_rate_hz: float) -> None:
    """Raise :class:`PolicyFileError` where a parsed contract, its layout stored under ``stored_hash``, does not
    match this code or the caller's rates."""
    orders = (("joint_names", robot.ACTUATED_JOINT_NAMES), ("all_joint_names", robot.JOINT_NAMES),
              ("locked_joint_names", robot.LOCKED_JOINT_NAMES), ("body_names", robot.BODY_NAMES),
              ("keypoint_body_names", robot.KEYPOINT_BODY_NAMES))
    for field, expected in orders:
        found = getattr(contract, field)
        if found != expected:
            difference = _first_difference(found, expected)
            raise PolicyFileError(f"{origin}: {field} differ from unitracker.robot ({difference})")
    for what, found, expected in (("control", contract.control_rate_hz, control_rate_hz),
                                  ("physics", contract.physics_rate_hz, physics_rate_hz)):
        if not math.isclose(found, expected, rel_tol=1e-9):
            raise PolicyFileError(f"{origin}: {what} rate {found:g} Hz, the caller runs at {expected:g} Hz")
    if contract.decimation < 1:  # the property raises for a non-integer rate ratio
        raise PolicyFileError(f"{origin}: physics rate below the control rate")
    joint_count = len(contract.joint_names)
    for field in ("default_joint_pos", "kp", "kd", "armature", "effort_limit", "action_scale"):
        values = getattr(contract, field)
        if len(values) != joint_count or not all(math.isfinite(v) for v in values):
            raise PolicyFileError(f"{origin}: {field} has {len(values)} entries (finite: "
                                  f"{all(math.isfinite(v) for v in values)}), expected {joint_count} finite values")
    for field in ("locked_kp", "locked_kd"):
        values = getattr(contract, field)
        if len(values) != len(contract.locked_joint_names) or not all(math.isfinite(v) for v in values):
            raise PolicyFileError(f"{origin}: {field} has {len(values)} entries, expected "
                                  f"{len(contract.locked_joint_names)} finite values")
    expected_hash = layout_hash(contract.layout)
    if stored_hash != expected_hash:
        raise PolicyFileError(f"{origin}: observation layout hash {stored_hash} differs from this unitracker's "
                              f"{expected_hash} (history {contract.history_length}, future {contract.future_count}): "
                              f"the policy was exported for another observation layout")

