"""The one place where Warp arrays of the simulator become torch tensors.

Views alias the Warp memory (no copies, CPU and CUDA alike). They are created once, after the last allocation;
the simulator steps its one state in place, so a view stays valid for the simulator's lifetime.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import warp as wp

from unitracker.layout import ROOT_COORD_COUNT, ROOT_DOF_COUNT

if TYPE_CHECKING:
    import torch

    from unitracker.sim.engine import Simulator

__all__ = ["SimViews"]


@dataclass(frozen=True)
class SimViews:
    """Zero-copy torch views of one simulator's state and control."""

    joint_q: torch.Tensor
    """[world_count, 30]: root position [m], root quaternion (x, y, z, w), 23 hinge angles [rad]."""
    joint_qd: torch.Tensor
    """[world_count, 29]: root COM linear velocity [m/s] and angular velocity [rad/s] (world frame), 23 rates."""
    body_q: torch.Tensor
    """[world_count, 30, 7]: link-frame position [m] and quaternion (x, y, z, w), world frame."""
    body_qd: torch.Tensor
    """[world_count, 30, 6]: COM linear velocity [m/s] and angular velocity [rad/s], world frame."""
    joint_target_q: torch.Tensor
    """[world_count, 30]: PD position targets in the coordinate layout (the first 7 are unused)."""
    feet_force: torch.Tensor
    """[world_count, 2, 3]: total contact force on the left and right foot [N], world frame."""
    overflow: torch.Tensor
    """[world_count]: OR of the solver's overflow bits over the last control step (0 = none)."""

    @property
    def hinge_pos(self) -> torch.Tensor:
        """[world_count, 23] hinge angles [rad] (a view into :attr:`joint_q`)."""
        return self.joint_q[:, ROOT_COORD_COUNT:]

    @property
    def hinge_vel(self) -> torch.Tensor:
        """[world_count, 23] hinge rates [rad/s] (a view into :attr:`joint_qd`)."""
        return self.joint_qd[:, ROOT_DOF_COUNT:]

    @property
    def hinge_target(self) -> torch.Tensor:
        """[world_count, 23] hinge PD targets [rad] (a view into :attr:`joint_target_q`)."""
        return self.joint_target_q[:, ROOT_COORD_COUNT:]

    @classmethod
    def of(cls, sim: Simulator) -> SimViews:
        n, layout = sim.world_count, sim.layout
        return cls(
            joint_q=wp.to_torch(sim.state.joint_q).view(n, layout.joint_coord_count),
            joint_qd=wp.to_torch(sim.state.joint_qd).view(n, layout.joint_dof_count),
            body_q=wp.to_torch(sim.state.body_q).view(n, layout.body_count, 7),
            body_qd=wp.to_torch(sim.state.body_qd).view(n, layout.body_count, 6),
            joint_target_q=wp.to_torch(sim.control.joint_target_q).view(n, layout.joint_coord_count),
            feet_force=wp.to_torch(sim.feet_force).view(n, len(layout.feet_body_indices), 3),
            overflow=wp.to_torch(sim.overflow),
        )
