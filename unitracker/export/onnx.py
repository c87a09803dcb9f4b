"""ONNX export and loading of the deployable policy, with its observation and actuation contract in the file.

The exported graph maps the student's deployable observation to the action and to the PD position targets::

    obs [N, D] float32  ──policy──▶  action [N, J]
                                     joint_target [N, J] = default_joint_pos + action_scale · clip(action, ±clip)

with a dynamic batch axis ``N`` and opset 17 or later. ``J`` is 23, the actuated joints (:attr:`OutputJoints.ACTUATED`),
or 29, every joint of the robot in :data:`unitracker.robot.JOINT_NAMES` order (:attr:`OutputJoints.ALL`, what 29-DoF
deploy stacks expect): then the six wrist entries are constants, action 0 and target the default pose (0 rad), as the
wrists were welded there in training. Whatever normalisation the policy applies is inside it, so it runs exactly once
(the wrapper adds none). ``D`` and the order of the observation entries are the student observation's of
:mod:`unitracker.layout`, described field by field in the file.

The file's ``metadata_props`` are the contract's (:meth:`PolicyContract.to_metadata`): unitracker's contract as one
JSON object beside the comma-separated keys the deploy code of mjlab and BeyondMimic reads, both described in
:mod:`unitracker.export.contract`. :func:`load_policy_onnx` checks the stored contract against this code and the
graph's input and outputs against the contract before it runs anything.
"""

from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.export.contract import (
    INPUT_NAME,
    OUTPUT_NAMES,
    OutputJoints,
    PolicyContract,
    PolicyFileError,
    read_contract,
)

__all__ = ["OnnxPolicy", "export_policy_onnx", "load_policy_onnx", "parity_error"]

OPSET = 17
"""ONNX opset of exported graphs."""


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
    """Load an exported policy and check its contract against this code (:func:`read_contract`).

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
    contract = read_contract(metadata, origin=str(path), control_rate_hz=control_rate_hz,
                             physics_rate_hz=physics_rate_hz)
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    outputs = json.loads(metadata["unitracker_contract"]).get("outputs", {})
    output_joint_names = tuple(outputs.get("joint_names", contract.joint_names))
    if output_joint_names not in (OutputJoints.ACTUATED.joint_names, OutputJoints.ALL.joint_names):
        raise PolicyFileError(f"{path}: output joints {list(output_joint_names)} are neither the 23 actuated joints "
                              f"nor all 29 of unitracker.robot")
    _check_graph(session, contract, path, len(output_joint_names))
    return OnnxPolicy(path, contract, session, output_joint_names=output_joint_names)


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
