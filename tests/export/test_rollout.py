"""Recording a running env into USD: one time sample per frame, robot poses as simulated."""

from __future__ import annotations

import numpy as np

from unitracker.env import TrackingEnv, teacher_env_config
from unitracker.eval.sweep import evaluation_config, reference_replay_policy, sweep
from unitracker.export.rollout import EnvRecorder
from unitracker.motion.library import MotionLibrary

POSE_TOLERANCE = 1e-5


def test_recorded_rollout_has_one_sample_per_frame(env_clips, device, tmp_path):
    """Play 2 clips with PD replay while recording: every body has one sample per played frame, poses as simulated."""
    from pxr import Usd, UsdGeom

    clips = env_clips[:2]
    library = MotionLibrary.from_clips(clips, device=device)
    env = TrackingEnv(evaluation_config(teacher_env_config(2, gain_scale=10.0), 2, max_frames=200), library,
                      device=device)
    recorder = EnvRecorder(tmp_path / "rollout.usda", 2, list(library.clip_names))
    metrics = sweep(env, [0, 1], reference_replay_policy(env), on_step=recorder)
    last_body_q = env.sim.state.body_q.numpy().reshape(2, -1, 7)
    path, frames = recorder.close()
    assert frames == max(m.frames_tracked for m in metrics)
    stage = Usd.Stage.Open(str(path))
    xforms = [p for p in stage.Traverse() if p.IsA(UsdGeom.Xformable) and p.GetName() == "pelvis"]
    assert len(xforms) == 4  # 2 robots + 2 ghosts
    for prim in xforms:
        ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
        assert all(len(op.GetTimeSamples()) == frames for op in ops if op.GetOpName().endswith(("translate", "orient")))
    robot_pelvis = [p for p in xforms if "ghost" not in str(p.GetPath()).lower()][0]
    translate = [op for op in UsdGeom.Xformable(robot_pelvis).GetOrderedXformOps()
                 if op.GetOpType() == UsdGeom.XformOp.TypeTranslate][0]
    final = np.array(translate.Get(frames - 1))
    assert np.min(np.abs(last_body_q[:, 0, :3] - final).max(axis=1)) < POSE_TOLERANCE
