"""unitracker: a universal whole-body motion tracker for the Unitree G1 (UniTracker), on Newton and Warp.

The package is organised by stage of the data flow, in layers; a module imports only from layers below its own
or from its own package (``tests/test_imports.py`` checks it). From the bottom:

1. ``fileio``, ``fetch`` (file and download helpers), ``robot`` (the G1 tables); then ``asset`` (its USD and MJCF)
   and ``layout`` (every vector layout as named offsets).
2. ``motion``: clips, datasets, the motion library.
3. ``kernels`` (Warp kernels of the environment) and ``sim`` (the Newton simulation), independent of each other.
4. ``env``: the tracking environment.
5. ``learn``: networks, learners, checkpoints, the training runner.
6. ``eval`` (metrics, sweeps, MuJoCo sim-to-sim, benchmarks) and ``export`` (USD rollouts, ONNX).
7. ``retarget``: human motion to G1 clips (its feasibility check plays them through ``env`` and ``eval``).
8. ``checks`` and ``cli``: what the ``train/`` scripts and the ``unitracker`` command stand on.

Heavy dependencies are imported by the modules that need them, so ``import unitracker`` stays fast.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
