"""The tracking environment: N G1s following reference motions, every per-env computation a Warp kernel.

One control step is recorded once as a graph and replayed. Its stages, in order:

1. non-finite actions flagged and zeroed; actions to PD targets through the delay line; torque noise and pushes
   (dynamics randomisation);
2. ``decimation`` physics substeps with overflow accounting (:class:`unitracker.sim.Simulator`);
3. episode counters, motion time + dt, the reference window at the new time;
4. robot state (link-origin velocities, finite guard), done reasons, rewards;
5. teacher and critic observations of every env, copied to the terminal buffers;
6. masked reset of the done envs: start draws (adaptive sampler), reference window, reference state initialisation,
   FK and solver buffers, per-env buffers, and their observations again;
7. the proprio history (refilled for reset envs) and the student observation.

The kernels read the env's :class:`unitracker.kernels.types.TrackingModel` and write its
:class:`unitracker.kernels.types.TrackingData`. Torch sees every buffer through views created once (no copies). The
policy writes :attr:`TrackingEnv.action`, or passes actions to :meth:`TrackingEnv.step`, which copies them in.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from unitracker.env.config import EnvConfig
from unitracker.env.sampler import MotionSampler
from unitracker.kernels import actions as actions_k
from unitracker.kernels import observations as obs_k
from unitracker.kernels import randomization as dr_k
from unitracker.kernels import reset as reset_k
from unitracker.layout import (
    PRIVILEGED_FRICTION,
    PRIVILEGED_KD_SCALE,
    PRIVILEGED_KP_SCALE,
    PRIVILEGED_MASS_SCALE,
    PRIVILEGED_SIZE,
    REWARD_TERM_NAMES,
)
from unitracker.kernels.reference import ReferenceBuffers, advance_reference_time, update_reference
from unitracker.kernels.rewards import update_rewards
from unitracker.kernels.state import RobotState, update_robot_state
from unitracker.kernels.terminations import INVALID_BITS, DoneReason, update_terminations
from unitracker.kernels.types import TrackingData, TrackingModel
from unitracker.motion.library import MotionLibrary
from unitracker.sim import Simulator

__all__ = ["TrackingEnv"]

_NAMED_ENVS = 8  # envs a strict-mode error names


class TrackingEnv:
    """Vectorised G1 motion tracking (rsl_rl-like contract; time-outs are truncations, not failures).

    Attributes:
        model: What the kernels read: indices, weights, widths, limits, per-world gains.
        data: The per-env buffers the kernels write.
        robot: The robot's link state in world frame.
        reference: The reference window of every env.
        sampler: The start sampler.
        nominal: The nominal model fields the randomisation draws from.
        obs: Live views ``{"teacher": [E, Dt], "critic": [E, Dc], "student": [E, Ds]}``.
        terminal_obs: Pre-reset ``teacher``/``critic`` observations of the envs done this step.
        reward: [E]; reward_terms: [E, 11] (:data:`REWARD_TERM_NAMES`); done_reason: [E] :class:`DoneReason` bits.
        terminated, truncated, valid: [E] bool.
        action: [E, 23] policy output buffer (write it, or pass actions to :meth:`step`).
    """

    def __init__(self, config: EnvConfig, library: MotionLibrary, *, device: str | None = None):
        self.config = config
        self.library = library
        self.sim = Simulator(config.sim, device=device)
        self.device = self.sim.device
        if library.device != self.device:
            raise ValueError(f"motion library on {library.device}, env on {self.device}")
        d, n = self.device, config.env_count
        layout = self.sim.layout
        self.env_count, self.body_count = n, layout.body_count
        self.joint_count = len(layout.actuated_joint_names)
        self.obs_layout = config.obs_layout
        self.reference = ReferenceBuffers(n, config=config.reference, device=d)
        self.sampler = MotionSampler(library, n, config=config.sampler, device=d)
        self.robot = RobotState(n, layout.body_count, d)
        sim, per_world = self.sim, (n, -1)
        self.model = TrackingModel.from_config(config, sim.model)
        self.data = TrackingData.allocate(
            self.obs_layout, n, d, max_delay=config.action.max_delay_steps,
            joint_q=sim.state.joint_q.reshape(per_world), joint_qd=sim.state.joint_qd.reshape(per_world),
            joint_target_q=sim.control.joint_target_q.reshape(per_world),
            joint_f=sim.control.joint_f.reshape(per_world), feet_force=sim.feet_force.reshape(per_world),
            overflow=sim.overflow)
        self.nominal = dr_k.NominalModel.copy_of(sim.model, n, layout.shape_count)
        unrandomized = np.zeros(PRIVILEGED_SIZE, dtype=np.float32)  # no COM offset, no delay
        unrandomized[PRIVILEGED_FRICTION] = config.sim.friction
        unrandomized[[PRIVILEGED_MASS_SCALE, PRIVILEGED_KP_SCALE, PRIVILEGED_KD_SCALE]] = 1.0
        self.data.privileged.assign(np.tile(unrandomized, (n, 1)))

        self._terminal_teacher = wp.zeros_like(self.data.teacher)
        self._terminal_critic = wp.zeros_like(self.data.critic)
        self._all_envs = wp.ones(n, dtype=wp.bool, device=d)
        self._eager_mask = wp.zeros(n, dtype=wp.bool, device=d)
        self._no_envs = wp.zeros(n, dtype=wp.bool, device=d)
        self._graph = None

        view, data = wp.to_torch, self.data
        self.action = view(data.action)
        self.obs = {"teacher": view(data.teacher), "critic": view(data.critic), "student": view(data.student)}
        self.terminal_obs = {"teacher": view(self._terminal_teacher), "critic": view(self._terminal_critic)}
        self.reward, self.reward_terms = view(data.reward), view(data.reward_terms)
        self.done_reason, self.keypoint_distance = view(data.done_reason), view(data.keypoint_distance)
        self.terminated, self.truncated, self.valid = view(data.terminated), view(data.truncated), view(data.valid)
        self.episode_step = view(data.episode_step)
        self.curriculum = view(self.model.curriculum)
        self.apply_randomization()
        self.reset()

    # The step -------------------------------------------------------------------------------------------------

    def stages(self) -> list[tuple[str, callable]]:
        """The Warp work of one control step as named stages, in order (the profiler times them one by one)."""
        c, m, d, robot, reference = self.config, self.model, self.data, self.robot, self.reference

        def actions():
            actions_k.check_actions(d)
            actions_k.apply_actions(m, d)
            if c.randomization.dynamics:
                dr_k.perturb(c.randomization, d)

        def advance_reference():
            reset_k.advance_episode(d)
            advance_reference_time(reference)
            update_reference(self.library, reference)

        def dones_and_rewards():
            update_robot_state(self.sim.model, self.sim.state, robot)
            update_terminations(m, d, robot, reference)
            update_rewards(m, d, robot, reference)
            wp.copy(d.last_action, d.clipped_action)

        def observations():
            self._observe_privileged(self._all_envs)
            # A non-finite env's rows are zeroed here, before its reset writes fresh ones, so no NaN reaches
            # learning and the first observation of its next episode is whole.
            obs_k.zero_invalid_rows(d.valid, d.teacher)
            obs_k.zero_invalid_rows(d.valid, d.critic)
            wp.copy(self._terminal_teacher, d.teacher)
            wp.copy(self._terminal_critic, d.critic)

        def resets():
            self.sampler.record_episodes(d.reset_mask, d.terminated)
            self._reset_envs(d.reset_mask)

        refilled = d.reset_mask if c.auto_reset else self._no_envs

        def student():
            self._observe_student(self._all_envs, refilled)

        stages = [("actions", actions), ("physics", self.sim.control_step), ("reference", advance_reference),
                  ("dones_rewards", dones_and_rewards), ("observations", observations)]
        if c.auto_reset:
            stages.append(("resets", resets))
        return stages + [("student_obs", student)]

    def _control_step(self) -> None:
        for _, stage in self.stages():
            stage()

    def _observe_privileged(self, env_mask: wp.array) -> None:
        obs_k.teacher_observations(self.model, self.data, self.robot, self.reference, env_mask)
        obs_k.critic_observations(self.data, self.robot, self.reference, env_mask)

    def _reset_envs(self, env_mask: wp.array, *, sample: bool = True) -> None:
        """Reference state initialisation of the envs of ``env_mask`` and their fresh observations."""
        d = self.data
        if sample:
            self.sampler.sample(env_mask, self.reference.ref_clip_id, self.reference.ref_time)
        # Only the envs of the mask moved; every other env's window and robot state already match its state.
        update_reference(self.library, self.reference, env_mask=env_mask)
        reset_k.reference_joint_state(self.model, d, self.reference, env_mask)
        self.sim.reset_worlds(env_mask, d.reset_joint_q, d.reset_joint_qd)
        reset_k.clear_env_buffers(d, env_mask)
        update_robot_state(self.sim.model, self.sim.state, self.robot, env_mask=env_mask)
        self._observe_privileged(env_mask)

    def _observe_student(self, env_mask: wp.array, reset_mask: wp.array) -> None:
        """Push the proprio history of ``env_mask`` (refill it for ``reset_mask``) and write the student obs."""
        obs_k.push_history(self.model, self.data, self.robot, env_mask, reset_mask)
        obs_k.student_observations(self.data, self.robot, self.reference)

    def _record(self) -> None:
        with wp.ScopedCapture(device=self.device) as capture:
            self._control_step()
        self._graph = capture.graph

    def step(self, actions=None):
        """Advance every env one control step.

        Args:
            actions: Policy output, [E, 23] torch tensor (copied into :attr:`action`), or None to use
                :attr:`action` as it stands.

        Returns:
            ``(obs, reward, terminated, truncated, info)``: live views; ``info`` holds ``valid``, ``done_reason``,
            ``reward_terms``, ``keypoint_distance`` and ``terminal_obs``.

        Raises:
            RuntimeError: in strict mode (``SimConfig.strict``), when an env overflowed, went non-finite or was given
                a non-finite action (naming the envs and their reasons).
        """
        if actions is not None:
            self.action.copy_(actions)
        if self._graph is None:
            self._record()
        wp.capture_launch(self._graph)
        if self.config.sim.strict:
            self._raise_on_invalid()
        return self.obs, self.reward, self.terminated, self.truncated, self.info

    @property
    def info(self) -> dict:
        return {"valid": self.valid, "done_reason": self.done_reason, "reward_terms": self.reward_terms,
                "keypoint_distance": self.keypoint_distance, "terminal_obs": self.terminal_obs}

    def _raise_on_invalid(self) -> None:
        reasons = self.data.done_reason.numpy()
        bad = np.flatnonzero(reasons & int(INVALID_BITS))
        if bad.size:
            named = ", ".join(f"env {i}: {(DoneReason(int(reasons[i])) & DoneReason(int(INVALID_BITS))).name}"
                              for i in bad[:_NAMED_ENVS])
            more = ", ..." if bad.size > _NAMED_ENVS else ""
            raise RuntimeError(f"{bad.size} envs invalid this step ({named}{more})")

    def reset(self):
        """Reset every env (new starts from the sampler) and return the observations."""
        self._reset_envs(self._all_envs)
        self._observe_student(self._all_envs, self._all_envs)
        return self.obs

    def reset_envs(self, env_ids, *, clip_ids=None, start_times=None) -> None:
        """Reset the given envs now (eagerly, between steps); every other env is left bitwise unchanged.

        Args:
            env_ids: Envs to reset.
            clip_ids: Library clip index per env to start (with ``start_times``, seconds, default 0); None
                draws starts from the sampler.
        """
        env_ids = np.asarray(env_ids, dtype=np.int64)
        mask = np.zeros(self.env_count, dtype=bool)
        mask[env_ids] = True
        self._eager_mask.assign(mask)
        if clip_ids is None:
            self._reset_envs(self._eager_mask)
        else:
            clip_id = self.reference.ref_clip_id.numpy().copy()
            time = self.reference.ref_time.numpy().copy()
            clip_id[env_ids] = np.asarray(clip_ids, dtype=np.int32)
            time[env_ids] = 0.0 if start_times is None else np.asarray(start_times, dtype=np.float64)
            self.reference.ref_clip_id.assign(clip_id)
            self.reference.ref_time.assign(time)
            self._reset_envs(self._eager_mask, sample=False)
        self._observe_student(self._eager_mask, self._eager_mask)
        self._eager_mask.zero_()

    # Between rollouts -----------------------------------------------------------------------------------------

    def apply_randomization(self) -> None:
        """Re-draw the model-field randomisation of every env reset since the last call, and notify the solver.

        Eager (outside the captured step): the solver must be told of model changes. Call it once per rollout.
        """
        import newton

        r = self.config.randomization
        if not (r.asset or r.dynamics or r.delay):
            return
        d, mask, flags = self.data, self.data.pending_randomization, 0
        if r.asset:
            dr_k.draw_asset(r, self.nominal, self.sim.model, d, mask)
            flags |= newton.ModelFlags.SHAPE_PROPERTIES | newton.ModelFlags.BODY_INERTIAL_PROPERTIES
        if r.dynamics or r.delay:
            dr_k.draw_dynamics(r, self.nominal, self.sim.model, d, mask)
            flags |= newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES
        dr_k.advance_draws(mask, d.draw_count)
        self.sim.solver.notify_model_changed(flags)
        mask.zero_()

    # Checkpointing ---------------------------------------------------------------------------------------------

    def _state_arrays(self) -> dict[str, wp.array]:
        """Every array that carries the env from one step to the next (physics, solver warm start, randomised
        model fields, motion time, delay line, history, counters, current observations)."""
        sim, model = self.sim, self.sim.model
        arrays = {
            "joint_q": sim.state.joint_q, "joint_qd": sim.state.joint_qd, "body_q": sim.state.body_q,
            "body_qd": sim.state.body_qd, "joint_target_q": sim.control.joint_target_q,
            "joint_f": sim.control.joint_f, "qacc_warmstart": sim.solver.mjw_data.qacc_warmstart,
            "shape_material_mu": model.shape_material_mu, "body_mass": model.body_mass,
            "body_inv_mass": model.body_inv_mass, "body_inertia": model.body_inertia,
            "body_inv_inertia": model.body_inv_inertia, "body_com": model.body_com,
            "joint_target_ke": model.joint_target_ke, "joint_target_kd": model.joint_target_kd,
            "joint_effort_limit": model.joint_effort_limit,
        }
        reference = self.reference
        arrays |= {name: getattr(reference, name) for name in vars(reference) if isinstance(getattr(reference, name),
                                                                                          wp.array)}
        names = ("action", "last_action", "action_line", "action_delay", "episode_step", "step_count", "history",
                 "history_head", "teacher", "critic", "student", "reward", "reward_terms", "done_reason",
                 "terminated", "truncated", "valid", "reset_mask", "pending_randomization", "draw_count",
                 "privileged", "mass_scale", "gain_scale", "curriculum", "keypoint_distance")
        return arrays | {name: getattr(self.model if name == "curriculum" else self.data, name) for name in names}

    def state_dict(self) -> dict:
        """The env's whole dynamic state as NumPy arrays, plus the sampler's: enough to continue bitwise."""
        state = {name: array.numpy().copy() for name, array in self._state_arrays().items()}
        return {"arrays": state, "sampler": self.sampler.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` into this env's arrays (same config), then notify the solver of the model."""
        import newton

        arrays = self._state_arrays()
        missing = sorted(set(arrays) - set(state["arrays"]))
        if missing:
            raise KeyError(f"env state lacks {missing}")
        for name, array in arrays.items():
            value = state["arrays"][name]
            if tuple(value.shape) != tuple(array.numpy().shape):
                raise ValueError(f"env state {name!r} has shape {value.shape}, this env {array.numpy().shape}")
            array.assign(value)
        # The robot state is derived from the restored body state; resets re-derive it only for the envs they reset.
        update_robot_state(self.sim.model, self.sim.state, self.robot)
        self.sampler.load_state_dict(state["sampler"])
        self.sim.solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES
                                             | newton.ModelFlags.BODY_INERTIAL_PROPERTIES
                                             | newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES)

    def set_penalty_scale(self, scale: float) -> None:
        """Set the curriculum scale of the regularisation and penalty rewards (no recapture needed)."""
        self.curriculum.fill_(float(scale))

    @property
    def reward_term_names(self) -> tuple[str, ...]:
        return REWARD_TERM_NAMES

