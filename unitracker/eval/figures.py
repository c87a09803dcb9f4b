"""Writing matplotlib figures as small PNGs."""

from __future__ import annotations

import io
from pathlib import Path

__all__ = ["save_figure", "save_pose_strip"]


def save_figure(fig, path: Path | str, *, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` as a PNG of at most 256 colours, and close it.

    Line and bar plots hold a few dozen colours plus their anti-aliasing ramps, so the palette image looks the same as
    the true-colour one at about 40 % of its size (the results committed to this repository are such figures).

    Returns:
        ``path``, with its parent directories created.
    """
    import matplotlib.pyplot as plt
    from PIL import Image  # a matplotlib dependency

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    buffer.seek(0)
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


def save_pose_strip(path: Path | str, body_pos_w, ref_body_pos_w, bones, *, fps: float, panel_count: int = 8,
                    azimuth_deg: float = 60.0, title: str = "") -> Path:
    """A strip of views (z up) of a robot and its reference ghost at evenly spaced frames.

    Args:
        body_pos_w: The robot's link-origin positions [m], shape [frame_count, body_count, 3], world frame.
        ref_body_pos_w: The reference's, same shape (drawn translucent blue behind the robot).
        bones: Body index pairs (parent, child) to join, shape [bone_count, 2].
        fps: Frame rate [Hz] (each panel is labelled with its time).
        panel_count: Panels (fewer for shorter rollouts).
        azimuth_deg: Viewing direction about z [deg]: 0 looks along world +y (world x to the right), 90 along -x.
        title: Above the strip.

    Returns:
        ``path`` (:func:`save_figure`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    robot, ghost, bones = np.asarray(body_pos_w), np.asarray(ref_body_pos_w), np.asarray(bones)
    azimuth = np.radians(azimuth_deg)
    across = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])  # the picture's horizontal axis, world frame
    frames = np.unique(np.linspace(0, len(robot) - 1, min(panel_count, len(robot))).round().astype(int))
    fig, axes = plt.subplots(1, len(frames), figsize=(1.6 * len(frames), 2.6), sharey=True, squeeze=False)
    for ax, frame in zip(axes[0], frames):
        center = ghost[frame, 0] @ across
        for pose, style in ((ghost[frame], dict(color="#4da6ff", alpha=0.55, lw=3.0)),
                            (robot[frame], dict(color="#222222", alpha=1.0, lw=1.6))):
            for parent, child in bones:
                ax.plot(pose[[parent, child]] @ across - center, pose[[parent, child], 2], solid_capstyle="round",
                        **style)
        ax.set_xlim(-0.6, 0.6)
        ax.set_ylim(0.0, 1.5)
        ax.set_aspect("equal")
        ax.set_title(f"{frame / fps:.1f} s", fontsize=8)
        ax.set_xticks([])
        ax.tick_params(labelsize=7)
    axes[0, 0].set_ylabel("z [m]", fontsize=8)
    if title:
        fig.suptitle(title + "  (robot: dark, reference ghost: blue)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def save_gait_figure(path: Path | str, clip, contacts, *, title: str) -> Path:
    """A locomotion clip seen from above and over time: the pelvis path with the feet's contact positions, and the
    feet's contacts (bars) beside the pelvis height.

    Args:
        clip: A :class:`unitracker.motion.clip.MotionClip`.
        contacts: Whether each foot (left, right) is on the ground, shape [T, 2], bool.
        title: Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from unitracker import robot

    feet = robot.index_of(robot.BODY_NAMES, robot.FEET_BODY_NAMES)
    t = np.arange(clip.frame_count) / clip.fps
    fig, (top, timeline) = plt.subplots(1, 2, figsize=(10, 3.6), gridspec_kw={"width_ratios": [1.0, 1.4]})
    top.plot(clip.root_pos_w[:, 0], clip.root_pos_w[:, 1], color="0.3", lw=1.2, label="pelvis")
    for f, (colour, name) in enumerate(zip(("tab:blue", "tab:red"), ("left", "right"))):
        down = clip.body_pos_w[contacts[:, f], feet[f]]
        top.scatter(down[:, 0], down[:, 1], s=4, color=colour, label=f"{name} foot down")
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.legend(fontsize=7, loc="best")
    for f, colour in enumerate(("tab:blue", "tab:red")):
        timeline.fill_between(t, f + 0.1, f + 0.9, where=contacts[:, f], color=colour, step="mid", lw=0)
    timeline.set_yticks([0.5, 1.5], ["left", "right"])
    timeline.set_xlabel("time [s]")
    height = timeline.twinx()
    height.plot(t, clip.root_pos_w[:, 2], color="0.2", lw=1.0)
    height.set_ylabel("pelvis height [m]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
