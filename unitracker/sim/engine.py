"""The physics core: N G1 worlds on SolverMuJoCo (MuJoCo-Warp), stepped one control step at a time.

One control step is ``decimation`` physics steps of ``physics_dt``. It is recorded once as a Warp graph (CUDA graphs
on GPU, Warp's CPU graphs on CPU) and replayed. During the step the solver's per-world capacity-overflow bits are
OR-ed into :attr:`Simulator.overflow`; an exhausted iteration budget is not an overflow. The feet contact forces of
the last substep are exported. Nothing is lost silently: strict mode raises on the first overflowing world;
otherwise the bits stay per world for the env's guards.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from unitracker.layout import ROOT_COORD_COUNT
from unitracker.sim.builder import SimConfig, build_model

__all__ = ["Simulator", "convergence_bits"]


def convergence_bits() -> int:
    """The solver's overflow bits that flag an exhausted iteration budget, not a capacity overflow.

    A fixed budget (the RL setting) often ends before convergence; the step is still valid, so these bits are dropped
    from :attr:`Simulator.overflow`. (MuJoCo-Warp is imported here, not with the module, to keep imports fast.)
    """
    from mujoco_warp import OverflowType

    return int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)


@wp.kernel
def _accumulate_overflow(
    # In:
    step_overflow_in: wp.array[wp.int32],
    ignored_bits: int,
    # Out:
    overflow_out: wp.array[wp.int32],
):
    world = wp.tid()
    overflow_out[world] = overflow_out[world] | (step_overflow_in[world] & ~ignored_bits)


@wp.kernel
def _masked_reset(
    # In:
    world_mask_in: wp.array[wp.bool],
    joint_q_in: wp.array2d[float],
    joint_qd_in: wp.array2d[float],
    # Out:
    joint_q_out: wp.array2d[float],
    joint_qd_out: wp.array2d[float],
    joint_target_q_out: wp.array2d[float],
    articulation_mask_out: wp.array[wp.bool],
    solver_world_mask_out: wp.array[wp.bool],
    feet_force_out: wp.array2d[wp.vec3],
):
    world, k = wp.tid()
    selected = world_mask_in[world]
    if k == 0:
        articulation_mask_out[world] = selected
        solver_world_mask_out[world] = selected
    if not selected:
        return
    if k < feet_force_out.shape[1]:
        feet_force_out[world, k] = wp.vec3(0.0)
    if k < joint_q_out.shape[1]:
        joint_q_out[world, k] = joint_q_in[world, k]
        if k >= ROOT_COORD_COUNT:
            joint_target_q_out[world, k] = joint_q_in[world, k]
    if k < joint_qd_out.shape[1]:
        joint_qd_out[world, k] = joint_qd_in[world, k]


class Simulator:
    """N G1 worlds, their state and PD control, stepped one control step at a time.

    Attributes:
        model: The Newton model (all worlds).
        layout: Per-world index maps.
        state: The one state (the solver steps it in place).
        control: PD targets: ``control.joint_target_q`` in the coordinate layout (7 free-base slots unused).
        overflow: Per-world OR of the solver's overflow bitmask over the last control step, without
            :func:`convergence_bits`, shape [world_count].
        feet_force: Contact force on each foot [N], world frame, shape [world_count * 2], rows
            ``[w0 left, w0 right, w1 left, ...]``, from the last substep.
    """

    def __init__(self, config: SimConfig, *, device: str | None = None):
        import newton
        from newton.sensors import SensorContact

        self.config = config
        self.device = wp.get_device(device)
        self.model, self.layout = build_model(config, device=self.device)
        self.world_count = config.world_count
        self.solver = newton.solvers.SolverMuJoCo(
            self.model, njmax=config.njmax, nconmax=config.nconmax,
            iterations=config.iterations, ls_iterations=config.ls_iterations,
        )
        # MuJoCo-Warp would printf an exhausted iteration budget from every world every substep. Capacity overflows
        # still print, and the guards count them per world.
        self._convergence_bits = convergence_bits()
        self.solver.mjw_model.opt.warn_overflow &= ~self._convergence_bits
        self.state = self.model.state()
        self.control = self.model.control()
        newton.eval_fk(self.model, self.state.joint_q, self.state.joint_qd, self.state)

        feet = [f"*/{self.layout.body_names[i]}" for i in self.layout.feet_body_indices]
        self._feet_sensor = SensorContact(self.model, sensing_bodies=feet, request_contact_attributes=False)
        pipeline = newton.CollisionPipeline(
            self.model, rigid_contact_max=self.solver.get_max_contact_count(), soft_contact_max=0
        )
        self._contacts = pipeline.contacts()
        kinds = {self.solver.ObservableKind.OVERFLOW}
        self._observe_overflow = self.solver.observables(kinds)
        self._observe_last = self.solver.observables(
            kinds | set(self._feet_sensor.solver_observable_kinds), contacts=self._contacts
        )
        self.overflow = wp.zeros(self.world_count, dtype=wp.int32, device=self.device)
        self.feet_force = self._feet_sensor.total_force

        self._articulation_mask = wp.zeros(self.model.articulation_count, dtype=wp.bool, device=self.device)
        self._solver_world_mask = wp.zeros(self.world_count + 1, dtype=wp.bool, device=self.device)
        self._graph = None

    # Stepping -------------------------------------------------------------------------------------------------

    def control_step(self) -> None:
        """Launch the Warp work of one control step: ``decimation`` substeps, overflow bits, feet forces.

        Only Warp launches on preallocated arrays, so it can be recorded in a graph: :meth:`capture` records it alone,
        :class:`unitracker.env.TrackingEnv` inside its own step. :meth:`step` replays the recording.
        """
        self.overflow.zero_()
        dt = self.config.physics_dt
        for substep in range(self.config.decimation):
            last = substep == self.config.decimation - 1
            observables = self._observe_last if last else self._observe_overflow
            self.state.clear_forces()
            self.solver.step(self.state, self.state, self.control, self._contacts if last else None, dt,
                             observables=observables)
            wp.launch(_accumulate_overflow, dim=self.world_count, inputs=[observables.overflow, self._convergence_bits],
                      outputs=[self.overflow], device=self.device)
        self._feet_sensor.update(self.state, self._contacts, observables=self._observe_last)

    def capture(self) -> None:
        """Record the control step as a graph; later :meth:`step` calls replay it.

        Any array the step reads must not be replaced afterwards (write into it instead); replacing one means
        capturing again.
        """
        with wp.ScopedCapture(device=self.device) as capture:
            self.control_step()
        self._graph = capture.graph

    def step(self) -> None:
        """Advance one control step (``decimation`` physics steps) with the current PD targets.

        Raises:
            RuntimeError: in strict mode, when any world overflowed ``njmax`` or ``nconmax`` during the step.
        """
        if self._graph is not None:
            wp.capture_launch(self._graph)
        else:
            self.control_step()
        if self.config.strict:
            self.raise_on_overflow()

    def raise_on_overflow(self) -> None:
        """Raise if any world overflowed during the last control step (one host sync).

        Raises:
            RuntimeError: naming the worlds, the overflow bits and the capacities in use.
        """
        bits = self.overflow.numpy()
        worlds = np.flatnonzero(bits)
        if worlds.size:
            raise RuntimeError(
                f"capacity overflow in {worlds.size} of {self.world_count} worlds (first: {worlds[:8].tolist()}, "
                f"bits {[hex(b) for b in bits[worlds[:8]]]}): raise SimConfig.nconmax (now {self.config.nconmax}) "
                f"or SimConfig.njmax (now {self.config.njmax})"
            )

    # Resets ---------------------------------------------------------------------------------------------------

    def reset_worlds(self, world_mask: wp.array, joint_q: wp.array, joint_qd: wp.array) -> None:
        """Set the selected worlds to the given joint state and clear their solver buffers.

        Unselected worlds are left bitwise unchanged. The selected worlds get ``joint_q``/``joint_qd``, PD targets
        equal to their new joint positions, body poses by forward kinematics, zeroed MuJoCo warm-start, applied
        forces, controls and activations, and a zero feet contact force until the next step measures one. Only Warp
        launches: safe to record in a graph.

        Args:
            world_mask: Worlds to reset, shape [world_count], bool.
            joint_q: New joint coordinates, shape [world_count, 30] (root position [m], root quaternion xyzw,
                23 hinge angles [rad]); only selected rows are read.
            joint_qd: New joint velocities, shape [world_count, 29] (root COM linear velocity [m/s] and angular
                velocity [rad/s], world frame, then 23 hinge rates [rad/s]); only selected rows are read.
        """
        import newton

        n, nq, nqd = self.world_count, self.layout.joint_coord_count, self.layout.joint_dof_count
        wp.launch(
            _masked_reset, dim=(n, max(nq, nqd)),
            inputs=[world_mask, joint_q, joint_qd],
            outputs=[self.state.joint_q.reshape((n, nq)), self.state.joint_qd.reshape((n, nqd)),
                     self.control.joint_target_q.reshape((n, nq)), self._articulation_mask, self._solver_world_mask,
                     self.feet_force.reshape((n, self.feet_force.shape[0] // n))],
            device=self.device,
        )
        newton.eval_fk(self.model, self.state.joint_q, self.state.joint_qd, self.state, mask=self._articulation_mask)
        self.solver.reset(self.state, world_mask=self._solver_world_mask, flags=0)

    # Views ----------------------------------------------------------------------------------------------------

    def torch_views(self):
        """Zero-copy torch views of the state and the PD targets (see :class:`unitracker.sim.views.SimViews`)."""
        from unitracker.sim.views import SimViews

        return SimViews.of(self)

    def describe(self) -> str:
        """One line naming the device, the world count and the solver settings."""
        return f"{self.world_count} G1 worlds on {self.device}: {self.config.solver_settings()}"
