"""Stage 1 of the paper's retargeting: fit SMPL's shape β′ (and a global scale) to the G1 in the rest pose.

The 16 pairs of :data:`unitracker.retarget.correspondence.CORRESPONDENCES` are compared with SMPL in its rest
pose (θ = 0, a T-pose) and the G1 in the matching T-pose (:data:`~unitracker.retarget.correspondence.REST_JOINT_POS`):

    minimise over β′, s, t:   Σ_i w_i ‖ s · M · (J_i(β′) − J_pelvis(β′)) + t − p_i ‖²  +  λ ‖β′‖²

with ``J_i(β′)`` SMPL's rest joints (linear in β′), ``M`` the rotation from SMPL's canonical frame to the G1's,
``p_i`` the G1 points, ``t`` a free translation and ``s`` a global scale. The scale is needed: SMPL's shape space
spans humans of roughly 1.5–1.9 m, and shrinking a 1.7 m body to the 1.33 m G1 with β alone would need shape
coefficients far outside the data (and distort the proportions the β fit is for). λ keeps β′ in the body
model's range. The fit is tiny (10 + 1 + 3 parameters, a linear model): a few hundred Adam steps, milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from unitracker.retarget.correspondence import (
    CORRESPONDENCES,
    SMPL_JOINT_NAMES,
    SMPL_TO_G1_FRAME,
    rest_joint_pos,
)

__all__ = ["ShapeFit", "ShapeFitConfig", "fit_shape", "g1_rest_points"]


@dataclass(frozen=True)
class ShapeFitConfig:
    """Settings of :func:`fit_shape`."""

    iterations: int = 600
    """Adam steps."""
    learning_rate: float = 0.02
    """Adam step size (β′ in units of its standard deviation, scale in log units, translation in metres)."""
    beta_weight: float = 1e-4
    """λ [m² per unit β²] of the ``λ ‖β′‖²`` prior."""
    fit_scale: bool = True
    """Fit the global scale ``s`` (off: ``s = 1``)."""
    fit_betas: bool = True
    """Fit β′ (off: β′ = 0, only scale and translation; the baseline the shape fit must beat)."""


@dataclass(frozen=True)
class ShapeFit:
    """The fitted G1-sized SMPL body."""

    betas: np.ndarray
    """β′, shape [10]."""
    scale: float
    """Global scale ``s`` applied to SMPL's joints about its pelvis."""
    translation: np.ndarray
    """``t`` [m], shape [3], G1 frame: where SMPL's pelvis lands on the G1 in its rest pose (G1 pelvis at 0)."""
    link_error_before: np.ndarray
    """Distance [m] per pair, shape [16], of β = 0, s = 1 after aligning the pelvis (the unfitted body)."""
    link_error: np.ndarray
    """Distance [m] per pair, shape [16], after the fit."""

    @property
    def mean_link_error(self) -> float:
        """Mean rest-pose pair distance [m] after the fit."""
        return float(np.mean(self.link_error))

    def save(self, path) -> None:
        """Write the fit as an ``.npz``."""
        np.savez(path, betas=self.betas, scale=np.array(self.scale), translation=self.translation,
                 link_error_before=self.link_error_before, link_error=self.link_error)

    @staticmethod
    def load(path) -> ShapeFit:
        """Read a fit written by :meth:`save`."""
        with np.load(path) as f:
            return ShapeFit(np.asarray(f["betas"]), float(f["scale"]), np.asarray(f["translation"]),
                            np.asarray(f["link_error_before"]), np.asarray(f["link_error"]))


def g1_rest_points(kinematics=None) -> np.ndarray:
    """The 16 G1 points [m] in the T-pose rest configuration, pelvis at the origin, shape [16, 3], G1 frame."""
    from unitracker import robot
    from unitracker.retarget.kinematics import TorchG1Kinematics

    kinematics = kinematics or TorchG1Kinematics(dtype=torch.float64)
    dtype, device = kinematics.dtype, kinematics.device
    points, _ = kinematics.points(torch.zeros(1, 3, dtype=dtype, device=device),
                                  torch.eye(3, dtype=dtype, device=device)[None],
                                  torch.as_tensor(rest_joint_pos()[None], dtype=dtype, device=device),
                                  [robot.BODY_NAMES.index(c.body) for c in CORRESPONDENCES],
                                  torch.as_tensor([c.offset for c in CORRESPONDENCES], dtype=dtype, device=device))
    return points[0].detach().cpu().numpy().astype(np.float64)


def fit_shape(layer, *, config: ShapeFitConfig = ShapeFitConfig(), g1_points: np.ndarray | None = None) -> ShapeFit:
    """Fit β′, ``s`` and ``t`` (see the module docstring).

    Args:
        layer: An SMPL layer (:func:`unitracker.retarget.body_model.smpl_layer`).
        config: Optimiser settings.
        g1_points: The G1 rest points [16, 3] (default :func:`g1_rest_points`).

    Returns:
        The fit, with the per-pair distances before (β = 0, s = 1, pelvis aligned) and after.
    """
    dtype = torch.float64
    target = torch.as_tensor(g1_rest_points() if g1_points is None else g1_points, dtype=dtype)
    weight = torch.as_tensor([c.weight for c in CORRESPONDENCES], dtype=dtype)
    joint_index = [SMPL_JOINT_NAMES.index(c.name) for c in CORRESPONDENCES]
    frame = torch.as_tensor(SMPL_TO_G1_FRAME, dtype=dtype)
    # Rest joints are linear in β: J(β) = R·(v_template + S·β), precomputed in float64 on the CPU.
    regressor = layer.J_regressor.detach().to("cpu", dtype)[joint_index]
    joints_mean = (regressor @ layer.v_template.detach().to("cpu", dtype)) @ frame.T  # [16, 3]
    joints_dirs = torch.einsum("jv,vck->jck", regressor, layer.shapedirs.detach().to("cpu", dtype))
    joints_dirs = torch.einsum("jck,dc->jdk", joints_dirs, frame)  # [16, 3, 10], G1 frame
    beta_count = int(joints_dirs.shape[-1])

    def mapped(betas, log_scale, translation):
        joints = joints_mean + joints_dirs @ betas
        return torch.exp(log_scale) * (joints - joints[0]) + translation

    with torch.no_grad():
        zero = torch.zeros(beta_count, dtype=dtype)
        before = torch.linalg.norm(mapped(zero, torch.zeros((), dtype=dtype), target[0]) - target, dim=-1)
    betas = torch.zeros(beta_count, dtype=dtype, requires_grad=config.fit_betas)
    log_scale = torch.zeros((), dtype=dtype, requires_grad=config.fit_scale)
    translation = target[0].clone().requires_grad_(True)
    params = [p for p in (betas, log_scale, translation) if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=config.learning_rate)
    for _ in range(config.iterations):
        optimizer.zero_grad()
        residual = mapped(betas, log_scale, translation) - target
        loss = (weight * residual.square().sum(-1)).sum() + config.beta_weight * betas.square().sum()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        after = torch.linalg.norm(mapped(betas, log_scale, translation) - target, dim=-1)
    return ShapeFit(betas.detach().numpy().copy(), float(torch.exp(log_scale.detach())),
                    translation.detach().numpy().copy(), before.numpy(), after.numpy())
