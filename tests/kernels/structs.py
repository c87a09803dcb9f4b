"""The launchers' structs for kernel tests: a tracking model of the default env config, tracking data of zeros.

Tests replace the fields they set with ``dataclasses.replace``; the rest keep the env's defaults.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import warp as wp

from unitracker.env.config import EnvConfig
from unitracker.layout import BODY_COUNT, JOINT_COUNT, ROOT_DOF_COUNT, ObsLayout
from unitracker.kernels.types import TrackingData, TrackingModel


def tracking_model(env_count: int, device, **fields) -> TrackingModel:
    """The tracking model of ``EnvConfig()`` for ``env_count`` worlds (zero COMs, gains and limits), with ``fields``
    replaced (NumPy arrays are moved to the device)."""
    dofs = env_count * (ROOT_DOF_COUNT + JOINT_COUNT)
    newton_model = types.SimpleNamespace(
        body_com=wp.zeros(env_count * BODY_COUNT, dtype=wp.vec3, device=device),
        joint_target_ke=wp.zeros(dofs, dtype=float, device=device),
        joint_target_kd=wp.zeros(dofs, dtype=float, device=device),
        joint_effort_limit=wp.zeros(dofs, dtype=float, device=device),
    )
    config = EnvConfig()
    config = dataclasses.replace(config, sim=dataclasses.replace(config.sim, world_count=env_count))
    model = TrackingModel.from_config(config, newton_model)
    return dataclasses.replace(model, **{name: _on(device, getattr(model, name), value)
                                         for name, value in fields.items()})


def tracking_data(env_count: int, device, *, history_length: int = 1, future_count: int = 0, max_delay: int = 0,
                  **fields) -> TrackingData:
    """Zeroed tracking data of ``env_count`` envs, with ``fields`` replaced (NumPy arrays are moved to the device)."""
    data = TrackingData.allocate(ObsLayout(history_length, future_count), env_count, device, max_delay=max_delay)
    return dataclasses.replace(data, **{name: _on(device, getattr(data, name), value)
                                        for name, value in fields.items()})


def _on(device, like, value):
    """``value`` as a field like ``like``: a Warp array of its dtype, or the value itself."""
    if not isinstance(value, np.ndarray):
        return value
    if isinstance(like, wp.array):
        numpy_dtype = np.float32 if like.dtype in (wp.vec3, wp.quat, wp.mat33) else wp.dtype_to_numpy(like.dtype)
        return wp.array(np.ascontiguousarray(value, dtype=numpy_dtype), dtype=like.dtype, device=device)
    return value
