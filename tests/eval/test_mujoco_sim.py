"""MuJoCo sim-to-sim: the host observation builder equals the Newton env's student observation on the same states,
the MuJoCo model steps like Newton's, and the loop plays a clip end to end with an exported policy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from unitracker import robot
from unitracker.eval.mujoco_obs import (
    ReferenceMotion,
    StudentObservationBuilder,
    mujoco_state_from_newton,
    newton_state_from_mujoco,
    robot_proprio_state,
)
from unitracker.eval.mujoco_sim import (
    MujocoSimConfig,
    MujocoTracker,
    build_mujoco_model,
    check_clip,
    evaluate_clips,
    format_clip_table,
    format_gap_table,
    gap_table,
)
from unitracker.export.contract import contract_from_env_config
from unitracker.export.onnx import export_policy_onnx, load_policy_onnx
from unitracker.layout import JOINT_COUNT, PROPRIO_SIZE, ROOT_COORD_COUNT, ROOT_DOF_COUNT, ROOT_QUAT

OBS_ATOL = 1e-4
"""Host (float64) vs Warp (float32) observation; the quantities are O(1) to O(10)."""
STATE_ATOL = 1e-4  # [m, rad] after one control step from the same state, MuJoCo CPU vs Newton's MuJoCo-Warp
VEL_ATOL = 1e-3  # [m/s, rad/s]
ENV_COUNT = 2
ACTION_CLIP = 1.0


def _clip(name: str, frame_count: int, seed: int):
    """Arms swinging while the pelvis drifts and turns (the yaw makes the root frames matter)."""
    from unitracker.motion.fk import clip_from_joints

    rng = np.random.default_rng(seed)
    t = np.arange(frame_count) / 50.0
    joint_pos = np.tile([robot.DEFAULT_JOINT_POS.get(j, 0.0) for j in robot.JOINT_NAMES], (frame_count, 1))
    for side in ("left", "right"):
        joint_pos[:, robot.JOINT_NAMES.index(f"{side}_shoulder_pitch_joint")] += 0.4 * np.sin(rng.uniform(1, 3) * t)
    yaw = 0.3 * t
    root_pos = np.stack([0.1 * t, 0.05 * t, robot.DEFAULT_ROOT_HEIGHT + 0.01 * np.sin(t)], axis=1)
    root_quat = np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    return clip_from_joints(name, 50.0, root_pos, root_quat, joint_pos, source="test", licence="test")


@pytest.fixture(scope="module")
def clips():
    return [_clip("turn/0", 40, 0), _clip("turn/1", 40, 1)]


@pytest.fixture(scope="module")
def env(clips, device):
    from unitracker.env import TrackingEnv, teacher_env_config
    from unitracker.eval.sweep import evaluation_config
    from unitracker.motion.library import MotionLibrary

    config = evaluation_config(teacher_env_config(ENV_COUNT), ENV_COUNT, max_frames=40)
    config = dataclasses.replace(config, action=dataclasses.replace(config.action, clip=ACTION_CLIP))
    return TrackingEnv(config, MotionLibrary.from_clips(clips, device=device), device=device)


@pytest.fixture(scope="module")
def contract(env):
    return contract_from_env_config(env.config)


@pytest.fixture(scope="module")
def mujoco_model(contract):
    return build_mujoco_model(contract)


def _env_state(env, e: int) -> tuple[np.ndarray, np.ndarray]:
    return (env.sim.state.joint_q.numpy().reshape(ENV_COUNT, -1)[e],
            env.sim.state.joint_qd.numpy().reshape(ENV_COUNT, -1)[e])


def _load(model, data, env, e: int) -> None:
    """Copy env ``e``'s Newton state into MuJoCo (converted) and run MuJoCo's forward pass."""
    import mujoco

    data.qpos[:], data.qvel[:] = mujoco_state_from_newton(*_env_state(env, e), model.body_ipos[1])
    mujoco.mj_forward(model, data)


def test_host_side_needs_no_warp_and_shares_the_kernel_constants():
    """The deployment path (ONNX policy, observation builder, MuJoCo loop) imports no Warp, Newton or torch; the
    constants it repeats equal the kernels' own."""
    import subprocess
    import sys

    from unitracker.eval import mujoco_obs, mujoco_sim
    from unitracker.kernels import math as kernel_math
    from unitracker.sim import builder

    code = ("import sys, unitracker.eval.mujoco_sim, unitracker.export.onnx; "
            "print(sorted(m for m in ('warp', 'newton', 'torch') if m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout == "[]\n"
    assert mujoco_obs.FRAME_SNAP == kernel_math.FRAME_SNAP
    assert mujoco_obs._SLERP_NLERP_DOT == kernel_math._SLERP_NLERP_DOT
    assert mujoco_sim.GROUND_FRICTION == builder.GROUND_FRICTION


def test_state_conversion_round_trips_and_pelvis_com_matches(env, mujoco_model):
    rng = np.random.default_rng(0)
    quat = rng.normal(size=4)
    joint_q = np.concatenate([[0.1, -0.2, 0.7], quat / np.linalg.norm(quat), rng.normal(size=23)])
    joint_qd = rng.normal(size=29)
    com = mujoco_model.body_ipos[1]
    qpos, qvel = mujoco_state_from_newton(joint_q, joint_qd, com)
    x, y, z, w = joint_q[ROOT_QUAT:ROOT_COORD_COUNT]
    np.testing.assert_allclose(qpos[ROOT_QUAT:ROOT_COORD_COUNT], [w, x, y, z])
    root = slice(0, ROOT_DOF_COUNT)
    assert not np.allclose(qvel[root], joint_qd[root]), "origin vs COM and local vs world frames must differ"
    back_q, back_qd = newton_state_from_mujoco(qpos, qvel, com)
    np.testing.assert_allclose(back_q, joint_q, atol=1e-12)
    np.testing.assert_allclose(back_qd, joint_qd, atol=1e-12)
    np.testing.assert_allclose(env.sim.model.body_com.numpy()[0], com, atol=1e-6)


def test_observation_builder_equals_the_env_student_observation(env, clips, contract, mujoco_model):
    """Same states, reference times, previous actions and history: the same observation, every step.

    Env 0 starts near its clip's end (future frames clamp), env 1 between frames (future frames interpolate);
    actions exceed the clip bound (the history holds the clipped action)."""
    import mujoco

    data = mujoco.MjData(mujoco_model)
    env.reset_envs([0, 1], clip_ids=[0, 1], start_times=[0.7, 0.013])
    builders = [StudentObservationBuilder.for_contract(contract) for _ in range(ENV_COUNT)]
    references = [ReferenceMotion(c) for c in clips]
    offsets = np.arange(1, contract.future_count + 1) / contract.control_rate_hz
    last_action = np.zeros((ENV_COUNT, JOINT_COUNT), np.float32)
    proprio = PROPRIO_SIZE * contract.history_length
    generator = torch.Generator().manual_seed(0)
    for step in range(contract.history_length + 2):  # past the point where the reset fill has left the history
        expected = env.obs["student"].numpy()
        ref_time = env.reference.ref_time.numpy()
        for e in range(ENV_COUNT):
            _load(mujoco_model, data, env, e)
            if step == 0:
                np.testing.assert_allclose(data.xpos[1:], env.robot.body_pos_w.numpy()[e], atol=1e-5)
            quat, joint_pos, joint_vel, ang_vel = robot_proprio_state(data.qpos, data.qvel)
            p = builders[e].proprio(quat, joint_pos, joint_vel, ang_vel, last_action[e])
            builders[e].reset(p) if step == 0 else builders[e].push(p)
            obs = builders[e].observation(quat, references[e].future(ref_time[e] + offsets))
            now = slice(proprio - PROPRIO_SIZE, proprio)
            np.testing.assert_allclose(obs[now], expected[e, now], atol=OBS_ATOL,
                                       err_msg=f"current proprio, env {e}, step {step}")
            np.testing.assert_allclose(obs[proprio:], expected[e, proprio:], atol=OBS_ATOL,
                                       err_msg=f"future frames, env {e}, step {step}")
            np.testing.assert_allclose(obs, expected[e], atol=OBS_ATOL, err_msg=f"history, env {e}, step {step}")
            # The general sampler agrees with the observation's fast one.
            full = references[e].frames(ref_time[e] + offsets)
            np.testing.assert_allclose(builders[e].future(quat, full), obs[proprio:], atol=1e-6)
        actions = 0.8 * torch.randn(ENV_COUNT, 23, generator=generator)
        env.step(actions)
        last_action = np.clip(actions.numpy(), -ACTION_CLIP, ACTION_CLIP)
        if step == 0:
            assert (np.abs(actions.numpy()) > ACTION_CLIP).any()
    assert references[0].done(float(env.reference.ref_time.numpy()[0]))


def test_one_control_step_matches_newton_physics(env, contract, mujoco_model):
    """From the same state with the same PD targets, one control step lands on the same state (contacts present)."""
    import mujoco

    data = mujoco.MjData(mujoco_model)
    env.reset_envs([0, 1], clip_ids=[0, 1])
    generator = torch.Generator().manual_seed(1)
    default, scale = np.array(contract.default_joint_pos), np.array(contract.action_scale)
    contacts = 0
    for _ in range(5):
        _load(mujoco_model, data, env, 0)
        actions = 0.5 * torch.randn(ENV_COUNT, 23, generator=generator)
        env.step(actions)
        data.ctrl[:] = default + scale * np.clip(actions.numpy()[0], -ACTION_CLIP, ACTION_CLIP)
        for _ in range(contract.decimation):
            mujoco.mj_step(mujoco_model, data)
        contacts = max(contacts, data.ncon)
        qpos, qvel = mujoco_state_from_newton(*_env_state(env, 0), mujoco_model.body_ipos[1])
        np.testing.assert_allclose(data.qpos, qpos, atol=STATE_ATOL)
        np.testing.assert_allclose(data.qvel, qvel, atol=VEL_ATOL)
    assert contacts > 0, "the feet must touch the ground for this comparison to mean anything"
    assert not mujoco_model.geom_conaffinity[mujoco_model.geom_bodyid > 0].any(), "no self-collision"


class _RandomPolicy(torch.nn.Module):
    def __init__(self, obs_size: int):
        super().__init__()
        generator = torch.Generator().manual_seed(0)
        self.layer = torch.nn.Linear(obs_size, 23)
        with torch.no_grad():
            self.layer.weight.copy_(0.01 * torch.randn(23, obs_size, generator=generator) / obs_size**0.5)
            self.layer.bias.zero_()

    def forward(self, obs):
        return self.layer(obs)


@pytest.fixture(scope="module")
def onnx_policy(contract, tmp_path_factory):
    path = export_policy_onnx(_RandomPolicy(contract.obs_size), tmp_path_factory.mktemp("s2s") / "p.onnx", contract)
    return load_policy_onnx(path)


def test_loop_plays_a_clip_end_to_end(onnx_policy, clips, tmp_path, monkeypatch):
    [rollout] = evaluate_clips(onnx_policy, clips[:1], config=MujocoSimConfig(early_termination=False))
    m = rollout.metrics
    assert m.frames_tracked == m.frame_count == 40, "without early termination the whole clip is played"
    assert all(np.isfinite([m.mpkpe_mm, m.vel_dist, m.acc_dist])) and m.mpkpe_mm > 0.0
    assert m.success == (m.failure == "")
    assert rollout.step_ms.shape == (39,) and np.all(rollout.step_ms > 0.0)
    table = format_clip_table([rollout])
    assert "turn/0" in table and f"{m.mpkpe_mm:.1f}" in table

    assert (rollout.failure_step is None) == (m.failure == "")

    # A tolerance below any real error fails the first step: early termination stops there, and without it the
    # clip plays on while the failure keeps the step where it was first seen.
    strict = dataclasses.replace(MujocoSimConfig(), keypoint_distance_limit=1e-9)
    stopped = MujocoTracker(onnx_policy, config=strict).run_clip(clips[0])
    assert stopped.metrics.failure == "tracking" and stopped.failure_step == 1
    assert not stopped.metrics.success and stopped.metrics.frames_tracked == 2
    played = MujocoTracker(onnx_policy, config=dataclasses.replace(strict, early_termination=False)).run_clip(clips[0])
    assert played.metrics.failure == "tracking" and played.failure_step == 1 and played.metrics.frames_tracked == 40

    tracker = MujocoTracker(onnx_policy)
    tracker.reset(clips[0])
    assert tracker.keypoint_distance() < 1e-6, "reference state initialisation starts on the reference"
    for _ in range(3):  # the body poses the metrics read are those of the state after the step, not 5 ms before it
        tracker.step()
        np.testing.assert_allclose(tracker.data.xpos[1], tracker.data.qpos[:3], atol=1e-9)
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT in the working directory
    tracker.data.qvel[8] = np.nan  # MuJoCo resets such a state to its default pose, finite, and says so
    tracker.step()
    assert np.isfinite(tracker.data.qvel).all() and tracker.failure() == "nonfinite"


def test_clip_and_rate_errors(onnx_policy, clips, contract):
    renamed = dataclasses.replace(clips[0], joint_names=tuple(reversed(robot.JOINT_NAMES)))
    with pytest.raises(ValueError, match="joints differ from the policy's \\(position 0"):
        check_clip(renamed, contract)
    with pytest.raises(ValueError, match="30 Hz, the policy runs at 50 Hz"):
        MujocoTracker(onnx_policy).reset(dataclasses.replace(clips[0], fps=30.0))
    with pytest.raises(ValueError, match="whole multiple"):
        MujocoTracker(onnx_policy, contract=dataclasses.replace(contract, physics_rate_hz=210.0))


def test_gap_table_against_a_newton_csv(onnx_policy, clips, tmp_path):
    [rollout] = evaluate_clips(onnx_policy, clips[:1])
    m = rollout.metrics
    csv_path = tmp_path / "clips.csv"
    csv_path.write_text("clip,family,frame_count,frames_tracked,success,mpkpe_mm,vel_dist,acc_dist\n"
                        "turn/0,turn,40,40,1,10.000,0.50000,2.00000\nother,turn,40,3,0,1.0,1.0,1.0\n")
    [row] = gap_table([m], csv_path)
    assert row["success_newton"] and row["success_mujoco"] == m.success
    assert row["mpkpe_mm_gap"] == pytest.approx(m.mpkpe_mm - 10.0)
    assert row["acc_dist_gap"] == pytest.approx(m.acc_dist - 2.0)
    assert "turn/0" in format_gap_table([row])
    (tmp_path / "bad.csv").write_text("name,score\nx,1\n")
    with pytest.raises(ValueError, match="not a per-clip CSV"):
        gap_table([m], tmp_path / "bad.csv")


_RENDER_CHILD = """
import sys
try:  # with MUJOCO_GL set, mujoco binds that GL backend at import: a failure here means no such context
    import mujoco  # noqa: F401
except Exception as error:
    print(f"{type(error).__name__}: {error}")
    sys.exit(3)
from unitracker.eval.mujoco_sim import MujocoTracker, RenderUnavailableError, render_clip_video
from unitracker.export.onnx import load_policy_onnx
from unitracker.motion.io import load_clip
try:
    render_clip_video(MujocoTracker(load_policy_onnx(sys.argv[1])), load_clip(sys.argv[2]), sys.argv[3],
                      width=64, height=48)
except RenderUnavailableError as error:
    print(error)
    sys.exit(3)
"""


def test_video_or_a_clear_skip(onnx_policy, clips, tmp_path):
    """An mp4 from MuJoCo's offscreen renderer, in a child process: GL binds when mujoco is imported, so the child
    takes ``MUJOCO_GL=egl`` unless the caller set a backend; no GL context or no imageio skips, with the reason."""
    import os
    import subprocess
    import sys

    from unitracker.motion.io import save_clip

    short = clips[0].head(12)
    clip_path = save_clip(short, tmp_path / "short.npz")
    out = tmp_path / "clip.mp4"
    env = os.environ | {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    result = subprocess.run([sys.executable, "-c", _RENDER_CHILD, str(onnx_policy.path), str(clip_path), str(out)],
                            env=env, capture_output=True, text=True, timeout=600)
    if result.returncode == 3:
        pytest.skip(f"no video here (MUJOCO_GL={env['MUJOCO_GL']}): {result.stdout.strip()[-300:]}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert out.stat().st_size > 0
    import imageio.v3 as iio

    assert sum(1 for _ in iio.imiter(out)) == 6, "25 fps of a 50 Hz clip: every other control step of 12"


def test_video_camera_shows_the_ghost_beside_the_robot_and_both_in_view(mujoco_model):
    """The video's ghost stands to the robot's right in the picture, and the camera keeps both in view as they part
    (checked by projecting their roots through the camera MuJoCo builds, no GL context needed)."""
    import mujoco

    from unitracker.eval.mujoco_sim import frame_both, ghost_offset_w

    data = mujoco.MjData(mujoco_model)
    mujoco.mj_forward(mujoco_model, data)
    half_height = np.tan(np.radians(mujoco_model.vis.global_.fovy) / 2)
    camera = mujoco.MjvCamera()
    for walked in (0.0, 2.0, 6.0):  # the reference walks on along +x, the robot stays
        robot_root = np.array([0.0, 0.0, 0.78])
        ghost_root = robot_root + np.array([walked, 0.0, 0.0]) + ghost_offset_w(0.9)
        frame_both(camera, robot_root, ghost_root)
        scene = mujoco.MjvScene(mujoco_model, maxgeom=100)
        mujoco.mjv_updateScene(mujoco_model, data, mujoco.MjvOption(), None, camera, mujoco.mjtCatBit.mjCAT_ALL,
                               scene)
        eye, forward, up = (np.array(getattr(scene.camera[0], k)) for k in ("pos", "forward", "up"))
        right = np.cross(forward, up)

        def image_xy(point):
            v = point - eye
            return np.array([v @ right, v @ up]) / (v @ forward)  # tangent of the angle off the view axis

        robot_xy, ghost_xy = image_xy(robot_root), image_xy(ghost_root)
        for xy in (robot_xy, ghost_xy):
            assert abs(xy[0]) < half_height * 4 / 3 and abs(xy[1]) < half_height, (walked, xy)
        if walked == 0.0:
            assert ghost_xy[0] - robot_xy[0] > 0.3 and abs(ghost_xy[1] - robot_xy[1]) < 0.05, "beside, to the right"
    np.testing.assert_allclose(np.linalg.norm(ghost_offset_w(0.9)), 0.9)
    assert ghost_offset_w(0.9)[2] == 0.0 and not ghost_offset_w(0.0).any()


def test_export_and_sim2sim_scripts_run(clips, tmp_path):
    """``train/export.py`` then ``train/sim2sim.py`` on a motion file, with a gap table: exit 0, JSON last line."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from unitracker.motion.io import save_clip

    root = Path(__file__).resolve().parents[2]
    motion = save_clip(clips[0], tmp_path / "turn.npz")
    policy = tmp_path / "policy.onnx"
    subprocess.run([sys.executable, str(root / "train/export.py"), "--random-hidden", "16", "--out", str(policy),
                    "--check-count", "8"], check=True, capture_output=True, cwd=tmp_path, timeout=120)
    newton_csv = tmp_path / "newton.csv"
    newton_csv.write_text("clip,family,frame_count,frames_tracked,success,mpkpe_mm,vel_dist,acc_dist\n"
                          "turn/0,turn,40,40,1,10.0,0.5,2.0\n")
    run = subprocess.run([sys.executable, str(root / "train/sim2sim.py"), "--onnx", str(policy), "--split", "none",
                          "--motions", str(motion), "--newton-csv", str(newton_csv), "--out-dir",
                          str(tmp_path / "out")],
                         check=True, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary["clips"] == 1 and summary["mpkpe_mm"] > 0.0 and summary["step_ms"]["mean"] > 0.0
    assert "gap = MuJoCo - Newton" in run.stdout
    assert (tmp_path / "out" / "clips.csv").read_text().splitlines()[1].startswith("turn/0,")


def test_reference_ghost_is_added_to_the_scene_without_a_gl_context(mujoco_model):
    """The video's ghost: a sphere per reference body and a bone to each parent, appended to MuJoCo's scene (a CPU
    structure, so no GL context is needed to check it)."""
    import mujoco

    from unitracker.eval.mujoco_sim import add_reference_ghost

    data = mujoco.MjData(mujoco_model)
    mujoco.mj_forward(mujoco_model, data)
    scene = mujoco.MjvScene(mujoco_model, maxgeom=2000)
    mujoco.mjv_updateScene(mujoco_model, data, mujoco.MjvOption(), None, mujoco.MjvCamera(),
                           mujoco.mjtCatBit.mjCAT_ALL, scene)
    before = scene.ngeom
    reference = data.xpos[1:] + np.array([0.5, 0.0, 0.0])
    added = add_reference_ghost(scene, mujoco_model, reference)
    spheres = [scene.geoms[i] for i in range(before, before + len(reference))]
    bones = [scene.geoms[i] for i in range(before + len(reference), scene.ngeom)]
    assert added == scene.ngeom - before and len(reference) == len(robot.BODY_NAMES)
    np.testing.assert_allclose([g.pos for g in spheres], reference, atol=1e-6)
    assert all(g.type == mujoco.mjtGeom.mjGEOM_SPHERE and g.rgba[3] < 1.0 for g in spheres)
    assert 20 <= len(bones) < len(reference) and all(g.type == mujoco.mjtGeom.mjGEOM_CAPSULE for g in bones)
    parents = mujoco_model.body_parentid[1:] - 1
    midpoints = np.array([(reference[c] + reference[p]) / 2 for c, p in enumerate(parents) if p >= 0])
    assert all(np.linalg.norm(midpoints - g.pos, axis=-1).min() < 1e-5 for g in bones), "each bone joins two bodies"
    full = mujoco.MjvScene(mujoco_model, maxgeom=5)
    assert add_reference_ghost(full, mujoco_model, reference) == 5 and full.ngeom == 5
