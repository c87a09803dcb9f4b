"""Figures are written as palette PNGs that look like the true-colour ones."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from unitracker.eval.figures import save_figure


def _figure():
    fig, axis = plt.subplots(figsize=(5.0, 3.2))
    x = np.linspace(0.0, 10.0, 400)
    for k in range(4):
        axis.plot(x, np.sin(x + k), label=f"curve {k}", alpha=0.6 + 0.1 * k)
    axis.fill_between(x, -0.2, 0.2, alpha=0.2)
    axis.legend()
    axis.grid(alpha=0.3)
    return fig


def test_saved_figure_is_a_smaller_palette_png_that_looks_the_same(tmp_path):
    fig = _figure()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    reference = np.asarray(Image.open(buffer).convert("RGB"), dtype=np.float64)

    path = save_figure(fig, tmp_path / "sub" / "curves.png")
    assert path.is_file() and not plt.get_fignums()  # written, parent made, figure closed
    with Image.open(path) as image:
        assert image.mode == "P"
        saved = np.asarray(image.convert("RGB"), dtype=np.float64)
    assert saved.shape == reference.shape
    assert np.abs(saved - reference).mean() < 1.0  # of 255 per channel
    assert path.stat().st_size < 0.7 * buffer.getbuffer().nbytes


def test_pose_strip_draws_one_panel_per_chosen_frame(tmp_path):
    from unitracker.eval.figures import save_pose_strip

    t = np.linspace(0.0, 2.0, 101)
    chain = np.stack([np.zeros_like(t), np.zeros_like(t), 0.1 + 0.0 * t], axis=-1)[:, None] * np.arange(1, 11)[:, None]
    robot = chain + np.stack([0.05 * np.sin(t), 0.0 * t, 0.0 * t], axis=-1)[:, None]
    bones = np.stack([np.arange(9), np.arange(1, 10)], axis=1)
    path = save_pose_strip(tmp_path / "strip.png", robot, chain, bones, fps=50.0, panel_count=6, title="test")
    with Image.open(path) as image:
        width, height = image.size
        colours = {c for _, c in image.convert("RGB").getcolors(maxcolors=1 << 16)}
    assert width > 3 * height > 0, "six panels side by side"
    assert any(b > r + 60 for r, g, b in colours), "the ghost's blue is drawn"
