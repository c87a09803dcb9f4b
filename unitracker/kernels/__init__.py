"""Warp kernels of the tracking environment, one module per stage of a control step.

* :mod:`unitracker.kernels.types`: :class:`~unitracker.kernels.types.TrackingModel` and
  :class:`~unitracker.kernels.types.TrackingData`, the structs the launchers take.
* :mod:`unitracker.kernels.math`: device helpers (``@wp.func``) shared by every stage.
* :mod:`unitracker.kernels.reference`: the reference window and the per-step motion-time advance.
* :mod:`unitracker.kernels.sampling`: start draws and failure statistics of the start sampler
  (:class:`unitracker.env.sampler.MotionSampler`).
* :mod:`unitracker.kernels.actions`, ``state``, ``observations``, ``rewards``, ``terminations``, ``reset``,
  ``randomization``: the stages of the step.

Each module keeps its kernels next to the Python functions that launch them. A launcher takes the structs it reads
and writes and carries the docstring: shapes, units, frames. Quaternions are (x, y, z, w), as Warp stores them.
"""

__all__: list[str] = []
