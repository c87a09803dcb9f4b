"""Warp kernels of the tracking environment, one module per stage of a control step.

* :mod:`unitracker.kernels.math`: device helpers (``@wp.func``) shared by every stage: frame lookup, quaternion
  slerp, logarithm, heading frame, projected gravity, and the counter-based random key.
* :mod:`unitracker.kernels.reference`: the reference window (interpolated motion at ``t, t + dt, ..., t + k·dt``)
  and the per-step motion-time advance.
* :mod:`unitracker.kernels.sampling`: reference state initialisation draws and the failure statistics of the
  adaptive start sampler (driven by :class:`unitracker.env.sampler.MotionSampler`).

Each module keeps its kernels next to the Python functions that launch them; the launchers carry the docstrings
(shapes, units, frames, quaternion order). Quaternions are (x, y, z, w) throughout, as Warp stores them.
"""

__all__: list[str] = []
