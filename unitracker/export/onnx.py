"""ONNX export of the deployable policy, with its observation and actuation contract in the file.

The exported graph maps the student's deployable observation to the action and to the PD position targets::

    obs [N, D] float32  ──policy──▶  action [N, J]
                                     joint_target [N, J] = default_joint_pos + action_scale · clip(action, ±clip)

with a dynamic batch axis ``N`` and opset 17 or later. ``J`` is 23, the actuated joints (:attr:`OutputJoints.ACTUATED`),
or 29, every joint of the robot in :data:`unitracker.robot.JOINT_NAMES` order (:attr:`OutputJoints.ALL`, what 29-DoF
deploy stacks expect): then the six wrist entries are constants, action 0 and target the default pose (0 rad), as the
wrists were welded there in training. Whatever normalisation the policy applies is inside it, so it runs exactly once
(the wrapper adds none). ``D`` and the order of the observation entries are the student observation's of
:mod:`unitracker.layout`, described field by field in the file.

Metadata (``metadata_props``) in two dialects side by side:

- unitracker's contract, one JSON object under ``unitracker_contract`` (and ``unitracker_format``): the joint order
  (the 23 actuated joints and the full 29, the locked 6), the body order, the default pose, the PD gains
  ``kp``/``kd``, the armature and the effort limits per joint, the action scale and clip, the control and physics
  rates, the quaternion and velocity conventions, the observation layout (:func:`observation_layout`) and its
  SHA-256 hash, and the graph's output joints. :func:`load_policy_onnx` checks all of it against this code before
  it runs anything, and a robot controller can build its whole PD loop from it without unitracker.
- the keys the deploy code of mjlab and BeyondMimic reads, each a comma-separated string over the graph's ``J``
  output joints: ``joint_names``, ``default_joint_pos`` [rad], ``joint_stiffness`` [N·m/rad], ``joint_damping``
  [N·m·s/rad], ``action_scale`` [rad per action unit; 0 for a held wrist, so ``default + scale · action`` holds it
  whatever the action], and ``observation_names``, one name per contiguous block of the observation in input order
  (``joint_pos_rel[t-24]`` .. ``last_action[t-0]``, then ``ref_root_height[t+1]`` ..; sizes in the contract's
  layout); besides, ``anchor_body_name`` (``pelvis``: the frame the reference terms are expressed in) and
  ``body_names`` (the 30 bodies of the per-body reference terms, in order). Such a stack computes
  ``default + scale · action`` itself; the graph's ``joint_target`` also applies the clip at ``±action_clip`` (10 by
  default, far outside what trained policies output).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import warnings
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.layout import FUTURE_FIELDS, FUTURE_FRAME_SIZE, PROPRIO_FIELDS, PROPRIO_SIZE

__all__ = [
    "FORMAT_VERSION",
    "OnnxPolicy",
    "OutputJoints",
    "PolicyContract",
    "PolicyFileError",
    "contract_from_env_config",
    "export_policy_onnx",
    "layout_hash",
    "load_policy_onnx",
    "observation_layout",
    "observation_names",
    "parity_error",
]

FORMAT_VERSION = 2
"""Version of the metadata schema written by :func:`export_policy_onnx` (2: the contract under one key, beside
the deploy stacks' comma-separated keys; 1: one JSON value per contract entry, under names that now hold those)."""
OPSET = 17
"""ONNX opset of exported graphs."""
INPUT_NAME = "obs"
OUTPUT_NAMES = ("action", "joint_target")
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
        """Parse :meth:`to_metadata`'s output (no checks against this code; :func:`load_policy_onnx` does those).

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


def _deployable(policy, contract: PolicyContract, output_joints: OutputJoints = OutputJoints.ACTUATED):
    """``policy`` wrapped to also output the PD targets (a new module; ``policy`` is shared, not copied), over the
    output joints: a joint the policy does not drive gets action 0 and target 0 rad (its welded pose)."""
    import torch

    outputs = output_joints.joint_names
    # Output column k reads column gather[k] of [x, 0]: an actuated joint's entry, or the appended zero column.
    gather = [contract.joint_names.index(n) if n in contract.joint_names else len(contract.joint_names)
              for n in outputs]
    widen = gather != list(range(len(contract.joint_names)))

    class Deployable(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.policy = policy
            self.register_buffer("default_joint_pos", torch.tensor(contract.default_joint_pos, dtype=torch.float32))
            self.register_buffer("action_scale", torch.tensor(contract.action_scale, dtype=torch.float32))
            self.register_buffer("gather", torch.tensor(gather, dtype=torch.long))
            self.clip = float(contract.action_clip)
            self.widen = widen

        def forward(self, obs):
            action = self.policy(obs)
            target = self.default_joint_pos + self.action_scale * torch.clamp(action, -self.clip, self.clip)
            if self.widen:
                zero = torch.zeros_like(action[:, :1])
                action = torch.index_select(torch.cat([action, zero], dim=1), 1, self.gather)
                target = torch.index_select(torch.cat([target, zero], dim=1), 1, self.gather)
            return action, target

    return Deployable()


def export_policy_onnx(policy, path: str | Path, contract: PolicyContract, *, opset: int = OPSET,
                       output_joints: OutputJoints = OutputJoints.ACTUATED) -> Path:
    """Write ``policy`` (a torch module ``[N, D] -> [N, 23]``, normaliser inside; TorchScript too) as an ONNX file.

    The graph has input ``obs`` [N, D] and outputs ``action`` and ``joint_target`` [N, J], float32, dynamic
    ``N``, ``J`` the output joints' count (23, or 29 with the wrists held); the contract is stored as metadata.
    A CPU copy of the policy is exported in eval mode (the caller's module is left as it was). The file is written
    atomically.

    Raises:
        ValueError: if the policy's output is not [N, 23] for an input of the contract's size, or opset < 17.
    """
    import onnx
    import torch

    from unitracker.fileio import write_atomic

    if opset < 17:
        raise ValueError(f"opset {opset} < 17")
    path = Path(path)
    sample = torch.zeros(2, contract.obs_size)
    policy = _cpu_copy(policy)
    with torch.no_grad():
        out = policy(sample)
    joint_count = len(contract.joint_names)
    if tuple(out.shape) != (2, joint_count):
        raise ValueError(f"policy maps [2, {contract.obs_size}] to {tuple(out.shape)}, expected (2, {joint_count})")
    deployable = _deployable(policy, contract, output_joints)
    if isinstance(policy, torch.jit.ScriptModule):  # the tracer cannot step into a TorchScript submodule
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            deployable = torch.jit.script(deployable)
    buffer = _export_bytes(deployable, sample, opset)
    model = onnx.load_from_string(buffer)
    model.producer_name = "unitracker"
    model.doc_string = "unitracker deployable G1 tracking policy: obs -> (action, joint_target); see metadata_props"
    for key, value in contract.to_metadata(output_joints).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    write_atomic(path, lambda f: f.write(model.SerializeToString()))
    return path


def _cpu_copy(policy):
    """A copy of ``policy`` on the CPU in eval mode (the caller's module keeps its device and mode)."""
    policy = copy.deepcopy(policy)
    if any(t.device.type != "cpu" for t in (*policy.parameters(), *policy.buffers())):
        policy = policy.cpu()
    return policy.eval()


def _export_bytes(module, sample, opset: int) -> bytes:
    """The module as ONNX bytes through the TorchScript exporter (the dynamo exporter needs onnxscript)."""
    import io

    import torch

    buffer = io.BytesIO()
    axes = {name: {0: "batch"} for name in (INPUT_NAME, *OUTPUT_NAMES)}
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        torch.onnx.export(module, (sample,), buffer, dynamo=False, opset_version=opset, input_names=[INPUT_NAME],
                          output_names=list(OUTPUT_NAMES), dynamic_axes=axes, do_constant_folding=True)
    return buffer.getvalue()


class OnnxPolicy:
    """An exported policy on onnxruntime (CPU), checked against this code's contract.

    Attributes:
        path: The file.
        contract: Its :class:`PolicyContract`.
        session: The ``onnxruntime.InferenceSession``.
        output_joint_names: The joints of the graph's outputs (the 23 of the contract, or all 29).
    """

    def __init__(self, path: Path, contract: PolicyContract, session, *,
                 output_joint_names: tuple[str, ...] = robot.ACTUATED_JOINT_NAMES):
        self.path = path
        self.contract = contract
        self.session = session
        self.output_joint_names = tuple(output_joint_names)
        self._outputs = list(OUTPUT_NAMES)
        columns = robot.index_of(self.output_joint_names, contract.joint_names)
        self._columns = None if columns == list(range(len(self.output_joint_names))) else np.array(columns)

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions and PD targets for observations.

        Args:
            obs: Deployable observations, shape [N, D] or [D] (cast to float32).

        Returns:
            ``(action, joint_target)``, each [N, 23] float32 ([23] for a [D] input) in ``contract.joint_names``
            order, also from a file of 29 outputs (its actuated columns); targets in [rad].
        """
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if batch.ndim != 2 or batch.shape[1] != self.contract.obs_size:
            raise ValueError(f"{self.path}: observation of shape {obs.shape}, the policy takes [N, "
                             f"{self.contract.obs_size}]")
        action, target = self.session.run(self._outputs, {INPUT_NAME: np.ascontiguousarray(batch)})
        if self._columns is not None:
            action, target = action[:, self._columns], target[:, self._columns]
        return (action[0], target[0]) if single else (action, target)


def load_policy_onnx(path: str | Path, *, control_rate_hz: float = 50.0, physics_rate_hz: float = 200.0,
                     threads: int = 1) -> OnnxPolicy:
    """Load an exported policy and check its contract against this code.

    Args:
        path: File written by :func:`export_policy_onnx`.
        control_rate_hz: Control rate [Hz] the caller runs the policy at.
        physics_rate_hz: Physics rate [Hz] the caller applies the PD law at.
        threads: onnxruntime intra-op threads (1 is fastest for one robot).

    Raises:
        PolicyFileError: naming the file, for a file without unitracker metadata, another joint or body order than
            :mod:`unitracker.robot`, other rates, another observation layout (hash), inconsistent per-joint tables
            or a graph whose input or outputs do not match the contract.
    """
    import onnx
    import onnxruntime as ort

    path = Path(path)
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as e:  # onnx raises DecodeError, OSError and others for unreadable files
        raise PolicyFileError(f"{path}: not a readable ONNX file ({e})") from e
    metadata = {p.key: p.value for p in model.metadata_props}
    contract = PolicyContract.from_metadata(metadata, origin=str(path))
    values = json.loads(metadata["unitracker_contract"])
    stored_hash = values.get("observation_layout_hash")
    if layout_hash(values["observation_layout"]) != stored_hash:
        raise PolicyFileError(f"{path}: the stored observation layout does not match its layout hash {stored_hash}")
    _check_contract(contract, stored_hash, path, control_rate_hz=control_rate_hz, physics_rate_hz=physics_rate_hz)
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    output_joint_names = tuple(values.get("outputs", {}).get("joint_names", contract.joint_names))
    if output_joint_names not in (OutputJoints.ACTUATED.joint_names, OutputJoints.ALL.joint_names):
        raise PolicyFileError(f"{path}: output joints {list(output_joint_names)} are neither the 23 actuated joints "
                              f"nor all 29 of unitracker.robot")
    _check_graph(session, contract, path, len(output_joint_names))
    return OnnxPolicy(path, contract, session, output_joint_names=output_joint_names)


def _first_difference(found: tuple, expected: tuple) -> str:
    for i, (a, b) in enumerate(zip(found, expected)):
        if a != b:
            return f"position {i} holds {a!r}, expected {b!r}"
    return f"{len(found)} entries, expected {len(expected)}"


def _check_contract(contract: PolicyContract, stored_hash, path: Path, *, control_rate_hz: float,
                    physics_rate_hz: float) -> None:
    orders = (("joint_names", robot.ACTUATED_JOINT_NAMES), ("all_joint_names", robot.JOINT_NAMES),
              ("locked_joint_names", robot.LOCKED_JOINT_NAMES), ("body_names", robot.BODY_NAMES),
              ("keypoint_body_names", robot.KEYPOINT_BODY_NAMES))
    for field, expected in orders:
        found = getattr(contract, field)
        if found != expected:
            difference = _first_difference(found, expected)
            raise PolicyFileError(f"{path}: {field} differ from unitracker.robot ({difference})")
    for what, found, expected in (("control", contract.control_rate_hz, control_rate_hz),
                                  ("physics", contract.physics_rate_hz, physics_rate_hz)):
        if not math.isclose(found, expected, rel_tol=1e-9):
            raise PolicyFileError(f"{path}: {what} rate {found:g} Hz, the caller runs at {expected:g} Hz")
    if contract.decimation < 1:  # the property raises for a non-integer rate ratio
        raise PolicyFileError(f"{path}: physics rate below the control rate")
    joint_count = len(contract.joint_names)
    for field in ("default_joint_pos", "kp", "kd", "armature", "effort_limit", "action_scale"):
        values = getattr(contract, field)
        if len(values) != joint_count or not all(math.isfinite(v) for v in values):
            raise PolicyFileError(f"{path}: {field} has {len(values)} entries (finite: "
                                  f"{all(math.isfinite(v) for v in values)}), expected {joint_count} finite values")
    for field in ("locked_kp", "locked_kd"):
        values = getattr(contract, field)
        if len(values) != len(contract.locked_joint_names) or not all(math.isfinite(v) for v in values):
            raise PolicyFileError(f"{path}: {field} has {len(values)} entries, expected "
                                  f"{len(contract.locked_joint_names)} finite values")
    expected_hash = layout_hash(contract.layout)
    if stored_hash != expected_hash:
        raise PolicyFileError(f"{path}: observation layout hash {stored_hash} differs from this unitracker's "
                              f"{expected_hash} (history {contract.history_length}, future {contract.future_count}): "
                              f"the policy was exported for another observation layout")


def _check_graph(session, contract: PolicyContract, path: Path, output_count: int) -> None:
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if [i.name for i in inputs] != [INPUT_NAME] or inputs[0].shape[-1] != contract.obs_size:
        raise PolicyFileError(f"{path}: graph inputs {[(i.name, i.shape) for i in inputs]}, expected "
                              f"{INPUT_NAME} [batch, {contract.obs_size}]")
    if tuple(o.name for o in outputs) != OUTPUT_NAMES or any(o.shape[-1] != output_count for o in outputs):
        raise PolicyFileError(f"{path}: graph outputs {[(o.name, o.shape) for o in outputs]}, expected "
                              f"{list(OUTPUT_NAMES)} [batch, {output_count}]")


def parity_error(policy, onnx_policy: OnnxPolicy, obs: np.ndarray) -> float:
    """Largest absolute difference between the torch policy (plus the target conversion) and the ONNX file.

    Args:
        policy: The torch module that was exported.
        onnx_policy: The loaded file.
        obs: Observations, shape [N, D].
    """
    import torch

    policy = _cpu_copy(policy)
    with torch.no_grad():
        action, target = _deployable(policy, onnx_policy.contract)(torch.as_tensor(obs, dtype=torch.float32))
    onnx_action, onnx_target = onnx_policy(obs)
    return float(max(np.abs(action.numpy() - onnx_action).max(), np.abs(target.numpy() - onnx_target).max()))
