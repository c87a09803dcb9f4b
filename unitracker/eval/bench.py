"""Benchmarks: throughput of the G1 simulation, the tracking environment, the reference sampler and PPO.

``physics``: the captured control step alone (4 MuJoCo-Warp substeps, overflow accounting), every robot holding its
default pose under PD. ``env``: the full captured tracking step (all kernels, zero actions, resets included) *and*
physics-only on a simulator of the same settings, measured in the same run, with a per-stage breakdown (each stage
run eagerly between device syncs) and, on CUDA, the time of every kernel, and all stages but the physics replayed as
one graph on the env's own state (with no physics, few envs reset: the env's own cost when resets are rare; what is
left of the full step is ``physics_share_of_env_step``). Zero actions make every robot fall, so every env resets
every few steps: the worst case of the reset stages. With ``--checkpoint`` the same env is also stepped with a trained
policy's actions (computed outside the timed step, which is timed between syncs), the training regime of tracking
robots and rare resets; its ratio is to the same physics-only run, and physics-only with robots standing under stiff
PD (``physics`` mode's setting, two feet in contact as in tracking) is printed beside it; then the same steps are
timed in three parts (the stages before the physics, the physics, the stages after: one graph each, CUDA events
between), which splits the step into the physics of the very states the env visits and the env's own kernels, so
the physics share is the env step's rate over physics alone in those states. For each of these regimes the solver's
load is printed too (constraint rows, contacts and iterations per world, :class:`SolverLoad`): what makes the same
physics cost more in one set of states than another. ``reference``: the reference-window kernel and time advance
(k future frames) over the default dataset. ``ppo``: the teacher's PPO
iteration on the env (the stage-1 networks and defaults, from ``--checkpoint``'s weights when given): its rollout
(policy, env steps and storage) and its update timed apart, both with float32 and with TF32 matmuls, beside
the same env stepped by the same policy alone (the policy outside the timed steps), so that the PPO samples/s of
training compare with the env-only rate at the same env count.
Env-steps count robots: 4096 envs stepped once make 4096 env-steps. :func:`run_benchmark` prints a table and returns
the measurements. A benchmark prints measurements; it never passes or fails.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np
import warp as wp

from unitracker.learn.ppo import PPOConfig
from unitracker.motion.dataset import DatasetConfig
from unitracker.sim import SimConfig, Simulator

__all__ = ["BenchConfig", "Mode", "SolverLoad", "measure_env", "measure_physics", "measure_policy_env", "measure_ppo",
           "measure_reference", "run_benchmark", "split_step", "train_library"]

Mode = Literal["physics", "env", "reference", "ppo"]
"""What a measured step contains (see the module docstring)."""


@dataclass(frozen=True)
class BenchConfig:
    """How long and with which settings each world count is measured."""

    steps: int = 200
    """Timed control steps per world count."""
    warmup_steps: int = 20
    """Untimed control steps before timing (graph upload, contact settling)."""
    profile_steps: int = 10
    """Eager steps of the per-stage (and per-kernel) breakdown in ``env`` mode."""
    gain_scale: float = 10.0
    """PD gain multiplier in ``physics`` mode; stiff gains keep robots standing, so contacts match tracking."""
    future_count: int = 5
    """Future reference frames in ``reference`` mode."""
    iterations: int = 3
    """Timed PPO iterations (rollouts, and updates per precision) per world count in ``ppo`` mode."""
    profile_ppo: bool = False
    """``ppo`` mode: also print torch's profile of one rollout and one update (TF32), the operators that took the
    most device time (CPU time on the CPU), to see where the iteration's time beyond the env's goes."""
    ppo: PPOConfig = PPOConfig()
    """The learner of ``ppo`` mode (``--ppo.no-cuda-graph``: its rollout and update work launched eagerly, not
    replayed from CUDA graphs)."""
    sim: SimConfig = SimConfig()
    """Physics settings (``world_count`` is overridden by the measured world counts)."""


def _used_mb(device) -> float | None:
    if device.is_cpu:
        return None
    if device.is_mempool_enabled:
        return wp.get_mempool_used_mem_current(device) / 2**20
    return (device.total_memory - device.free_memory) / 2**20


def _timed(step, steps: int, device) -> float:
    wp.synchronize_device(device)
    start = time.perf_counter()
    for _ in range(steps):
        step()
    wp.synchronize_device(device)
    return time.perf_counter() - start


class SolverLoad:
    """What the MuJoCo-Warp solver had to do at the last substep of the control steps it observes, per world: its
    constraint rows (``nefc``, of ``njmax``), contacts (of ``nconmax``) and iterations (of ``iterations``). The
    physics' cost follows them, so they tell why the same solver runs slower in one set of states than in another.
    The solver iterates until its last world has converged, so on a GPU the step's cost follows the largest
    iteration count over the worlds (``*_step_max_mean``: its mean over the observed steps) more than the mean.
    Each observation reads the device (a sync): call it outside timed steps."""

    def __init__(self):
        self.rows, self.contacts, self.iterations = [], [], []

    def observe(self, sim: Simulator) -> None:
        data = sim.solver.mjw_data
        n = sim.world_count
        contact_count = min(int(data.nacon.numpy()[0]), data.contact.worldid.shape[0])
        self.rows.append(data.nefc.numpy()[:n].copy())
        self.iterations.append(data.solver_niter.numpy()[:n].copy())
        self.contacts.append(np.bincount(data.contact.worldid.numpy()[:contact_count], minlength=n)[:n])

    def summary(self, prefix: str) -> dict:
        out = {}
        for name, values in (("constraint_rows", self.rows), ("contacts", self.contacts),
                             ("solver_iterations", self.iterations)):
            values = np.stack(values)  # [steps, worlds]
            out[f"{prefix}{name}_mean"] = float(values.mean())
            out[f"{prefix}{name}_step_max_mean"] = float(values.max(axis=1).mean())
            out[f"{prefix}{name}_max"] = int(values.max())
        return out


def measure_physics(config: BenchConfig, device: str, world_count: int, gain_scale: float) -> dict:
    """Time the captured physics-only control step at one world count."""
    device = wp.get_device(device)
    sim_config = dataclasses.replace(config.sim, world_count=world_count, gain_scale=gain_scale)
    before = _used_mb(device)
    sim = Simulator(sim_config, device=device)
    sim.capture()
    for _ in range(config.warmup_steps):
        sim.step()
    elapsed = _timed(sim.step, config.steps, device)
    used = _used_mb(device)
    load = SolverLoad()
    for _ in range(config.profile_steps):
        sim.step()
        load.observe(sim)
    result = {
        "num_envs": world_count,
        "physics_steps_per_s": world_count * config.steps * sim_config.decimation / elapsed,
        "control_steps_per_s": world_count * config.steps / elapsed,
        "ms_per_control_step": 1e3 * elapsed / config.steps,
        "gpu_mem_mb": None if used is None else used - before,
        "overflowed_worlds": int((sim.overflow.numpy() != 0).sum()),
        "solver_load": load.summary(""),
    }
    del sim
    gc.collect()
    return result


def train_library(dataset: DatasetConfig, device):
    """The motion library of the train split of ``dataset`` on ``device``."""
    from unitracker.motion.dataset import Split, default_dataset
    from unitracker.motion.library import MotionLibrary

    dataset = default_dataset(dataset)
    return MotionLibrary.from_clips(dataset.split_clips(Split.TRAIN), device=device)


def _time_env_kernels(env, steps: int, device) -> float:
    """Seconds per control step of every stage but the physics, recorded as one graph on CUDA (eager on the CPU).

    Replayed on the env's own state. No physics moves the robots, so after the first replay few envs reset: this is
    the env's own cost when resets are rare (the masked kernels still run over every env), as in tracking. The full
    step's time minus it bounds the physics in the states the env visits from above (fallen robots and their
    contacts included), which physics-only of a standing robot is not; the eager ``resets`` stage shows what frequent
    resets add.
    """
    kernels = [stage for name, stage in env.stages() if name != "physics"]

    def step():
        for stage in kernels:
            stage()

    if device.is_cuda:
        with wp.ScopedCapture(device=device) as capture:
            step()
        graph = capture.graph
        step = lambda: wp.capture_launch(graph)  # noqa: E731
    step()
    return _timed(step, steps, device) / steps


def _profile_env(env, steps: int, device, load: SolverLoad) -> tuple[dict, dict]:
    """Mean ms per stage over eager steps, and on CUDA the mean ms per kernel; ``load`` observes each step."""
    stage_ms: dict[str, float] = defaultdict(float)
    kernel_ms: dict[str, float] = defaultdict(float)
    if device.is_cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    for _ in range(steps):
        for name, stage in env.stages():
            wp.synchronize_device(device)
            start = time.perf_counter()
            stage()
            wp.synchronize_device(device)
            stage_ms[name] += 1e3 * (time.perf_counter() - start) / steps
            if name == "physics":
                load.observe(env.sim)
    if device.is_cuda:
        for record in wp.timing_end():
            kernel_ms[record.name[:80]] += record.elapsed / steps
    return dict(stage_ms), dict(sorted(kernel_ms.items(), key=lambda kv: -kv[1])[:20])


def measure_env(config: BenchConfig, device: str, world_count: int, library, *,
                checkpoint: Path | None = None) -> dict:
    """The full tracking step and, in the same run, physics-only with the same physics settings; with a
    ``checkpoint``, also the env stepped by its policy (:func:`measure_policy_env`)."""
    import torch

    from unitracker.env import TrackingEnv, teacher_env_config

    physics = measure_physics(config, device, world_count, gain_scale=config.sim.gain_scale)
    device = wp.get_device(device)
    env_config = teacher_env_config(world_count)
    env_config = dataclasses.replace(env_config, sim=dataclasses.replace(config.sim, world_count=world_count))
    before = _used_mb(device)
    env = TrackingEnv(env_config, library, device=device)
    zeros = torch.zeros_like(env.action)
    for _ in range(config.warmup_steps):
        env.step(zeros)
    elapsed = _timed(env.step, config.steps, device)
    used = _used_mb(device)
    load = SolverLoad()
    stage_ms, kernel_ms = _profile_env(env, config.profile_steps, device, load)
    kernels_s = _time_env_kernels(env, config.steps, device)
    env_rate = world_count * config.steps / elapsed
    tracking = {} if checkpoint is None else measure_policy_env(config, str(device), env, world_count,
                                                                physics["control_steps_per_s"], checkpoint)
    result = {
        "num_envs": world_count,
        "env_steps_per_s": env_rate,
        "physics_control_steps_per_s": physics["control_steps_per_s"],
        "env_over_physics": env_rate / physics["control_steps_per_s"],
        "ms_per_env_step": 1e3 * elapsed / config.steps,
        "ms_per_physics_step": physics["ms_per_control_step"],
        "ms_env_kernels": 1e3 * kernels_s,
        "physics_share_of_env_step": 1.0 - kernels_s * config.steps / elapsed,
        "gpu_mem_mb": None if used is None else used - before,
        "gpu_mem_mb_per_1k_envs": None if used is None else (used - before) * 1000 / world_count,
        "stage_ms": stage_ms,
        "kernel_ms": kernel_ms,
        **load.summary("env_"),
        **{f"physics_{k}": v for k, v in physics["solver_load"].items()},
        "njmax": config.sim.njmax,
        "nconmax": config.sim.nconmax,
        "solver_iteration_limit": config.sim.iterations,
        **tracking,
    }
    del env
    gc.collect()
    return result


def _time_policy_steps(env, act, obs, steps: int, device) -> tuple[float, int, dict]:
    """Step ``env`` ``steps`` times from ``obs`` with ``act``'s actions, each step timed between syncs (the policy
    outside). Returns the seconds in ``env.step``, the env-steps that ended an episode, and the last observation."""
    import torch

    elapsed, ended = 0.0, torch.zeros((), dtype=torch.int64, device=env.action.device)
    with torch.inference_mode():
        for _ in range(steps):
            actions = act(obs)
            wp.synchronize_device(device)
            start = time.perf_counter()
            obs, _, terminated, truncated, _ = env.step(actions)
            wp.synchronize_device(device)
            elapsed += time.perf_counter() - start
            ended += (terminated.bool() | truncated.bool()).sum()
    return elapsed, int(ended), obs


def split_step(env, device) -> list:
    """The env's control step as three callables: its stages before the physics, the physics, its stages after;
    each one captured graph, as the env's whole step is. Run in order they are :meth:`TrackingEnv.step` without the
    copy of the actions."""
    stages = env.stages()
    at = [name for name, _ in stages].index("physics")

    def sequence(part):
        def run():
            for _, stage in part:
                stage()
        return run

    graphs = []
    for call in (sequence(stages[:at]), sequence(stages[at:at + 1]), sequence(stages[at + 1:])):
        with wp.ScopedCapture(device=device) as capture:
            call()
        graphs.append(capture.graph)
    return [lambda graph=graph: wp.capture_launch(graph) for graph in graphs]


def _time_split_policy_steps(env, act, obs, steps: int, device, load: SolverLoad) -> tuple[float, float]:
    """Step ``env`` ``steps`` times from ``obs`` with ``act``'s actions, the physics and the env's own stages timed
    apart (CUDA events between the three graphs of :func:`split_step`). Returns the seconds in the physics and in
    the env's own stages: the physics of exactly the states the env visits, which no physics-only run reproduces.
    ``load`` observes the solver after each step, outside the marks (its counts are the physics' last substep's;
    the resets after the physics leave them alone)."""
    import torch

    parts = split_step(env, device)
    if device.is_cuda:
        marks = [wp.Event(device, enable_timing=True) for _ in range(len(parts) + 1)]
        mark = lambda k: wp.record_event(marks[k])  # noqa: E731
        seconds = lambda a, b: wp.get_event_elapsed_time(marks[a], marks[b]) / 1e3  # noqa: E731
    else:
        marks = [0.0] * (len(parts) + 1)
        mark = lambda k: marks.__setitem__(k, time.perf_counter())  # noqa: E731
        seconds = lambda a, b: marks[b] - marks[a]  # noqa: E731
    physics_s = own_s = 0.0
    with torch.inference_mode():
        for _ in range(steps):
            env.action.copy_(act(obs))
            wp.synchronize_device(device)
            mark(0)
            for k, part in enumerate(parts):
                part()
                mark(k + 1)
            wp.synchronize_device(device)
            load.observe(env.sim)  # after the last mark: its device reads must not fall between two marks
            physics_s += seconds(1, 2)
            own_s += seconds(0, 1) + seconds(2, 3)
            obs = env.obs
    return physics_s, own_s


def measure_policy_env(config: BenchConfig, device: str, env, world_count: int, physics_rate: float,
                       checkpoint: Path) -> dict:
    """The env stepped by the policy of ``checkpoint`` from a fresh reset: steps/s (each step timed between syncs,
    the policy outside) and its ratio to ``physics_rate`` (physics-only control steps/s of the same run), the
    fraction of env-steps that ended an episode, the physics and the env's own stages of further such steps timed
    apart, and physics-only with robots standing under stiff PD."""
    import torch

    from unitracker.eval.policies import policy_from_checkpoint

    act = policy_from_checkpoint(checkpoint, env)
    obs = env.reset()
    with torch.inference_mode():
        for _ in range(config.warmup_steps):
            obs = env.step(act(obs))[0]
    standing = partial(measure_physics, config, device, world_count, gain_scale=config.gain_scale)
    device = wp.get_device(device)
    elapsed, ended, obs = _time_policy_steps(env, act, obs, config.steps, device)
    load = SolverLoad()
    physics_s, own_s = _time_split_policy_steps(env, act, obs, config.steps, device, load)
    standing = standing()
    rate = world_count * config.steps / elapsed
    return {
        "policy_env_steps_per_s": rate,
        "policy_env_over_physics": rate / physics_rate,
        "standing_physics_control_steps_per_s": standing["control_steps_per_s"],
        "policy_episode_end_fraction": ended / (world_count * config.steps),
        "policy_ms_physics": 1e3 * physics_s / config.steps,
        "policy_ms_env_kernels": 1e3 * own_s / config.steps,
        "policy_physics_share_of_env_step": physics_s / (physics_s + own_s),
        **load.summary("policy_"),
        **{f"standing_{k}": v for k, v in standing["solver_load"].items()},
    }


def _profile_ppo(ppo, env, obs, device, rows: int = 15) -> None:
    """Print torch's operator tables of one rollout and one update (TF32 matmuls), by device time on CUDA."""
    import torch
    from torch.profiler import ProfilerActivity, profile

    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.is_cuda else [])
    sort_by = "self_cuda_time_total" if device.is_cuda else "self_cpu_time_total"
    precision = torch.backends.cuda.matmul.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = True
    try:
        for name, run in (("rollout", lambda: ppo.collect(env, obs)), ("update", ppo.update)):
            wp.synchronize_device(device)
            with profile(activities=activities) as profiler:
                run()
                wp.synchronize_device(device)
            print(f"torch profile of one {name} ({env.env_count} envs):")
            print(profiler.key_averages().table(sort_by=sort_by, row_limit=rows), flush=True)
    finally:
        torch.backends.cuda.matmul.allow_tf32 = precision


def measure_ppo(config: BenchConfig, device: str, world_count: int, library, *,
                checkpoint: Path | None = None) -> dict:
    """One stage-1 PPO iteration, its rollout and its update timed apart, and the env alone under the same policy
    (the networks and normalisers of a teacher ``checkpoint`` when given, else fresh ones)."""
    import torch

    from unitracker.env import TrackingEnv, teacher_env_config
    from unitracker.learn.checkpoint import load_checkpoint, teacher_layout
    from unitracker.learn.models import ActorCritic
    from unitracker.learn.ppo import PPO

    device = wp.get_device(device)
    env_config = teacher_env_config(world_count)
    env_config = dataclasses.replace(env_config, sim=dataclasses.replace(config.sim, world_count=world_count))
    env = TrackingEnv(env_config, library, device=device)
    torch_device = env.action.device
    learner = None
    if checkpoint is not None:
        learner = load_checkpoint(checkpoint, layout=teacher_layout(env.obs_layout), restore_global_rng=False).learner

    dims = (env.obs_layout.teacher_size, env.obs_layout.critic_size, env.joint_count)

    def make_ppo() -> PPO:
        actor_critic = ActorCritic(*dims, generator=torch.Generator().manual_seed(0), device=torch_device)
        ppo = PPO(actor_critic, world_count, config.ppo, device=torch_device)
        if learner is not None:
            ppo.actor_critic.load_state_dict(learner["actor_critic"])
            ppo.normalizers.load_state_dict(learner["normalizers"])
        return ppo

    samples = config.ppo.steps_per_env * world_count
    obs = env.reset()
    collect_s, update_s = {}, {}
    precision = (torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32)
    try:
        for name, tf32 in (("fp32", False), ("tf32", True)):  # the rollout's networks too run at the precision
            torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = tf32
            ppo = make_ppo()  # a learner per precision: a captured update keeps the matmul kernels of its capture
            for _ in range(2):  # warm-up: kernel compiles, env graph and update captures, cuBLAS's choice of kernels
                obs = ppo.collect(env, obs)
                ppo.update()
            collect_s[name] = 0.0
            for _ in range(config.iterations):
                wp.synchronize_device(device)
                start = time.perf_counter()
                obs = ppo.collect(env, obs)
                wp.synchronize_device(device)
                collect_s[name] += (time.perf_counter() - start) / config.iterations
            update_s[name] = _timed(ppo.update, config.iterations, device) / config.iterations
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = precision
    if config.profile_ppo:
        _profile_ppo(ppo, env, obs, device)
    env_steps = config.iterations * config.ppo.steps_per_env
    env_s = _time_policy_steps(env, ppo.act_inference, obs, env_steps, device)[0]
    env_rate = world_count * env_steps / env_s
    result = {"num_envs": world_count, "samples_per_iteration": samples, "env_steps_per_s": env_rate}
    for name, seconds in update_s.items():
        result[f"collect_samples_per_s_{name}"] = samples / collect_s[name]
        result[f"update_samples_per_s_{name}"] = samples / seconds
        result[f"ppo_samples_per_s_{name}"] = samples / (collect_s[name] + seconds)
        result[f"ppo_over_env_{name}"] = samples / (collect_s[name] + seconds) / env_rate
    del ppo, env
    gc.collect()
    return result


def measure_reference(config: BenchConfig, device: str, world_count: int, library) -> dict:
    """The reference-window kernel and time advance (``future_count`` future frames) over ``library``."""
    from unitracker.kernels.reference import measure_reference_throughput

    result = measure_reference_throughput(library, world_count, config.future_count, device, config.steps)
    return {"num_envs": world_count, **result}


def _physics_rows(r: dict, checkpoint: Path | None) -> list[str]:
    return [f"{r['num_envs']:>7} {r['physics_steps_per_s']:>16,.0f} {r['control_steps_per_s']:>16,.0f} "
            f"{r['ms_per_control_step']:>16.2f} {r['gpu_mem_mb'] or float('nan'):>8.0f}"]


def _env_rows(r: dict, checkpoint: Path | None) -> list[str]:
    rows = [f"{r['num_envs']:>7} {r['env_steps_per_s']:>14,.0f} {r['physics_control_steps_per_s']:>16,.0f} "
            f"{r['env_over_physics']:>6.2f} {r['gpu_mem_mb_per_1k_envs'] or float('nan'):>11.1f}",
            f"        env kernels (all but physics, one graph): {r['ms_env_kernels']:.3f} ms of "
            f"{r['ms_per_env_step']:.3f} ms per step; physics share {r['physics_share_of_env_step']:.2f}",
            "        stage ms: " + ", ".join(f"{k} {v:.3f}" for k, v in r["stage_ms"].items())]
    if checkpoint is not None:
        rows += [f"        with {checkpoint.name}: {r['policy_env_steps_per_s']:,.0f} env steps/s, "
                 f"ratio {r['policy_env_over_physics']:.2f} (physics with robots standing: "
                 f"{r['standing_physics_control_steps_per_s']:,.0f}/s), episodes ending on "
                 f"{100 * r['policy_episode_end_fraction']:.2f} % of env-steps",
                 f"        timed apart: physics {r['policy_ms_physics']:.3f} ms, env kernels "
                 f"{r['policy_ms_env_kernels']:.3f} ms per step; the env step runs at "
                 f"{r['policy_physics_share_of_env_step']:.2f} of physics alone in the same states"]
    regimes = [("physics-only", "physics_"), ("zero actions", "env_")]
    if checkpoint is not None:
        regimes += [(checkpoint.name, "policy_"), ("standing", "standing_")]
    rows.append(f"        solver per world at the last substep, mean / step's max / max (constraint rows of "
                f"{r['njmax']}, contacts of {r['nconmax']}, iterations of {r['solver_iteration_limit']}):")
    rows += [f"          {label:>14}: " + ", ".join(
        f"{r[f'{prefix}{name}_mean']:.1f} / {r[f'{prefix}{name}_step_max_mean']:.1f} / {r[f'{prefix}{name}_max']}"
        for name in ("constraint_rows", "contacts", "solver_iterations")) for label, prefix in regimes]
    return rows


def _ppo_rows(r: dict, checkpoint: Path | None) -> list[str]:
    return [f"{r['num_envs']:>7} {r['env_steps_per_s']:>10,.0f} " + " ".join(
        f"{r[f'{key}_{name}']:>{width},.{digits}f}"
        for key, width, digits in (("collect_samples_per_s", 12, 0), ("update_samples_per_s", 12, 0),
                                   ("ppo_samples_per_s", 10, 0), ("ppo_over_env", 11, 2))
        for name in ("fp32", "tf32"))]


def run_benchmark(mode: Mode, config: BenchConfig, *, device: str, env_counts: tuple[int, ...],
                  dataset: DatasetConfig = DatasetConfig(real=False), checkpoint: Path | None = None,
                  out: Callable[[str], None] = print) -> dict:
    """Measure ``mode`` at each of ``env_counts`` (``env``, ``reference`` and ``ppo`` modes on the train split of
    ``dataset``), writing a header and each world count's rows to ``out`` as soon as they
    are measured (a run cut short keeps them).

    Returns:
        ``{"device", "mode", "solver", "results": [one dict per world count]}``.
    """
    wp.init()
    device = wp.get_device(device)
    gain_scale = config.gain_scale if mode == "physics" else config.sim.gain_scale
    settings = dataclasses.replace(config.sim, gain_scale=gain_scale).solver_settings()
    if mode == "physics":
        measure = lambda n: measure_physics(config, str(device), n, config.gain_scale)  # noqa: E731
        header = [f"physics throughput on {device} ({settings})",
                  f"{'envs':>7} {'physics steps/s':>16} {'control steps/s':>16} {'ms/control step':>16} {'GPU MB':>8}"]
        rows = _physics_rows
    else:
        library = train_library(dataset, device)
        out(f"motion library: {library.describe()}")
        if mode == "env":
            measure = lambda n: measure_env(config, str(device), n, library, checkpoint=checkpoint)  # noqa: E731
            header = [f"env throughput on {device} ({settings})",
                      f"{'envs':>7} {'env steps/s':>14} {'physics steps/s':>16} {'ratio':>6} {'MB/1k envs':>11}"]
            rows = _env_rows
        elif mode == "ppo":
            measure = lambda n: measure_ppo(config, str(device), n, library, checkpoint=checkpoint)  # noqa: E731
            graphs = "CUDA graphs" if config.ppo.cuda_graph and device.is_cuda else "eager"
            header = [f"stage-1 PPO on {device} ({settings}; learner {graphs}), samples/s",
                      f"{'envs':>7} {'env only':>10} {'rollout fp32':>12} {'rollout tf32':>12} {'update fp32':>12} "
                      f"{'update tf32':>12} {'PPO fp32':>10} {'PPO tf32':>10} {'ratio fp32':>11} {'ratio tf32':>11}"]
            rows = _ppo_rows
        else:
            measure = lambda n: measure_reference(config, str(device), n, library)  # noqa: E731
            header, rows = [], lambda r, _: [json.dumps(r)]  # noqa: E731
    if header:
        out("\n".join(header))
    results = []
    for world_count in env_counts:
        results.append(measure(world_count))
        out("\n".join(rows(results[-1], checkpoint)))
    return {"device": str(device), "mode": mode, "solver": settings, "results": results}
