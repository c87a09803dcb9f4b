"""ONNX export: torch/onnxruntime parity (random and recorded observations), PD targets in the graph, the metadata
contract, and clear errors for files that break it (research/aesthetics_reliability.md R32)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from unitracker import robot
from unitracker.env.config import EnvConfig
from unitracker.export.contract import OutputJoints, PolicyFileError, contract_from_env_config, layout_hash
from unitracker.export.onnx import export_policy_onnx, load_policy_onnx, parity_error
from unitracker.learn.normalizer import ObsNormalizer

PARITY_ATOL = 1e-5
JOINTS = len(robot.ACTUATED_JOINT_NAMES)


class TinyStudent(torch.nn.Module):
    """A student-shaped module: normaliser inside, then a small MLP to 23 actions (unit-scale activations; actions
    of about ``output_gain``)."""

    def __init__(self, obs_size: int, *, seed: int, output_gain: float = 1.0):
        super().__init__()
        generator = torch.Generator().manual_seed(seed)
        self.normalizer = ObsNormalizer(obs_size)
        self.net = torch.nn.Sequential(torch.nn.Linear(obs_size, 32), torch.nn.ELU(), torch.nn.Linear(32, JOINTS))
        with torch.no_grad():
            for layer in (self.net[0], self.net[2]):
                layer.weight.copy_(torch.randn(layer.weight.shape, generator=generator) / layer.in_features**0.5)
                layer.bias.copy_(0.1 * torch.randn(layer.bias.shape, generator=generator))
            self.net[-1].weight.mul_(output_gain)
        # Non-trivial statistics: a missing or doubled normalisation changes the outputs.
        self.normalizer.update(3.0 + 2.0 * torch.randn(256, obs_size, generator=generator))
        self.eval()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalizer(obs))


@pytest.fixture(scope="module")
def contract():
    # A short history keeps the test network small; the layout code is the same as for 25 steps.
    config = EnvConfig()
    config = dataclasses.replace(config, obs=dataclasses.replace(config.obs, history_length=3),
                                 action=dataclasses.replace(config.action, clip=2.0))
    return contract_from_env_config(config)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, contract):
    student = TinyStudent(contract.obs_size, seed=0, output_gain=4.0)
    path = export_policy_onnx(student, tmp_path_factory.mktemp("onnx") / "policy.onnx", contract)
    return student, path


def test_parity_on_random_observations_and_dynamic_batch(exported, contract):
    student, path = exported
    policy = load_policy_onnx(path)
    obs = np.random.default_rng(1).normal(3.0, 2.0, size=(1000, contract.obs_size)).astype(np.float32)
    assert parity_error(student, policy, obs) <= PARITY_ATOL
    with torch.no_grad():
        expected = student.net((torch.as_tensor(obs) - student.normalizer.mean) / student.normalizer.std
                               ).numpy()  # normalised once (clip 5 is not reached by these samples' bulk)
    action, _ = policy(obs)
    inside = np.abs((obs - student.normalizer.mean.numpy()) / student.normalizer.std.numpy()).max(axis=1) < 5.0
    assert inside.sum() > 10
    np.testing.assert_allclose(action[inside], expected[inside], atol=PARITY_ATOL)
    for batch in (1, 7):
        a, t = policy(obs[:batch])
        assert a.shape == t.shape == (batch, JOINTS) and a.dtype == np.float32
    a1, t1 = policy(obs[0])
    assert a1.shape == (JOINTS,) and np.array_equal(a1, policy(obs[:1])[0][0])


def test_joint_targets_are_default_plus_scaled_clipped_action(exported, contract):
    _, path = exported
    policy = load_policy_onnx(path)
    obs = np.random.default_rng(2).normal(3.0, 2.0, size=(64, contract.obs_size)).astype(np.float32)
    action, target = policy(obs)
    assert (np.abs(action) > contract.action_clip).any(), "the test policy must exercise the clip"
    default = np.array([robot.DEFAULT_JOINT_POS.get(j, 0.0) for j in robot.ACTUATED_JOINT_NAMES], np.float32)
    scale = np.array([robot.ACTION_SCALE[j] for j in robot.ACTUATED_JOINT_NAMES], np.float32)
    np.testing.assert_allclose(target, default + scale * np.clip(action, -2.0, 2.0), atol=1e-6)


def test_metadata_holds_the_contract(exported, contract):
    import onnx

    _, path = exported
    model = onnx.load(str(path))
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    props = {p.key: p.value for p in model.metadata_props}
    assert json.loads(props["unitracker_format"]) == 2
    meta = json.loads(props["unitracker_contract"])
    assert meta["joint_names"] == list(robot.ACTUATED_JOINT_NAMES)
    assert meta["all_joint_names"] == list(robot.JOINT_NAMES)
    assert meta["body_names"] == list(robot.BODY_NAMES)
    assert meta["kp"] == [robot.joint_motor(j).kp for j in robot.ACTUATED_JOINT_NAMES]
    assert meta["kd"] == [robot.joint_motor(j).kd for j in robot.ACTUATED_JOINT_NAMES]
    assert meta["locked_kp"] == [robot.joint_motor(j).kp for j in robot.LOCKED_JOINT_NAMES]
    assert meta["effort_limit"] == [robot.joint_motor(j).effort_limit for j in robot.ACTUATED_JOINT_NAMES]
    assert meta["action_scale"] == [robot.ACTION_SCALE[j] for j in robot.ACTUATED_JOINT_NAMES]
    assert meta["default_joint_pos"][robot.ACTUATED_JOINT_NAMES.index("left_knee_joint")] == 0.669
    assert meta["action_clip"] == 2.0
    assert (meta["control_rate_hz"], meta["physics_rate_hz"]) == (50.0, 200.0)
    assert meta["quaternion_convention"] == "xyzw" and "link-origin" in meta["velocity_convention"]
    assert meta["outputs"]["joint_names"] == list(robot.ACTUATED_JOINT_NAMES) and meta["outputs"]["held_joints"] == []
    layout = meta["observation_layout"]
    assert (layout["history_length"], layout["future_count"]) == (3, 5)
    assert [f["size"] for f in layout["proprio_fields"]] == [23, 23, 3, 3, 23]
    assert [f["size"] for f in layout["future_fields"]] == [1, 6, 3, 3, 90]
    assert layout["size"] == contract.obs_size == 3 * 75 + 5 * 103
    assert meta["observation_layout_hash"] == layout_hash(layout)
    assert layout_hash(dataclasses.replace(contract, history_length=25).layout) != layout_hash(layout)


def _deploy_stack_read(path) -> dict:
    """Read a policy file as the mjlab/BeyondMimic deploy code does: ``metadata_props`` as strings, the per-joint
    keys split on commas (floats parsed), the I/O sizes from the graph; then run it on onnxruntime."""
    import onnx
    import onnxruntime as ort

    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    read = {key: props[key].split(",") for key in ("joint_names", "observation_names")}
    for key in ("default_joint_pos", "joint_stiffness", "joint_damping", "action_scale"):
        read[key] = np.array([float(v) for v in props[key].split(",")])
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (obs,), outputs = session.get_inputs(), session.get_outputs()
    read["obs_size"], read["output_sizes"] = obs.shape[-1], [o.shape[-1] for o in outputs]
    batch = np.random.default_rng(5).normal(3.0, 2.0, size=(4, obs.shape[-1])).astype(np.float32)
    read["action"], read["joint_target"] = session.run([o.name for o in outputs], {obs.name: batch})
    read["props"] = props
    return read


@pytest.mark.parametrize("output_joints", [OutputJoints.ACTUATED, OutputJoints.ALL])
def test_deploy_stacks_read_the_comma_separated_keys(exported, contract, tmp_path, output_joints):
    student, _ = exported
    path = export_policy_onnx(student, tmp_path / "deploy.onnx", contract, output_joints=output_joints)
    read = _deploy_stack_read(path)
    names = list(output_joints.joint_names)
    joint_count = len(names)
    assert read["joint_names"] == names and joint_count == (23 if output_joints is OutputJoints.ACTUATED else 29)
    assert read["output_sizes"] == [joint_count, joint_count]
    for key in ("default_joint_pos", "joint_stiffness", "joint_damping", "action_scale"):
        assert read[key].shape == (joint_count,) and np.isfinite(read[key]).all(), key
    assert (read["joint_stiffness"] > 0).all() and (read["joint_damping"] > 0).all()
    for j, name in enumerate(names):
        assert read["joint_stiffness"][j] == pytest.approx(robot.joint_motor(name).kp, rel=1e-12)
        assert read["joint_damping"][j] == pytest.approx(robot.joint_motor(name).kd, rel=1e-12)
        assert read["default_joint_pos"][j] == robot.DEFAULT_JOINT_POS.get(name, 0.0)
    # The observation names cover the input: one per block, the blocks' sizes sum to the input size.
    layout = json.loads(read["props"]["unitracker_contract"])["observation_layout"]
    block_sizes = ([f["size"] for f in layout["proprio_fields"]] * layout["history_length"]
                   + [f["size"] for f in layout["future_fields"]] * layout["future_count"])
    assert len(read["observation_names"]) == len(block_sizes) and sum(block_sizes) == read["obs_size"]
    assert read["observation_names"][0] == "joint_pos_rel[t-2]"
    assert read["observation_names"][-1] == "ref_body_pos_r[t+5]"
    assert read["props"]["anchor_body_name"] == "pelvis"
    assert read["props"]["body_names"].split(",") == list(robot.BODY_NAMES)
    # What such a stack computes from the action agrees with the graph's targets (inside the clip).
    action, target = read["action"], read["joint_target"]
    assert action.shape == target.shape == (4, joint_count)
    inside = np.abs(action) <= contract.action_clip
    computed = read["default_joint_pos"] + read["action_scale"] * action
    np.testing.assert_allclose(target[inside], computed[inside], atol=1e-6)
    actuated = [names.index(n) for n in robot.ACTUATED_JOINT_NAMES]
    held = [names.index(n) for n in names if n in robot.LOCKED_JOINT_NAMES]
    assert len(held) == (0 if output_joints is OutputJoints.ACTUATED else 6)
    assert (action[:, held] == 0.0).all() and (target[:, held] == 0.0).all() and (read["action_scale"][held] == 0).all()
    # The actuated columns are the 23-output file's, and unitracker's loader reads either file the same way.
    policy = load_policy_onnx(path)
    assert policy.output_joint_names == tuple(names)
    reference = load_policy_onnx(exported[1])
    obs = np.random.default_rng(5).normal(3.0, 2.0, size=(4, contract.obs_size)).astype(np.float32)
    np.testing.assert_array_equal(action[:, actuated], reference(obs)[0])
    np.testing.assert_array_equal(policy(obs)[1], reference(obs)[1])
    assert parity_error(student, policy, obs) <= PARITY_ATOL


def test_recorded_env_observations_match(env_clips_small, device, contract, tmp_path):
    """Observations recorded from a tiny CPU TrackingEnv run give the same outputs in torch and onnxruntime."""
    from unitracker.env import TrackingEnv, student_env_config
    from unitracker.eval.sweep import evaluation_config
    from unitracker.motion.library import MotionLibrary

    config = evaluation_config(student_env_config(2), 2, max_frames=30)
    env = TrackingEnv(config, MotionLibrary.from_clips(env_clips_small, device=device), device=device)
    env_contract = contract_from_env_config(config)
    student = TinyStudent(env_contract.obs_size, seed=3)
    policy = load_policy_onnx(export_policy_onnx(student, tmp_path / "env.onnx", env_contract))
    env.reset_envs([0, 1], clip_ids=[0, 1])
    recorded = [env.obs["student"].clone()]
    with torch.no_grad():
        for _ in range(8):
            env.step(student(env.obs["student"]))
            recorded.append(env.obs["student"].clone())
    obs = torch.cat(recorded).numpy()
    assert obs.shape == (18, env_contract.obs_size) and np.isfinite(obs).all()
    assert obs.std(axis=0).max() > 0.0
    assert parity_error(student, policy, obs) <= PARITY_ATOL


def _contract_json(path) -> dict:
    import onnx

    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    return json.loads(props["unitracker_contract"])


def _rewrite(path, out, **changes):
    """Copy an exported file with entries of its unitracker contract replaced (value None: removed)."""
    import onnx

    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    values = json.loads(props["unitracker_contract"])
    for key, value in changes.items():
        if value is None:
            values.pop(key, None)
        else:
            values[key] = value
    props["unitracker_contract"] = json.dumps(values)
    del model.metadata_props[:]
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(out))
    return out


def test_metadata_errors_are_clear(exported, tmp_path):
    import onnx

    _, path = exported
    model = onnx.load(str(path))
    del model.metadata_props[:]
    onnx.save(model, str(tmp_path / "bare.onnx"))
    with pytest.raises(PolicyFileError, match="no unitracker metadata"):
        load_policy_onnx(tmp_path / "bare.onnx")
    model = onnx.load(str(path))
    next(p for p in model.metadata_props if p.key == "unitracker_format").value = "1"
    onnx.save(model, str(tmp_path / "v1.onnx"))
    with pytest.raises(PolicyFileError, match="metadata format 1, this unitracker reads format 2"):
        load_policy_onnx(tmp_path / "v1.onnx")

    swapped = list(robot.ACTUATED_JOINT_NAMES)
    swapped[0], swapped[6] = swapped[6], swapped[0]
    with pytest.raises(PolicyFileError, match="joint_names differ.*position 0"):
        load_policy_onnx(_rewrite(path, tmp_path / "order.onnx", joint_names=swapped))
    with pytest.raises(PolicyFileError, match="control rate 100 Hz"):
        load_policy_onnx(_rewrite(path, tmp_path / "rate.onnx", control_rate_hz=100.0))
    with pytest.raises(PolicyFileError, match="physics rate 200 Hz, the caller runs at 500 Hz"):
        load_policy_onnx(path, physics_rate_hz=500.0)
    with pytest.raises(PolicyFileError, match="does not match its layout hash"):
        load_policy_onnx(_rewrite(path, tmp_path / "hash.onnx", observation_layout_hash="0" * 64))
    layout = _contract_json(path)["observation_layout"]
    layout["history_length"] = 10  # the stored hash no longer describes the layout
    with pytest.raises(PolicyFileError, match="does not match its layout hash"):
        load_policy_onnx(_rewrite(path, tmp_path / "layout.onnx", observation_layout=layout))
    # A self-consistent file from a unitracker whose observation differs (here: gravity in another frame).
    layout = _contract_json(path)["observation_layout"]
    layout["proprio_fields"][3]["frame"] = "world frame"
    other = _rewrite(path, tmp_path / "other.onnx", observation_layout=layout,
                     observation_layout_hash=layout_hash(layout))
    with pytest.raises(PolicyFileError, match="differs from this unitracker's .*another observation layout"):
        load_policy_onnx(other)
    with pytest.raises(PolicyFileError, match="incomplete"):
        load_policy_onnx(_rewrite(path, tmp_path / "kp.onnx", kp=None))
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(PolicyFileError, match="not a readable ONNX file"):
        load_policy_onnx(tmp_path / "junk.onnx")


def test_export_refuses_a_policy_of_the_wrong_shape(contract, tmp_path):
    with pytest.raises(ValueError, match="expected \\(2, 23\\)"):
        export_policy_onnx(torch.nn.Linear(contract.obs_size, 12), tmp_path / "bad.onnx", contract)
    assert not (tmp_path / "bad.onnx").exists()


@pytest.fixture(scope="module")
def env_clips_small():
    """Two 1 s standing clips with swinging arms."""
    from unitracker.motion.fk import clip_from_joints

    clips = []
    for i in range(2):
        t = np.arange(50) / 50.0
        joint_pos = np.tile([robot.DEFAULT_JOINT_POS.get(j, 0.0) for j in robot.JOINT_NAMES], (50, 1))
        joint_pos[:, robot.JOINT_NAMES.index("left_shoulder_pitch_joint")] += 0.4 * np.sin((2 + i) * t)
        root_pos = np.tile([0.0, 0.0, robot.DEFAULT_ROOT_HEIGHT], (50, 1))
        clips.append(clip_from_joints(f"small/{i}", 50.0, root_pos, np.tile([0.0, 0.0, 0.0, 1.0], (50, 1)), joint_pos,
                                      source="test", licence="test"))
    return clips


@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_torchscript_policies_export_too(contract, tmp_path):
    student = torch.jit.script(torch.nn.Sequential(torch.nn.Linear(contract.obs_size, 16), torch.nn.ELU(),
                                                   torch.nn.Linear(16, JOINTS)))
    policy = load_policy_onnx(export_policy_onnx(student, tmp_path / "script.onnx", contract))
    obs = np.random.default_rng(4).normal(size=(100, contract.obs_size)).astype(np.float32)
    assert parity_error(student, policy, obs) <= PARITY_ATOL
