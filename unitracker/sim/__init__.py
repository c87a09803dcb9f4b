"""Newton simulation of N G1 worlds: model building, stepping, resets and zero-copy views."""

from unitracker.sim.builder import RobotLayout, SimConfig, build_model, load_g1_template
from unitracker.sim.engine import Simulator
from unitracker.sim.views import SimViews

__all__ = ["RobotLayout", "SimConfig", "SimViews", "Simulator", "build_model", "load_g1_template"]
