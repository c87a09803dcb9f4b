"""Stage 1: the β′ fit on a synthetic SMPL-topology model, and the G1 rest pose it fits to."""

from __future__ import annotations

import numpy as np
import pytest

from unitracker.retarget.correspondence import correspondence_index
from unitracker.retarget.shape_fit import ShapeFit, ShapeFitConfig, fit_shape, g1_rest_points


def test_g1_rest_pose_is_a_t_pose():
    points = g1_rest_points()
    for side, sign in (("left", 1.0), ("right", -1.0)):
        shoulder, elbow, wrist = (points[correspondence_index(f"{side}_{j}")] for j in ("shoulder", "elbow", "wrist"))
        assert abs(wrist[2] - shoulder[2]) < 0.02 and abs(elbow[2] - shoulder[2]) < 0.02  # arms horizontal
        assert sign * (wrist[1] - shoulder[1]) > 0.3  # and stretched sideways
        ankle, hip = points[correspondence_index(f"{side}_ankle")], points[correspondence_index(f"{side}_hip")]
        assert abs(ankle[0] - hip[0]) < 0.01  # legs straight down


def test_shape_fit_reduces_the_rest_pose_link_error(smpl, tmp_path):
    fit = fit_shape(smpl)
    scale_only = fit_shape(smpl, config=ShapeFitConfig(fit_betas=False))
    # Unfitted (β = 0, s = 1) -> scale only -> β′ and scale.
    assert fit.link_error_before.mean() > 0.1
    assert scale_only.mean_link_error < 0.5 * fit.link_error_before.mean()
    assert fit.mean_link_error < 0.8 * scale_only.mean_link_error
    assert fit.link_error.max() < scale_only.link_error.max()
    # The synthetic body is a 1.7 m human; the G1 is 1.33 m: a scale of ~0.78, β′ within the model's range.
    assert 0.7 < fit.scale < 0.85
    assert np.abs(fit.betas).max() < 4.0
    fit.save(tmp_path / "fit.npz")
    again = ShapeFit.load(tmp_path / "fit.npz")
    np.testing.assert_array_equal(again.betas, fit.betas)
    assert again.scale == pytest.approx(fit.scale)


def test_shape_prior_bounds_beta(smpl):
    loose = fit_shape(smpl, config=ShapeFitConfig(beta_weight=0.0))
    tight = fit_shape(smpl, config=ShapeFitConfig(beta_weight=1e-2))
    assert np.linalg.norm(tight.betas) < np.linalg.norm(loose.betas)
    assert tight.mean_link_error >= loose.mean_link_error - 1e-6
