"""USD rollouts: simulated G1s and their reference motions ("ghosts") as one animated stage.

The file opens in any USD viewer (usdview, Omniverse, Blender). Layout of the stage::

    /rollout                          default prim; up axis Z, meters, timeCodesPerSecond = framesPerSecond = fps
        looks/                        UsdPreviewSurface materials (robot colours, ghost tint)
        ground                        a thin Cube under all robots (optional)
        <label>                       one Xform per recorded env, translated by its display offset (static)
            robot/<body_name>         30 Xforms, time-sampled xformOp:translate (float3) + xformOp:orient (quatf)
            ghost/<body_name>         the same for the reference motion (optional)
    class /prototypes                 the robot's look, stored once
        robot/<body_name>/<part>      visual meshes (or collision spheres/capsules) copied from the asset
        ghost/<body_name>             references robot/<body_name> and overrides colour, opacity and material

Every body Xform references its prototype and is instanceable, so the file grows with the frame count, not with
meshes × robots. Frame ``k`` is time code ``k``. The recorded body poses are the simulator's link-frame poses in
world frame, unchanged; the env offsets sit on the parent Xform and only spread the robots out for display.

Frames are buffered as float32 NumPy arrays (4 robots with ghosts × 1000 frames: 6.7 MB) and authored when the
writer is closed, into a temporary file next to the target that then replaces it, so an existing file is only
ever replaced by a complete one. While closing, the USD layer holds every sample in memory (about 110 MB for
4 robots with ghosts × 1000 frames); the binary file is about 11 MB for that rollout, text (``.usda``) about 4×.
"""

from __future__ import annotations

import enum
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.asset import G1_USD_PATH
from unitracker.fileio import atomic_path
from unitracker.motion.clip import MotionClip

__all__ = ["GHOST_COLOR", "GHOST_OPACITY", "RolloutGeometry", "RolloutWriter", "write_clip_usd"]

GHOST_COLOR = (0.3, 0.65, 1.0)
"""Default ghost tint (linear RGB)."""
GHOST_OPACITY = 0.35
"""Default ghost opacity."""

_COLLISION_COLOR = (0.85, 0.5, 0.2)
"""Colour of collision spheres and capsules (the asset gives them none)."""
_GROUND_COLOR = (0.45, 0.45, 0.45)
_GROUND_MARGIN = 1.0  # [m] around the recorded body positions
_GROUND_THICKNESS = 0.02  # [m]
_SUFFIXES = (".usd", ".usda", ".usdc")
_POSE_WIDTH = 7  # position (3) + quaternion (x, y, z, w)


class RolloutGeometry(enum.Enum):
    """What is drawn for each body."""

    VISUAL = "visual"
    """The asset's visual meshes (``visual_*`` Mesh prims)."""
    COLLISION = "collision"
    """The asset's collision spheres and capsules, made renderable (they are ``guide`` purpose in the asset)."""


class RolloutWriter:
    """Records robots and their reference ghosts, frame by frame, into one USD file.

    Usage::

        with RolloutWriter("rollout.usdc", robot_count=4) as writer:
            for _ in range(250):
                env.step(...)
                writer.add_frame(body_q[env_ids], ref_body_q[env_ids])
        # the file is written when the block ends; an exception inside it leaves any existing file untouched

    Args:
        path: Output file; ``.usd`` and ``.usdc`` write binary crate files, ``.usda`` text.
        robot_count: Number of recorded envs.
        fps: Frame rate [Hz]: one frame per time code, ``timeCodesPerSecond = fps``.
        spacing: Display distance [m] between neighbouring envs, along world +y (env ``i`` sits at
            ``(0, i * spacing, 0)``); it offsets the parent Xform only, never the recorded poses.
        ghost: Also draw each env's reference motion as a translucent ghost (then ``add_frame`` needs ``ref_body_q``).
        geometry: Visual meshes or collision primitives.
        labels: Prim names of the envs (e.g. ``env_17`` or clip names), made valid USD identifiers and unique;
            ``env_<i>`` by default.
        ghost_color: Ghost tint (linear RGB in [0, 1]).
        ghost_opacity: Ghost opacity in (0, 1].
        ground: Add a thin ground box under the recorded motion.
        asset_path: The G1 USD whose bodies' parts are copied into the prototypes.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        robot_count: int,
        fps: float = 50.0,
        spacing: float = 1.5,
        ghost: bool = True,
        geometry: RolloutGeometry = RolloutGeometry.VISUAL,
        labels: Sequence[str] | None = None,
        ghost_color: tuple[float, float, float] = GHOST_COLOR,
        ghost_opacity: float = GHOST_OPACITY,
        ground: bool = True,
        asset_path: str | os.PathLike = G1_USD_PATH,
    ) -> None:
        self.path = Path(path)
        """Output file."""
        if self.path.suffix not in _SUFFIXES:
            raise ValueError(f"{self.path}: USD rollouts need one of the extensions {_SUFFIXES}")
        if robot_count < 1:
            raise ValueError(f"robot_count must be at least 1, got {robot_count}")
        if not fps > 0.0:
            raise ValueError(f"fps must be positive, got {fps}")
        if not np.isfinite(spacing):
            raise ValueError(f"spacing must be finite, got {spacing}")
        if not 0.0 < ghost_opacity <= 1.0:
            raise ValueError(f"ghost_opacity must lie in (0, 1], got {ghost_opacity}")
        if labels is not None and len(labels) != robot_count:
            raise ValueError(f"{len(labels)} labels for {robot_count} robots")
        self.robot_count = int(robot_count)
        """Number of recorded envs."""
        self.fps = float(fps)
        """Frame rate [Hz]."""
        self.ghost = bool(ghost)
        """Whether reference ghosts are drawn."""
        self.geometry = RolloutGeometry(geometry)
        """What is drawn for each body."""
        self.labels: tuple[str, ...] = _unique_identifiers(labels or [f"env_{i}" for i in range(robot_count)])
        """Prim names of the envs under ``/rollout``."""
        self.display_offsets = np.zeros((robot_count, 3), dtype=np.float64)
        """Display offset [m] of each env, shape [robot_count, 3], world frame."""
        self.display_offsets[:, 1] = np.arange(robot_count) * float(spacing)
        self._ghost_color = tuple(float(c) for c in ghost_color)
        self._ghost_opacity = float(ghost_opacity)
        self._ground = bool(ground)
        self._asset_path = Path(asset_path)
        if not self._asset_path.is_file():
            raise FileNotFoundError(f"{self._asset_path}: G1 asset not found")
        self._robot_frames: list[np.ndarray] = []
        self._ref_frames: list[np.ndarray] = []
        self._closed = False

    @property
    def frame_count(self) -> int:
        """Number of frames added so far."""
        return len(self._robot_frames)

    def add_frame(self, robot_body_q: np.ndarray, ref_body_q: np.ndarray | None = None) -> None:
        """Append one frame.

        Args:
            robot_body_q: Simulated link poses, shape [robot_count, 30, 7]: position [m] then quaternion
                (x, y, z, w), world frame, link frames, :data:`unitracker.robot.BODY_NAMES` order (Newton's
                ``state.body_q`` of the recorded envs, reshaped).
            ref_body_q: Reference link poses in the same layout; required when the writer draws ghosts, and
                must be ``None`` when it does not.

        Raises:
            ValueError: on a wrong shape, a non-finite value (naming the frame and the robot), or a missing or
                unexpected ``ref_body_q``.
        """
        self._check_open()
        frame = self.frame_count
        self._robot_frames.append(self._checked(robot_body_q, "robot_body_q", frame))
        if self.ghost:
            if ref_body_q is None:
                self._robot_frames.pop()
                raise ValueError(f"frame {frame}: this writer draws ghosts, so ref_body_q is required")
            try:
                self._ref_frames.append(self._checked(ref_body_q, "ref_body_q", frame))
            except ValueError:
                self._robot_frames.pop()
                raise
        elif ref_body_q is not None:
            self._robot_frames.pop()
            raise ValueError(f"frame {frame}: ref_body_q given to a writer created with ghost=False")

    def close(self) -> Path:
        """Author every buffered frame and write the file (temporary name, then an atomic rename).

        Returns:
            The written path.

        Raises:
            ValueError: when no frame was added (nothing is written then).
        """
        self._check_open()
        if not self._robot_frames:
            raise ValueError(f"{self.path}: no frames were added; nothing written")
        self._closed = True
        robot_q = np.stack(self._robot_frames)
        ref_q = np.stack(self._ref_frames) if self.ghost else None
        self._robot_frames, self._ref_frames = [], []
        layer = self._author(robot_q, ref_q)
        with atomic_path(self.path) as temp:
            if not layer.Export(str(temp)):
                raise OSError(f"{temp}: USD export failed")
        return self.path

    def abort(self) -> None:
        """Drop the buffered frames without writing anything."""
        self._closed = True
        self._robot_frames, self._ref_frames = [], []

    def __enter__(self) -> RolloutWriter:
        return self

    def __exit__(self, exc_type, exc, traceback) -> None:
        if self._closed:
            return
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{self.path}: the writer is closed")

    def _checked(self, body_q: np.ndarray, name: str, frame: int) -> np.ndarray:
        """A float32 copy of ``body_q`` after checking its shape and finiteness."""
        body_q = np.asarray(body_q)
        shape = (self.robot_count, len(robot.BODY_NAMES), _POSE_WIDTH)
        if body_q.shape != shape:
            raise ValueError(f"frame {frame}: {name} has shape {body_q.shape}, expected {shape}")
        body_q = body_q.astype(np.float32, copy=True)
        bad = ~np.isfinite(body_q).all(axis=(1, 2))
        if bad.any():
            labels = [self.labels[i] for i in np.flatnonzero(bad)]
            raise ValueError(f"frame {frame}: {name} is not finite for {labels}")
        return body_q

    def _author(self, robot_q: np.ndarray, ref_q: np.ndarray | None):
        """The rollout as an anonymous Sdf layer: stage metadata, looks, prototypes, envs and time samples."""
        from pxr import Sdf, Usd, UsdGeom

        frame_count = robot_q.shape[0]
        layer = Sdf.Layer.CreateAnonymous(f"rollout{self.path.suffix}")
        stage = Usd.Stage.Open(layer)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(self.fps)
        stage.SetFramesPerSecond(self.fps)
        stage.SetStartTimeCode(0.0)
        stage.SetEndTimeCode(float(frame_count - 1))
        layer.comment = f"G1 rollout written by unitracker.export.usd: {frame_count} frames at {self.fps:g} Hz"
        root = UsdGeom.Xform.Define(stage, "/rollout")
        stage.SetDefaultPrim(root.GetPrim())
        UsdGeom.Scope.Define(stage, "/rollout/looks")

        kinds = ["robot", "ghost"] if self.ghost else ["robot"]
        self._define_prototypes(stage, kinds)
        if self._ground:
            positions = [robot_q[..., :3]] + ([ref_q[..., :3]] if ref_q is not None else [])
            self._define_ground(stage, positions)

        samples = []  # (translate path, orient path, poses [T, 7])
        for i, label in enumerate(self.labels):
            env = UsdGeom.Xform.Define(stage, f"/rollout/{label}")
            env.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(_vec3d(self.display_offsets[i]))
            for kind, body_q in zip(kinds, (robot_q, ref_q)):
                UsdGeom.Xform.Define(stage, f"/rollout/{label}/{kind}")
                for b, body in enumerate(robot.BODY_NAMES):
                    xform = UsdGeom.Xform.Define(stage, f"/rollout/{label}/{kind}/{body}")
                    xform.GetPrim().GetReferences().AddInternalReference(f"/prototypes/{kind}/{body}")
                    xform.GetPrim().SetInstanceable(True)
                    translate = xform.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat).GetAttr().GetPath()
                    orient = xform.AddOrientOp(UsdGeom.XformOp.PrecisionFloat).GetAttr().GetPath()
                    samples.append((translate, orient, body_q[:, i, b]))
        del stage  # time samples go straight into the layer: no composed stage to notify
        _author_pose_samples(layer, samples)
        return layer

    def _define_prototypes(self, stage, kinds: list[str]) -> None:
        """Copy each body's parts from the asset into ``/prototypes/robot``; derive ``/prototypes/ghost`` by
        reference."""
        from pxr import Gf, Usd, UsdGeom, UsdShade

        source = Usd.Stage.Open(str(self._asset_path), Usd.Stage.LoadAll)
        stage.CreateClassPrim("/prototypes")
        UsdGeom.Scope.Define(stage, "/prototypes/robot")
        materials: dict[tuple[float, ...], object] = {}
        parts: dict[str, list[str]] = {}
        for body in robot.BODY_NAMES:
            body_prim = source.GetPrimAtPath(f"/g1/{body}")
            if not body_prim.IsValid():
                raise ValueError(f"{self._asset_path}: body /g1/{body} not found")
            UsdGeom.Xform.Define(stage, f"/prototypes/robot/{body}")
            parts[body] = []
            for child in body_prim.GetChildren():
                path = f"/prototypes/robot/{body}/{child.GetName()}"
                color = _copy_part(child, stage, path, self.geometry)
                if color is None:
                    continue
                key = tuple(round(c, 6) for c in color)
                if key not in materials:
                    materials[key] = _define_material(stage, f"/rollout/looks/robot_{len(materials)}", color, 1.0)
                UsdShade.MaterialBindingAPI.Apply(stage.GetPrimAtPath(path)).Bind(materials[key])
                parts[body].append(child.GetName())
        if not any(parts.values()):
            raise ValueError(f"{self._asset_path}: no {self.geometry.value} parts under /g1")
        if "ghost" not in kinds:
            return
        ghost_material = _define_material(stage, "/rollout/looks/ghost", self._ghost_color, self._ghost_opacity)
        UsdGeom.Scope.Define(stage, "/prototypes/ghost")
        for body, names in parts.items():
            ghost = UsdGeom.Xform.Define(stage, f"/prototypes/ghost/{body}")
            ghost.GetPrim().GetReferences().AddInternalReference(f"/prototypes/robot/{body}")
            for name in names:
                part = UsdGeom.Gprim(stage.OverridePrim(f"/prototypes/ghost/{body}/{name}"))
                part.CreateDisplayColorAttr([Gf.Vec3f(*self._ghost_color)])
                part.CreateDisplayOpacityAttr([self._ghost_opacity])
                UsdShade.MaterialBindingAPI.Apply(part.GetPrim()).Bind(ghost_material)

    def _define_ground(self, stage, positions: list[np.ndarray]) -> None:
        """A thin box whose top face is the plane z = 0, covering every recorded body position plus a margin."""
        from pxr import Gf, UsdGeom, UsdShade

        lows, highs = [], []
        for pos in positions:  # [T, robot_count, 30, 3]
            shifted = pos + self.display_offsets[None, :, None, :].astype(np.float32)
            lows.append(shifted[..., :2].reshape(-1, 2).min(axis=0))
            highs.append(shifted[..., :2].reshape(-1, 2).max(axis=0))
        low = np.min(lows, axis=0) - _GROUND_MARGIN
        high = np.max(highs, axis=0) + _GROUND_MARGIN
        centre, size = 0.5 * (low + high), high - low
        ground = UsdGeom.Cube.Define(stage, "/rollout/ground")
        ground.CreateSizeAttr(1.0)
        ground.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(
            Gf.Vec3d(float(centre[0]), float(centre[1]), -0.5 * _GROUND_THICKNESS)
        )
        ground.AddScaleOp(UsdGeom.XformOp.PrecisionFloat).Set(
            Gf.Vec3f(float(size[0]), float(size[1]), _GROUND_THICKNESS)
        )
        ground.CreateDisplayColorAttr([Gf.Vec3f(*_GROUND_COLOR)])
        material = _define_material(stage, "/rollout/looks/ground", _GROUND_COLOR, 1.0)
        UsdShade.MaterialBindingAPI.Apply(ground.GetPrim()).Bind(material)


def write_clip_usd(
    path: str | os.PathLike,
    clips: Sequence[MotionClip],
    *,
    spacing: float = 1.5,
    geometry: RolloutGeometry = RolloutGeometry.VISUAL,
    ground: bool = True,
) -> Path:
    """Write reference motions alone: each clip drives one opaque G1, side by side, named after the clip.

    All clips must share one frame rate (50 Hz after loading). The rollout is as long as the longest clip; a
    shorter clip holds its last frame.

    Args:
        path: Output file (``.usd``, ``.usda`` or ``.usdc``).
        clips: The clips; their ``body_pos_w`` [T, 30, 3] and ``body_quat_w`` [T, 30, 4] (x, y, z, w) are
            recorded unchanged.
        spacing: Display distance [m] between neighbouring clips, along +y.
        geometry: Visual meshes or collision primitives.
        ground: Add a ground box.

    Returns:
        The written path.
    """
    if not clips:
        raise ValueError(f"{path}: no clips to write")
    rates = {float(clip.fps) for clip in clips}
    if len(rates) != 1:
        raise ValueError(f"{path}: clips have different frame rates {sorted(rates)}; resample them first")
    body_q = [np.concatenate([clip.body_pos_w, clip.body_quat_w], axis=-1) for clip in clips]  # [T, 30, 7] each
    frame_count = max(q.shape[0] for q in body_q)
    writer = RolloutWriter(
        path,
        robot_count=len(clips),
        fps=rates.pop(),
        spacing=spacing,
        ghost=False,
        geometry=geometry,
        labels=[clip.name for clip in clips],
        ground=ground,
    )
    for k in range(frame_count):
        writer.add_frame(np.stack([q[min(k, q.shape[0] - 1)] for q in body_q]))
    return writer.close()


def _author_pose_samples(layer, samples) -> None:
    """One time sample per frame on each (translate, orient) pair; ``poses`` [T, 7] are (p, q xyzw)."""
    from pxr import Gf, Sdf

    with Sdf.ChangeBlock():
        for translate, orient, poses in samples:
            for k, (px, py, pz, qx, qy, qz, qw) in enumerate(poses.tolist()):
                layer.SetTimeSample(translate, float(k), Gf.Vec3f(px, py, pz))
                layer.SetTimeSample(orient, float(k), Gf.Quatf(qw, qx, qy, qz))


def _copy_part(source, stage, path: str, geometry: RolloutGeometry) -> tuple[float, float, float] | None:
    """Copy one child of an asset body to ``path`` if it belongs to ``geometry``; returns its colour, else ``None``.

    Visual parts keep points, face counts and indices, their local transform ops and displayColor, with
    subdivisionScheme none; collision parts keep their shape attributes and transform, made ``default`` purpose.
    """
    from pxr import Gf, UsdGeom

    type_name, name = source.GetTypeName(), source.GetName()
    if geometry is RolloutGeometry.VISUAL:
        if type_name != "Mesh" or not name.startswith("visual_"):
            return None
        src = UsdGeom.Mesh(source)
        dst = UsdGeom.Mesh.Define(stage, path)
        points = src.GetPointsAttr().Get()
        dst.CreatePointsAttr(points)
        dst.CreateFaceVertexCountsAttr(src.GetFaceVertexCountsAttr().Get())
        dst.CreateFaceVertexIndicesAttr(src.GetFaceVertexIndicesAttr().Get())
        dst.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        dst.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(points))
        colors = src.GetDisplayColorAttr().Get()
        color = tuple(float(c) for c in colors[0]) if colors else (0.7, 0.7, 0.7)
    else:
        if type_name not in ("Sphere", "Capsule"):
            return None
        dst = UsdGeom.Sphere.Define(stage, path) if type_name == "Sphere" else UsdGeom.Capsule.Define(stage, path)
        for attr in ("radius", "height", "axis"):
            value = source.GetAttribute(attr).Get() if source.HasAttribute(attr) else None
            if value is not None:
                dst.GetPrim().GetAttribute(attr).Set(value)
        dst.CreateExtentAttr(UsdGeom.Boundable.ComputeExtentFromPlugins(dst, 0.0))
        color = _COLLISION_COLOR
    for op in UsdGeom.Xformable(source).GetOrderedXformOps():
        suffix = ":".join(op.GetName().split(":")[2:])
        dst.AddXformOp(op.GetOpType(), op.GetPrecision(), suffix, op.IsInverseOp()).Set(op.Get())
    dst.CreateDisplayColorAttr([Gf.Vec3f(*color)])
    return color


def _define_material(stage, path: str, color, opacity: float):
    """A UsdPreviewSurface material of one colour (linear RGB) and opacity, for viewers that ignore displayColor."""
    from pxr import Gf, Sdf, UsdShade

    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*map(float, color)))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.6)
    shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(opacity))
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return material


def _unique_identifiers(labels: Sequence[str]) -> tuple[str, ...]:
    """Valid, unique USD prim names for ``labels`` (invalid characters become ``_``; clashes get ``_<index>``)."""
    names: list[str] = []
    for i, label in enumerate(labels):
        base = re.sub(r"\W", "_", str(label), flags=re.ASCII) or "env"
        if base[0].isdigit():
            base = f"_{base}"
        name, suffix = base, i
        while name in names or name in ("looks", "ground"):
            name, suffix = f"{base}_{suffix}", suffix + 1
        names.append(name)
    return tuple(names)


def _vec3d(v: np.ndarray):
    from pxr import Gf

    return Gf.Vec3d(float(v[0]), float(v[1]), float(v[2]))
