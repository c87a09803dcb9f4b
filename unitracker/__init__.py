"""unitracker: a universal whole-body motion tracker for the Unitree G1 (UniTracker), on Newton and Warp.

The package is organised by stage of the data flow: ``robot`` (the G1 tables), ``motion`` (clips, datasets,
the motion library), ``kernels`` (Warp kernels of the environment), ``sim`` (the Newton simulation), ``learn``
(networks and learners), ``eval`` (metrics and sweeps), ``export`` (USD rollouts, ONNX).
Heavy dependencies are imported by the modules that need them, so ``import unitracker`` stays fast.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
