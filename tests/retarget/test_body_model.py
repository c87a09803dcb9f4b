"""The SMPL model loader (no chumpy, clear errors) and the joints-only SMPL forward pass."""

from __future__ import annotations

import pickle
import sys
import types

import numpy as np
import pytest
import torch

from unitracker.retarget.body_model import BodyModelError, load_smpl_arrays, save_smpl_npz, smpl_joints


def _chumpy_pickle(arrays: dict, path) -> None:
    """Write ``arrays`` like the official SMPL pickle: ``shapedirs`` as a ``chumpy.ch.Ch`` object (the real
    chumpy is not installed; a stand-in module is registered only while pickling)."""
    chumpy, ch = types.ModuleType("chumpy"), types.ModuleType("chumpy.ch")

    class Ch:  # what pickle records: module chumpy.ch, class Ch, state = the instance dict with the array in x
        pass

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    ch.Ch, chumpy.ch = Ch, ch
    sys.modules.update({"chumpy": chumpy, "chumpy.ch": ch})
    try:
        wrapped = Ch()
        wrapped.__dict__.update({"x": arrays["shapedirs"], "_dirty_vars": set(), "_itr": None})
        payload = dict(arrays, shapedirs=wrapped, bs_style="lbs")
        with open(path, "wb") as f:
            pickle.dump(payload, f, protocol=2)
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]


def test_chumpy_pickle_loads_without_chumpy(smpl_arrays, tmp_path):
    path = tmp_path / "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl"
    _chumpy_pickle(smpl_arrays, path)
    assert "chumpy" not in sys.modules
    with pytest.raises(ModuleNotFoundError):
        pickle.loads(path.read_bytes())  # a plain unpickler needs chumpy
    loaded = load_smpl_arrays(path)
    np.testing.assert_array_equal(loaded["shapedirs"], smpl_arrays["shapedirs"])
    np.testing.assert_array_equal(loaded["J_regressor"], smpl_arrays["J_regressor"])
    # A directory is searched for the official file name, and the npz conversion round-trips.
    assert load_smpl_arrays(tmp_path)["v_template"].shape == (6890, 3)
    npz = save_smpl_npz(path, tmp_path / "SMPL_NEUTRAL.npz")
    np.testing.assert_array_equal(load_smpl_arrays(npz)["shapedirs"], smpl_arrays["shapedirs"])


def test_missing_model_files_give_a_clear_error(tmp_path):
    with pytest.raises(BodyModelError, match="SMPL model file not found.*ships no body model"):
        load_smpl_arrays(tmp_path / "SMPL_NEUTRAL.pkl")
    with pytest.raises(BodyModelError, match="no SMPL model file in this directory.*SMPL_MALE.pkl"):
        load_smpl_arrays(tmp_path, gender="male")
    (tmp_path / "SMPL_NEUTRAL.pkl").write_bytes(b"not a pickle")
    with pytest.raises(BodyModelError, match="cannot be read as an SMPL model"):
        load_smpl_arrays(tmp_path)


def test_other_body_models_are_named_and_refused(smpl_arrays, tmp_path):
    smplx_like = {"v_template": np.zeros((10475, 3)), "shapedirs": np.zeros((10475, 3, 10)),
                  "posedirs": np.zeros((10475, 3, 486)), "J_regressor": np.zeros((55, 10475)),
                  "weights": np.zeros((10475, 55)), "kintree_table": np.zeros((2, 55), dtype=np.int64),
                  "f": np.zeros((4, 3), dtype=np.uint32)}
    np.savez(tmp_path / "SMPLX_NEUTRAL.npz", **smplx_like)
    with pytest.raises(BodyModelError, match="is SMPL-X, but the retargeter needs the SMPL body model"):
        load_smpl_arrays(tmp_path / "SMPLX_NEUTRAL.npz")
    smplh_like = dict(smpl_arrays, J_regressor=np.zeros((52, 6890)))
    np.savez(tmp_path / "smplh.npz", **smplh_like)
    with pytest.raises(BodyModelError, match="is SMPL\\+H"):
        load_smpl_arrays(tmp_path / "smplh.npz")
    np.savez(tmp_path / "partial.npz", v_template=np.zeros((6890, 3)))
    with pytest.raises(BodyModelError, match="missing shapedirs"):
        load_smpl_arrays(tmp_path / "partial.npz")


def test_joints_only_forward_equals_smplx(smpl):
    generator = torch.Generator().manual_seed(0)
    frames = 6
    betas = torch.randn(1, 10, generator=generator)
    orient = 0.5 * torch.randn(frames, 3, generator=generator)
    body = 0.4 * torch.randn(frames, 63, generator=generator)
    transl = torch.randn(frames, 3, generator=generator)
    out = smpl(betas=betas.expand(frames, -1), global_orient=orient, body_pose=torch.cat(
        [body, torch.zeros(frames, 6)], dim=1), transl=transl)
    mine = smpl_joints(smpl, betas, orient, body, transl)
    assert mine.shape == (frames, 24, 3)
    assert torch.allclose(mine, out.joints[:, :24], atol=1e-5)


class _Payload:
    def __reduce__(self):
        import os

        return os.system, ("echo unsafe",)


def test_pickles_holding_other_classes_are_refused(tmp_path):
    path = tmp_path / "SMPL_NEUTRAL.pkl"
    path.write_bytes(pickle.dumps({"v_template": _Payload()}))
    with pytest.raises(BodyModelError, match="refusing to load .*system"):
        load_smpl_arrays(path)
