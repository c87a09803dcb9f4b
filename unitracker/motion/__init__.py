"""Motion data: the clip type, file formats, the procedural generator, datasets and the GPU motion library."""

from unitracker.motion.clip import MotionClip

__all__ = ["MotionClip"]
