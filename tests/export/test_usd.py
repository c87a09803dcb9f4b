"""USD rollouts: structure, one time sample per frame, exact poses, a single mesh prototype, atomic writes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from unitracker import robot
from unitracker.asset import G1_USD_PATH
from unitracker.export import GHOST_OPACITY, RolloutGeometry, RolloutWriter, write_clip_usd
from unitracker.motion.clip import MotionClip

POS_ATOL = 1e-5  # [m]
ROT_ATOL = 1e-5  # quaternion components, up to sign
BODY_COUNT = len(robot.BODY_NAMES)


def _random_body_q(rng: np.random.Generator, robot_count: int) -> np.ndarray:
    """Random poses [robot_count, 30, 7]: positions within 2 m, unit quaternions (x, y, z, w) of any rotation."""
    q = np.empty((robot_count, BODY_COUNT, 7))
    q[..., :3] = rng.uniform(-2.0, 2.0, size=(robot_count, BODY_COUNT, 3))
    quat = rng.normal(size=(robot_count, BODY_COUNT, 4))
    q[..., 3:] = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    return q.astype(np.float32)


def _rotate(quat_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate ``v`` by the unit quaternion (x, y, z, w): v + 2w (u × v) + 2 u × (u × v)."""
    u, w = quat_xyzw[:3], quat_xyzw[3]
    return v + 2.0 * w * np.cross(u, v) + 2.0 * np.cross(u, np.cross(u, v))


def _asset_visual_mesh_count() -> int:
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(G1_USD_PATH))
    return sum(1 for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName().startswith("visual_"))


def _mesh_specs_with_points(layer) -> int:
    """Mesh prim specs authored in ``layer`` that carry points (the stored copies of the geometry)."""
    found = []

    def visit(path):
        if path.IsPrimPath():
            spec = layer.GetPrimAtPath(path)
            if spec.typeName == "Mesh" and "points" in spec.attributes:
                found.append(path)

    layer.Traverse(layer.pseudoRoot.path, visit)
    return len(found)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two robots with ghosts over 6 frames, written as binary crate; returns (path, robot poses, ref poses)."""
    rng = np.random.default_rng(7)
    path = tmp_path_factory.mktemp("rollout") / "rollout.usdc"
    robot_q = np.stack([_random_body_q(rng, 2) for _ in range(6)])  # [T, 2, 30, 7]
    ref_q = np.stack([_random_body_q(rng, 2) for _ in range(6)])
    # A known rotation: 90 degrees about world z on robot 1's pelvis at frame 3, x -> y.
    robot_q[3, 1, 0, 3:] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    with RolloutWriter(path, robot_count=2, fps=50.0, spacing=2.0) as writer:
        for k in range(robot_q.shape[0]):
            writer.add_frame(robot_q[k], ref_q[k])
    return path, robot_q, ref_q


def test_stage_metadata_and_layout(recorded):
    """Open the file: Z up, meters, 50 time codes per second, time codes 0..T-1, an env prim per robot."""
    from pxr import Usd, UsdGeom

    path, robot_q, _ = recorded
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 50.0
    assert stage.GetFramesPerSecond() == 50.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, robot_q.shape[0] - 1.0)
    assert stage.GetDefaultPrim().GetPath() == "/rollout"
    for label in ("env_0", "env_1"):
        for kind in ("robot", "ghost"):
            assert [p.GetName() for p in stage.GetPrimAtPath(f"/rollout/{label}/{kind}").GetChildren()] == list(
                robot.BODY_NAMES
            )


def test_one_time_sample_per_frame_on_every_body(recorded):
    """Every body Xform of every robot and ghost has exactly one translate and one orient sample per frame."""
    from pxr import Usd

    path, robot_q, _ = recorded
    stage = Usd.Stage.Open(str(path))
    expected = [float(k) for k in range(robot_q.shape[0])]
    checked = 0
    for label in ("env_0", "env_1"):
        for kind in ("robot", "ghost"):
            for body in robot.BODY_NAMES:
                prim = stage.GetPrimAtPath(f"/rollout/{label}/{kind}/{body}")
                assert prim.GetAttribute("xformOp:translate").GetTimeSamples() == expected
                assert prim.GetAttribute("xformOp:orient").GetTimeSamples() == expected
                checked += 1
    assert checked == 2 * 2 * BODY_COUNT


def test_poses_read_back_equal_poses_written(recorded):
    """At every frame the authored translate and orient equal the input pose (xyzw -> Gf.Quatf(w, x, y, z))."""
    from pxr import Usd

    path, robot_q, ref_q = recorded
    stage = Usd.Stage.Open(str(path))
    for kind, body_q in (("robot", robot_q), ("ghost", ref_q)):
        for i in range(2):
            for b, body in enumerate(robot.BODY_NAMES):
                prim = stage.GetPrimAtPath(f"/rollout/env_{i}/{kind}/{body}")
                for k in range(body_q.shape[0]):
                    pos = np.array(prim.GetAttribute("xformOp:translate").Get(k))
                    quat = prim.GetAttribute("xformOp:orient").Get(k)
                    xyzw = np.array([*quat.GetImaginary(), quat.GetReal()])
                    expected = body_q[k, i, b, 3:]
                    np.testing.assert_allclose(pos, body_q[k, i, b, :3], atol=POS_ATOL)
                    sign = 1.0 if np.dot(xyzw, expected) >= 0.0 else -1.0
                    np.testing.assert_allclose(sign * xyzw, expected, atol=ROT_ATOL)


def test_composed_transform_rotates_like_the_xyzw_quaternion(recorded):
    """Transform points by the composed local matrix: equals p + R(q) v for q in (x, y, z, w), incl. 90° about z."""
    from pxr import Gf, Usd, UsdGeom

    path, robot_q, _ = recorded
    stage = Usd.Stage.Open(str(path))
    pelvis = UsdGeom.Xformable(stage.GetPrimAtPath("/rollout/env_1/robot/pelvis"))
    x_axis = Gf.Vec3d(1.0, 0.0, 0.0)
    moved = np.array(pelvis.GetLocalTransformation(3).Transform(x_axis))
    np.testing.assert_allclose(moved - robot_q[3, 1, 0, :3], [0.0, 1.0, 0.0], atol=POS_ATOL)
    body = UsdGeom.Xformable(stage.GetPrimAtPath("/rollout/env_1/robot/torso_link"))
    b = robot.BODY_NAMES.index("torso_link")
    v = np.array([0.3, -0.2, 0.5])
    for k in range(robot_q.shape[0]):
        world = np.array(body.ComputeLocalToWorldTransform(k).Transform(Gf.Vec3d(*v)))
        expected = robot_q[k, 1, b, :3] + _rotate(robot_q[k, 1, b, 3:].astype(np.float64), v)
        np.testing.assert_allclose(world - [0.0, 2.0, 0.0], expected, atol=POS_ATOL)  # env 1 displayed at y = 2 m


def test_mesh_prototype_stored_once(recorded, tmp_path):
    """The file stores each visual mesh once, whatever the robot count; instances compose one per robot and ghost."""
    from pxr import Sdf, Usd, UsdGeom

    path, robot_q, ref_q = recorded
    mesh_count = _asset_visual_mesh_count()
    assert mesh_count >= BODY_COUNT
    assert _mesh_specs_with_points(Sdf.Layer.FindOrOpen(str(path))) == mesh_count
    bigger = tmp_path / "five.usda"
    with RolloutWriter(bigger, robot_count=5) as writer:
        writer.add_frame(np.repeat(robot_q[0, :1], 5, axis=0), np.repeat(ref_q[0, :1], 5, axis=0))
    assert _mesh_specs_with_points(Sdf.Layer.FindOrOpen(str(bigger))) == mesh_count
    stage = Usd.Stage.Open(str(bigger))
    composed = [p for p in Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies()) if p.IsA(UsdGeom.Mesh)]
    assert len(composed) == 5 * 2 * mesh_count
    assert all(p.IsInstanceProxy() for p in composed)
    assert all(len(UsdGeom.Mesh(p).GetPointsAttr().Get()) > 0 for p in composed)


def test_ghost_is_tinted_and_translucent(recorded):
    """Ghost meshes carry displayOpacity 0.35 and the tint; robot meshes keep the asset colour and no opacity."""
    from pxr import Usd, UsdGeom, UsdShade

    path, _, _ = recorded
    stage = Usd.Stage.Open(str(path))
    source = Usd.Stage.Open(str(G1_USD_PATH))
    asset_color = UsdGeom.Mesh(source.GetPrimAtPath("/g1/torso_link/visual_torso_link")).GetDisplayColorAttr().Get()
    ghost = UsdGeom.Mesh(stage.GetPrimAtPath("/rollout/env_0/ghost/torso_link/visual_torso_link"))
    solid = UsdGeom.Mesh(stage.GetPrimAtPath("/rollout/env_0/robot/torso_link/visual_torso_link"))
    assert list(ghost.GetDisplayOpacityAttr().Get()) == pytest.approx([GHOST_OPACITY])
    assert ghost.GetDisplayColorAttr().Get() != asset_color
    assert solid.GetDisplayColorAttr().Get() == asset_color
    assert not solid.GetDisplayOpacityAttr().HasAuthoredValue()
    material, _ = UsdShade.MaterialBindingAPI(ghost.GetPrim()).ComputeBoundMaterial()
    opacity = UsdShade.Shader(stage.GetPrimAtPath(f"{material.GetPath()}/surface")).GetInput("opacity").Get()
    assert opacity == pytest.approx(GHOST_OPACITY)


def test_fps_sets_time_codes_per_second(tmp_path):
    """A 30 Hz writer: timeCodesPerSecond and framesPerSecond are 30; no ghost prims when ghost=False."""
    from pxr import Usd

    path = tmp_path / "thirty.usda"
    rng = np.random.default_rng(1)
    with RolloutWriter(path, robot_count=1, fps=30.0, ghost=False, ground=False) as writer:
        for _ in range(3):
            writer.add_frame(_random_body_q(rng, 1))
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 30.0
    assert stage.GetFramesPerSecond() == 30.0
    assert stage.GetEndTimeCode() == 2.0
    assert not stage.GetPrimAtPath("/rollout/env_0/ghost").IsValid()
    assert not stage.GetPrimAtPath("/rollout/ground").IsValid()


def test_existing_file_is_replaced_only_at_close(tmp_path):
    """An existing file stays byte-identical while frames are added and after an aborted block; close replaces it."""
    from pxr import Usd

    path = tmp_path / "rollout.usd"
    path.write_bytes(b"previous contents")
    rng = np.random.default_rng(2)
    writer = RolloutWriter(path, robot_count=1)
    writer.add_frame(_random_body_q(rng, 1), _random_body_q(rng, 1))
    assert path.read_bytes() == b"previous contents"
    with pytest.raises(RuntimeError, match="stop"):
        with RolloutWriter(path, robot_count=1) as failing:
            failing.add_frame(_random_body_q(rng, 1), _random_body_q(rng, 1))
            raise RuntimeError("stop")
    assert path.read_bytes() == b"previous contents"
    writer.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rollout.usd"]  # no temporary file left behind
    assert Usd.Stage.Open(str(path)).GetPrimAtPath("/rollout/env_0/robot/pelvis").IsValid()
    with pytest.raises(RuntimeError, match="closed"):
        writer.add_frame(_random_body_q(rng, 1), _random_body_q(rng, 1))


def test_bad_frames_are_rejected(tmp_path):
    """Wrong shape, non-finite values, a missing or unexpected reference: ValueError; nothing is written."""
    rng = np.random.default_rng(3)
    writer = RolloutWriter(tmp_path / "bad.usda", robot_count=2)
    good = _random_body_q(rng, 2)
    with pytest.raises(ValueError, match="shape"):
        writer.add_frame(good[:1], good[:1])
    broken = good.copy()
    broken[1, 4, 2] = np.nan
    with pytest.raises(ValueError, match="env_1"):
        writer.add_frame(good, broken)
    with pytest.raises(ValueError, match="ref_body_q is required"):
        writer.add_frame(good)
    assert writer.frame_count == 0
    with pytest.raises(ValueError, match="no frames"):
        writer.close()
    with pytest.raises(ValueError, match="ghost=False"):
        RolloutWriter(tmp_path / "solid.usda", robot_count=2, ghost=False).add_frame(good, good)
    with pytest.raises(ValueError, match="extensions"):
        RolloutWriter(tmp_path / "rollout.obj", robot_count=1)
    assert list(tmp_path.iterdir()) == []


def test_collision_geometry_draws_renderable_primitives(tmp_path):
    """geometry=COLLISION: the asset's spheres and capsules, default purpose, and no meshes."""
    from pxr import Usd, UsdGeom

    path = tmp_path / "collision.usda"
    rng = np.random.default_rng(4)
    with RolloutWriter(path, robot_count=1, geometry=RolloutGeometry.COLLISION) as writer:
        writer.add_frame(_random_body_q(rng, 1), _random_body_q(rng, 1))
    source = Usd.Stage.Open(str(G1_USD_PATH))
    asset_shapes = [p for p in source.Traverse() if p.GetTypeName() in ("Sphere", "Capsule")]
    stage = Usd.Stage.Open(str(path))
    shapes = [
        p
        for p in Usd.PrimRange(stage.GetPrimAtPath("/rollout/env_0/robot"), Usd.TraverseInstanceProxies())
        if p.GetTypeName() in ("Sphere", "Capsule")
    ]
    assert len(shapes) == len(asset_shapes)
    assert all(UsdGeom.Imageable(p).ComputePurpose() == UsdGeom.Tokens.default_ for p in shapes)
    knee = stage.GetPrimAtPath("/rollout/env_0/robot/left_knee_link/left_shin_collision")
    assert knee.GetAttribute("radius").Get() == source.GetPrimAtPath(
        "/g1/left_knee_link/left_shin_collision"
    ).GetAttribute("radius").Get()
    assert not any(p.IsA(UsdGeom.Mesh) for p in Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies()))


def _clip(name: str, frame_count: int, rng: np.random.Generator) -> MotionClip:
    body_q = np.stack([_random_body_q(rng, 1)[0] for _ in range(frame_count)]).astype(np.float64)
    zeros29, zeros_b = np.zeros((frame_count, 29)), np.zeros((frame_count, BODY_COUNT, 3))
    return MotionClip(
        name=name,
        fps=50.0,
        joint_pos=zeros29,
        joint_vel=zeros29,
        body_pos_w=body_q[..., :3],
        body_quat_w=body_q[..., 3:],
        body_lin_vel_w=zeros_b,
        body_ang_vel_w=zeros_b,
    )


def test_write_clip_usd_holds_the_last_frame_of_shorter_clips(tmp_path):
    """Two clips of 4 and 2 frames: prims named after the clips, 4 samples each, the short clip holds its end pose."""
    from pxr import Usd

    rng = np.random.default_rng(5)
    clips = [_clip("squat-01", 4, rng), _clip("bow_02", 2, rng)]
    path = write_clip_usd(tmp_path / "clips.usda", clips)
    stage = Usd.Stage.Open(str(path))
    assert stage.GetEndTimeCode() == 3.0
    assert not stage.GetPrimAtPath("/rollout/squat_01/ghost").IsValid()
    hand = stage.GetPrimAtPath("/rollout/bow_02/robot/left_wrist_yaw_link")
    b = robot.BODY_NAMES.index("left_wrist_yaw_link")
    assert hand.GetAttribute("xformOp:translate").GetTimeSamples() == [0.0, 1.0, 2.0, 3.0]
    np.testing.assert_allclose(hand.GetAttribute("xformOp:translate").Get(3), clips[1].body_pos_w[1, b], atol=POS_ATOL)
    root = stage.GetPrimAtPath("/rollout/squat_01/robot/pelvis")
    np.testing.assert_allclose(root.GetAttribute("xformOp:translate").Get(2), clips[0].body_pos_w[2, 0], atol=POS_ATOL)
    with pytest.raises(ValueError, match="frame rates"):
        write_clip_usd(tmp_path / "mixed.usda", [clips[0], dataclasses.replace(clips[1], fps=30.0)])
