"""The tracking environment: N G1s following reference motions, every per-env computation a Warp kernel.

One control step, recorded once as a graph and replayed:

1. non-finite actions flagged and zeroed, actions -> PD targets (delay line), torque noise and pushes (dynamics
   randomisation);
2. ``decimation`` physics substeps with overflow accounting (:class:`unitracker.sim.Simulator`);
3. episode counters, motion time + dt, the reference window at the new time;
4. robot state (link-origin velocities, finite guard), done reasons, rewards;
5. teacher and critic observations for every env, copied to the terminal buffers;
6. masked reset of the done envs: start draws (adaptive sampler), reference window, reference state
   initialisation, FK and solver buffers, per-env buffers; their observations again;
7. proprio history (refilled for reset envs) and the student observation.

Torch sees every buffer through views created once (no copies). The policy writes :attr:`TrackingEnv.action`
(or passes actions to :meth:`step`, which copies them in).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from unitracker import robot
from unitracker.env.config import EnvConfig
from unitracker.env.sampler import MotionSampler
from unitracker.kernels import actions as actions_k
from unitracker.kernels import observations as obs_k
from unitracker.kernels import randomization as dr_k
from unitracker.kernels import reset as reset_k
from unitracker.kernels.reference import ReferenceBuffers, advance_reference_time, update_reference
from unitracker.kernels.rewards import REWARD_TERM_NAMES, reward_sigmas, reward_weights, update_rewards
from unitracker.kernels.state import RobotState, update_robot_state
from unitracker.kernels.terminations import INVALID_BITS, DoneReason, update_terminations
from unitracker.motion.library import MotionLibrary
from unitracker.sim import Simulator

__all__ = ["TrackingEnv"]

_NAMED_ENVS = 8  # envs a strict-mode error names


class TrackingEnv:
    """Vectorised G1 motion tracking (rsl_rl-like contract; time-outs are truncations, not failures).

    Attributes:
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
        self.joint_count = len(robot.ACTUATED_JOINT_NAMES)
        self.obs_layout = config.obs_layout
        self.reference = ReferenceBuffers(n, config=config.reference, device=d)
        self.sampler = MotionSampler(library, n, config=config.sampler, device=d)
        self.robot = RobotState(n, layout.body_count, d)

        def ints(values):
            return wp.array(np.asarray(values, dtype=np.int32), dtype=wp.int32, device=d)

        def floats(values):
            return wp.array(np.asarray(values, dtype=np.float32), dtype=wp.float32, device=d)

        self._actuated_index = ints(robot.actuated_indices())
        self._keypoint_index = ints(layout.keypoint_body_indices)
        self._feet_index = ints(layout.feet_body_indices)
        self._default_pos = floats([robot.DEFAULT_JOINT_POS.get(j, 0.0) for j in robot.ACTUATED_JOINT_NAMES])
        self._action_scale = floats([robot.ACTION_SCALE[j] * config.action.scale_multiplier
                                     for j in robot.ACTUATED_JOINT_NAMES])
        self._reward_weight = floats(reward_weights(config.reward))
        self._reward_sigma = floats(reward_sigmas(config.reward))
        self._curriculum = floats([config.penalty_scale])
        level = config.obs.noise_level
        self._noise_scale = floats([level * s for s in config.obs.noise_scales])

        j, e = self.joint_count, n
        self._action = wp.zeros((e, j), dtype=float, device=d)
        self._action_finite = wp.ones(e, dtype=wp.bool, device=d)
        self._clipped_action = wp.zeros((e, j), dtype=float, device=d)
        self._last_action = wp.zeros((e, j), dtype=float, device=d)
        self._action_line = wp.zeros((e, config.action.max_delay_steps + 1, j), dtype=float, device=d)
        self._action_delay = wp.zeros(e, dtype=wp.int32, device=d)
        self._episode_step = wp.zeros(e, dtype=wp.int32, device=d)
        self._step_count = wp.zeros(1, dtype=wp.int32, device=d)
        self._history = wp.zeros((e, config.obs.history_length, self.obs_layout.proprio_size), dtype=float, device=d)
        self._history_head = wp.zeros(e, dtype=wp.int32, device=d)
        self._teacher = wp.zeros((e, self.obs_layout.teacher_size), dtype=float, device=d)
        self._critic = wp.zeros((e, self.obs_layout.critic_size), dtype=float, device=d)
        self._student = wp.zeros((e, self.obs_layout.student_size), dtype=float, device=d)
        self._terminal_teacher = wp.zeros_like(self._teacher)
        self._terminal_critic = wp.zeros_like(self._critic)
        self._reward = wp.zeros(e, dtype=float, device=d)
        self._reward_terms = wp.zeros((e, len(REWARD_TERM_NAMES)), dtype=float, device=d)
        self._keypoint_distance = wp.zeros(e, dtype=float, device=d)
        self._done_reason = wp.zeros(e, dtype=wp.int32, device=d)
        self._terminated = wp.zeros(e, dtype=wp.bool, device=d)
        self._truncated = wp.zeros(e, dtype=wp.bool, device=d)
        self._valid = wp.ones(e, dtype=wp.bool, device=d)
        self._reset_mask = wp.zeros(e, dtype=wp.bool, device=d)
        self._all_envs = wp.ones(e, dtype=wp.bool, device=d)
        self._eager_mask = wp.zeros(e, dtype=wp.bool, device=d)
        self._no_envs = wp.zeros(e, dtype=wp.bool, device=d)
        self._reset_joint_q = wp.zeros((e, layout.joint_coord_count), dtype=float, device=d)
        self._reset_joint_qd = wp.zeros((e, layout.joint_dof_count), dtype=float, device=d)
        self._pending_randomization = wp.ones(e, dtype=wp.bool, device=d)
        self._draw_count = wp.zeros(e, dtype=wp.int32, device=d)
        self._privileged = wp.zeros((e, dr_k.PRIVILEGED_COUNT), dtype=float, device=d)
        self._mass_scale = wp.ones((e, layout.body_count), dtype=float, device=d)
        self._gain_scale = wp.ones((e, j, 2), dtype=float, device=d)

        model, shape2 = self.sim.model, (e, layout.body_count)
        self._joint_q = self.sim.state.joint_q.reshape((e, layout.joint_coord_count))
        self._joint_qd = self.sim.state.joint_qd.reshape((e, layout.joint_dof_count))
        self._joint_target_q = self.sim.control.joint_target_q.reshape((e, layout.joint_coord_count))
        self._joint_f = self.sim.control.joint_f.reshape((e, layout.joint_dof_count))
        self._body_com = model.body_com.reshape(shape2)
        self._feet_force = self.sim.feet_force.reshape((e, len(layout.feet_body_indices)))
        self._nominal = {
            "body_mass": wp.clone(model.body_mass).reshape(shape2),
            "body_inertia": wp.clone(model.body_inertia).reshape(shape2),
            "body_com": wp.clone(model.body_com).reshape(shape2),
            "joint_target_ke": wp.clone(model.joint_target_ke).reshape((e, -1)),
            "joint_target_kd": wp.clone(model.joint_target_kd).reshape((e, -1)),
            "joint_effort_limit": wp.clone(model.joint_effort_limit).reshape((e, -1)),
        }
        self._torso_index = robot.BODY_NAMES.index("torso_link")
        self._privileged.assign(np.tile(
            np.array([config.sim.friction, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0], dtype=np.float32), (e, 1)))

        self._graph = None

        view = wp.to_torch
        self.action = view(self._action)
        self.obs = {"teacher": view(self._teacher), "critic": view(self._critic), "student": view(self._student)}
        self.terminal_obs = {"teacher": view(self._terminal_teacher), "critic": view(self._terminal_critic)}
        self.reward, self.reward_terms = view(self._reward), view(self._reward_terms)
        self.done_reason, self.keypoint_distance = view(self._done_reason), view(self._keypoint_distance)
        self.terminated, self.truncated, self.valid = view(self._terminated), view(self._truncated), view(self._valid)
        self.episode_step = view(self._episode_step)
        self.curriculum = view(self._curriculum)
        self.apply_randomization()
        self.reset()

    # The step -------------------------------------------------------------------------------------------------

    def stages(self) -> list[tuple[str, callable]]:
        """The Warp work of one control step as named stages, in order (the profiler times them one by one)."""
        c = self.config

        def actions():
            actions_k.check_actions(self._action, self._action_finite)
            actions_k.apply_actions(self._default_pos, self._action_scale, c.action.clip, self._action,
                                    self._action_delay, self._episode_step, self._action_line,
                                    self._clipped_action, self._joint_target_q)
            if c.randomization.dynamics:
                dr_k.perturb(c.randomization, self._step_count, self._episode_step, self._joint_f, self._joint_qd)

        def reference():
            reset_k.advance_episode(self._episode_step, self._step_count)
            advance_reference_time(self.reference)
            update_reference(self.library, self.reference)

        def dones_and_rewards():
            update_robot_state(self.sim.model, self.sim.state, self.env_count, self.body_count, self.robot)
            update_terminations(self._keypoint_index, c.termination, self.robot, self._action_finite,
                                self.sim.overflow,
                                self._episode_step, self.reference, self._keypoint_distance, self._done_reason,
                                self._terminated, self._truncated, self._valid, self._reset_mask)
            update_rewards(self._reward_weight, self._reward_sigma, self._curriculum, self._keypoint_index,
                           self._feet_index, self._actuated_index, c.reward.contact_force_threshold, self.sim.model,
                           self.robot, self._joint_q, self._joint_qd, self._joint_target_q, self._feet_force,
                           self._clipped_action, self._last_action, self._done_reason, self.reference,
                           self._reward_terms, self._reward)
            wp.copy(self._last_action, self._clipped_action)

        def observations():
            self._observe_privileged(self._all_envs)
            # A non-finite env's rows are zeroed here, before its reset writes fresh ones, so no NaN reaches
            # learning and the first observation of its next episode is whole.
            obs_k.zero_invalid_rows(self._valid, self._teacher)
            obs_k.zero_invalid_rows(self._valid, self._critic)
            wp.copy(self._terminal_teacher, self._teacher)
            wp.copy(self._terminal_critic, self._critic)

        def resets():
            self.sampler.record_episodes(self._reset_mask, self._terminated)
            self._reset_envs(self._reset_mask)

        refilled = self._reset_mask if c.auto_reset else self._no_envs

        def student():
            self._observe_student(self._all_envs, refilled)

        stages = [("actions", actions), ("physics", self.sim.control_step), ("reference", reference),
                  ("dones_rewards", dones_and_rewards), ("observations", observations)]
        if c.auto_reset:
            stages.append(("resets", resets))
        return stages + [("student_obs", student)]

    def _control_step(self) -> None:
        for _, stage in self.stages():
            stage()

    def _observe_privileged(self, env_mask: wp.array) -> None:
        obs_k.teacher_observations(self._default_pos, self._actuated_index, env_mask, self.robot, self._joint_q,
                                   self._joint_qd, self._last_action, self.reference, self._teacher)
        obs_k.critic_observations(env_mask, self._teacher, self.robot, self._feet_force, self._privileged,
                                  self.reference.ref_time_left, self._critic)

    def _reset_envs(self, env_mask: wp.array, *, sample: bool = True) -> None:
        """Reference state initialisation of the envs of ``env_mask`` and their fresh observations."""
        if sample:
            self.sampler.sample(env_mask, self.reference.ref_clip_id, self.reference.ref_time)
        # Only the envs of the mask moved; every other env's window and robot state already match its state.
        update_reference(self.library, self.reference, env_mask=env_mask)
        reset_k.reference_joint_state(self._body_com, self._actuated_index, self.config.reset_height_offset,
                                      env_mask, self.reference, self._reset_joint_q, self._reset_joint_qd)
        self.sim.reset_worlds(env_mask, self._reset_joint_q, self._reset_joint_qd)
        reset_k.clear_env_buffers(env_mask, self._last_action, self._action_line, self._episode_step,
                                  self._pending_randomization)
        update_robot_state(self.sim.model, self.sim.state, self.env_count, self.body_count, self.robot,
                           env_mask=env_mask)
        self._observe_privileged(env_mask)

    def _observe_student(self, env_mask: wp.array, reset_mask: wp.array) -> None:
        """Push the proprio history of ``env_mask`` (refill it for ``reset_mask``) and write the student obs."""
        obs_k.push_history(self._default_pos, self._noise_scale, self.config.randomization.seed, env_mask,
                           reset_mask, self._step_count, self.robot, self._joint_q, self._joint_qd,
                           self._last_action, self._history, self._history_head)
        obs_k.student_observations(self._history, self._history_head, self.robot, self.reference, self._student)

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
        reasons = self._done_reason.numpy()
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
        mask, flags = self._pending_randomization, 0
        if r.asset:
            dr_k.draw_asset(r, self._torso_index, self.sim.layout.shape_count, self._nominal, self.sim.model, mask,
                            self._draw_count, self._privileged, self._mass_scale)
            flags |= newton.ModelFlags.SHAPE_PROPERTIES | newton.ModelFlags.BODY_INERTIAL_PROPERTIES
        if r.dynamics or r.delay:
            dr_k.draw_dynamics(r, self.config.action.max_delay_steps, self._nominal, self.sim.model, mask,
                               self._draw_count, self._action_delay, self._privileged, self._gain_scale)
            flags |= newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES
        dr_k.advance_draws(mask, self._draw_count)
        self.sim.solver.notify_model_changed(flags)
        self._pending_randomization.zero_()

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
        names = ("_action", "_last_action", "_action_line", "_action_delay", "_episode_step",
                 "_step_count", "_history", "_history_head", "_teacher", "_critic", "_student", "_reward",
                 "_reward_terms", "_done_reason", "_terminated", "_truncated", "_valid", "_reset_mask",
                 "_pending_randomization", "_draw_count", "_privileged", "_mass_scale", "_gain_scale", "_curriculum",
                 "_keypoint_distance")
        return arrays | {name.lstrip("_"): getattr(self, name) for name in names}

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
        update_robot_state(self.sim.model, self.sim.state, self.env_count, self.body_count, self.robot)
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

