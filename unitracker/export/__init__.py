"""Artifacts: USD rollouts of robots and their reference ghosts."""

from unitracker.export.usd import GHOST_COLOR, GHOST_OPACITY, RolloutGeometry, RolloutWriter, write_clip_usd

__all__ = ["GHOST_COLOR", "GHOST_OPACITY", "RolloutGeometry", "RolloutWriter", "write_clip_usd"]
