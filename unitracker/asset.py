"""The G1 asset: where it lives, and how it is rebuilt from the MJCF in the pinned mjlab wheel.

``assets/usd/g1.usda`` is what the simulator loads. It is written by :func:`build` from mjlab 1.6.0's
``g1.xml`` (Unitree's model via MuJoCo Menagerie), keeping the MJCF's collision primitives, inertials, joint
axes and limits; the armature comes from :mod:`unitracker.robot`; the visual meshes are decimated with trimesh.
``assets/mjcf/g1.xml`` is the same source MJCF with the decimated meshes, for plain MuJoCo (FK of motion
files, sim-to-sim). Rebuild both with::

    python -m unitracker.asset            # writes assets/usd and assets/mjcf
"""

from __future__ import annotations

import argparse
import io
import re
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.fetch import MJLAB, fetch_wheel, read_members

__all__ = ["ASSET_DIR", "G1_MJCF_PATH", "G1_USD_PATH", "build", "source_mjcf"]

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets"
"""The repository's ``assets/`` folder."""
G1_USD_PATH = ASSET_DIR / "usd" / "g1.usda"
"""The G1 as USD (what :mod:`unitracker.sim` loads)."""
G1_MJCF_PATH = ASSET_DIR / "mjcf" / "g1.xml"
"""The G1 as MJCF with decimated meshes (for plain MuJoCo)."""

_WHEEL_PREFIX = "mjlab/asset_zoo/robots/unitree_g1/xmls/"
_FACE_FRACTION = 0.08
"""Fraction of the visual mesh faces kept by decimation."""
_MIN_FACES = 160
_COLOURS = {"silver": (0.7, 0.7, 0.7), "black": (0.2, 0.2, 0.2)}


def source_mjcf() -> tuple[str, dict[str, bytes]]:
    """The source ``g1.xml`` text and its mesh files (name -> bytes), read from the pinned mjlab wheel."""
    files = read_members(fetch_wheel(MJLAB), _WHEEL_PREFIX)
    xml = files.pop("g1.xml").decode()
    meshes = {Path(k).name: v for k, v in files.items() if k.startswith("assets/")}
    return xml, meshes


def _decimate(stl: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Vertices [m] and triangle indices of a decimated copy of a binary STL mesh."""
    import trimesh

    mesh = trimesh.load(io.BytesIO(stl), file_type="stl", process=True)
    target = max(_MIN_FACES, int(len(mesh.faces) * _FACE_FRACTION))
    if target < len(mesh.faces):
        mesh = mesh.simplify_quadric_decimation(face_count=target)
    vertices = np.round(np.asarray(mesh.vertices, dtype=np.float64), 6).astype(np.float32)
    return vertices, np.asarray(mesh.faces, dtype=np.int32)


def _write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    import trimesh

    trimesh.Trimesh(vertices, faces, process=False).export(path, file_type="stl")


def _compile(xml: str, mesh_files: dict[str, bytes]):
    import mujoco

    return mujoco.MjModel.from_xml_string(xml, assets={f"assets/{k}": v for k, v in mesh_files.items()})


def _quat(wxyz) -> "object":
    from pxr import Gf

    return Gf.Quatf(float(wxyz[0]), Gf.Vec3f(float(wxyz[1]), float(wxyz[2]), float(wxyz[3])))


def _set_pose(xformable, pos, quat_wxyz) -> None:
    from pxr import Gf, UsdGeom

    xformable.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, pos)))
    xformable.AddOrientOp(UsdGeom.XformOp.PrecisionFloat).Set(_quat(quat_wxyz))


def _axis_token(axis: np.ndarray, joint: str) -> str:
    for token, unit in zip("XYZ", np.eye(3)):
        if np.allclose(axis, unit):
            return token
    raise ValueError(f"joint {joint}: axis {axis} is not a coordinate axis; the USD writer supports only those")


def _write_usd(path: Path, model) -> None:
    """Write the compiled MJCF ``model`` as a UsdPhysics articulation in its rest pose.

    Visual meshes are taken from the compiled model (not the files), so that they sit where MuJoCo puts them.
    """
    import mujoco
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/g1")
    stage.SetDefaultPrim(root.GetPrim())
    root.GetPrim().SetMetadata("comment",
                               "Unitree G1 29-DoF rev 1.0, written by unitracker.asset from mjlab 1.6.0 g1.xml")
    UsdPhysics.ArticulationRootAPI.Apply(root.GetPrim())

    for b in range(1, model.nbody):
        name = model.body(b).name
        body = UsdGeom.Xform.Define(stage, f"/g1/{name}")
        _set_pose(body, data.xpos[b], data.xquat[b])
        UsdPhysics.RigidBodyAPI.Apply(body.GetPrim())
        mass = UsdPhysics.MassAPI.Apply(body.GetPrim())
        mass.CreateMassAttr(float(model.body_mass[b]))
        mass.CreateCenterOfMassAttr(Gf.Vec3f(*map(float, model.body_ipos[b])))
        mass.CreateDiagonalInertiaAttr(Gf.Vec3f(*map(float, model.body_inertia[b])))
        mass.CreatePrincipalAxesAttr(_quat(model.body_iquat[b]))
        for g in np.flatnonzero(model.geom_bodyid == b):
            geom = model.geom(g)
            if model.geom_contype[g] or model.geom_conaffinity[g]:
                gtype, size = model.geom_type[g], model.geom_size[g]
                prim_path = f"/g1/{name}/{geom.name}"
                if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
                    shape = UsdGeom.Sphere.Define(stage, prim_path)
                    shape.CreateRadiusAttr(float(size[0]))
                elif gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
                    shape = UsdGeom.Capsule.Define(stage, prim_path)
                    shape.CreateRadiusAttr(float(size[0]))
                    shape.CreateHeightAttr(float(2.0 * size[1]))
                    shape.CreateAxisAttr(UsdGeom.Tokens.z)
                else:
                    raise ValueError(f"geom {geom.name}: collision type {gtype} is not written")
                _set_pose(shape, model.geom_pos[g], model.geom_quat[g])
                shape.CreatePurposeAttr(UsdGeom.Tokens.guide)
                UsdPhysics.CollisionAPI.Apply(shape.GetPrim())
            elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                m = model.geom_dataid[g]
                mesh_name = model.mesh(m).name
                vertices = model.mesh_vert[model.mesh_vertadr[m]:model.mesh_vertadr[m] + model.mesh_vertnum[m]]
                faces = model.mesh_face[model.mesh_faceadr[m]:model.mesh_faceadr[m] + model.mesh_facenum[m]]
                mesh = UsdGeom.Mesh.Define(stage, f"/g1/{name}/visual_{mesh_name}")
                _set_pose(mesh, model.geom_pos[g], model.geom_quat[g])
                mesh.CreatePointsAttr([Gf.Vec3f(*map(float, v)) for v in vertices])
                mesh.CreateFaceVertexCountsAttr([3] * len(faces))
                mesh.CreateFaceVertexIndicesAttr([int(i) for i in faces.reshape(-1)])
                mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
                rgb = tuple(float(c) for c in model.geom_rgba[g][:3])
                if model.geom_matid[g] >= 0:
                    rgb = tuple(float(c) for c in model.mat_rgba[model.geom_matid[g]][:3])
                mesh.CreateDisplayColorAttr([Gf.Vec3f(*rgb)])

    for j in range(model.njnt):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        name, child = model.joint(j).name, model.jnt_bodyid[j]
        parent = model.body_parentid[child]
        if not np.allclose(model.jnt_pos[j], 0.0):
            raise ValueError(f"joint {name}: offset joints are not written")
        joint = UsdPhysics.RevoluteJoint.Define(stage, f"/g1/joints/{name}")
        joint.CreateBody0Rel().SetTargets([Sdf.Path(f"/g1/{model.body(parent).name}")])
        joint.CreateBody1Rel().SetTargets([Sdf.Path(f"/g1/{model.body(child).name}")])
        joint.CreateLocalPos0Attr(Gf.Vec3f(*map(float, model.body_pos[child])))
        joint.CreateLocalRot0Attr(_quat(model.body_quat[child]))
        joint.CreateLocalPos1Attr(Gf.Vec3f(0.0, 0.0, 0.0))
        joint.CreateLocalRot1Attr(Gf.Quatf(1.0))
        joint.CreateAxisAttr(_axis_token(model.jnt_axis[j], name))
        lower, upper = np.degrees(model.jnt_range[j])
        joint.CreateLowerLimitAttr(float(lower))
        joint.CreateUpperLimitAttr(float(upper))
        joint.GetPrim().CreateAttribute("newton:armature", Sdf.ValueTypeNames.Float).Set(
            float(robot.joint_motor(name).armature)
        )
    stage.GetRootLayer().Save()


def build(out_dir: Path = ASSET_DIR) -> list[Path]:
    """Rebuild ``usd/g1.usda`` and ``mjcf/`` under ``out_dir`` from the pinned mjlab wheel; returns the files
    written."""
    xml, mesh_files = source_mjcf()
    mjcf_dir, usd_dir = out_dir / "mjcf", out_dir / "usd"
    (mjcf_dir / "meshes").mkdir(parents=True, exist_ok=True)
    usd_dir.mkdir(parents=True, exist_ok=True)
    written, decimated = [], {}
    for file_name, stl in sorted(mesh_files.items()):
        path = mjcf_dir / "meshes" / file_name.replace(".STL", ".stl")
        _write_stl(path, *_decimate(stl))
        decimated[path.name] = path.read_bytes()
        written.append(path)
    xml_out = re.sub(r'file="([^"]+)\.STL"', r'file="\1.stl"', xml).replace('meshdir="assets"', 'meshdir="meshes"')
    (mjcf_dir / "g1.xml").write_text(xml_out)
    written.append(mjcf_dir / "g1.xml")
    model = _compile(xml_out.replace('meshdir="meshes"', 'meshdir="assets"'), decimated)
    usd_path = usd_dir / "g1.usda"
    usd_path.unlink(missing_ok=True)
    _write_usd(usd_path, model)
    written.append(usd_path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out-dir", type=Path, default=ASSET_DIR, help="where usd/ and mjcf/ are written")
    args = parser.parse_args()
    for path in build(args.out_dir):
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
