"""Throughput of the G1 simulation for a list of world counts.

    python train/bench.py --device cuda --num-envs 1024 4096 8192 16384
    python train/bench.py --device cpu --num-envs 4 16

Mode ``physics``: the captured control step alone (4 substeps of MuJoCo-Warp, no environment kernels), with every
robot holding its default pose under PD. Prints a table, then one JSON line:
``{"device": ..., "solver": ..., "results": [{"num_envs", "physics_steps_per_s", "control_steps_per_s",
"ms_per_control_step", "gpu_mem_mb"}, ...]}``. Env-steps are per robot: 4096 worlds at one control step each make
4096 control steps. A benchmark prints measurements; it never passes or fails.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import time
from dataclasses import dataclass
from typing import Literal

import tyro
import warp as wp

from unitracker.sim import SimConfig, Simulator


@dataclass(frozen=True)
class Args:
    device: str = "cuda"
    """Warp device (``cpu``, ``cuda`` or ``cuda:N``)."""
    num_envs: tuple[int, ...] = (1024, 4096, 8192, 16384)
    """World counts to measure, one simulator each."""
    mode: Literal["physics"] = "physics"
    """What a step contains."""
    steps: int = 200
    """Timed control steps per world count."""
    warmup_steps: int = 20
    """Untimed control steps before timing (graph upload, contact settling)."""
    gain_scale: float = 10.0
    """PD gain multiplier; stiff gains keep the robots standing, so contacts match a tracking run."""
    sim: SimConfig = SimConfig()
    """Physics settings (``world_count`` is overridden by ``num_envs``)."""


def _used_mb(device) -> float | None:
    if device.is_cpu:
        return None
    if device.is_mempool_enabled:
        return wp.get_mempool_used_mem_high(device) / 2**20
    return (device.total_memory - device.free_memory) / 2**20


def measure_physics(args: Args, world_count: int) -> dict:
    """Time the captured physics-only control step at one world count."""
    device = wp.get_device(args.device)
    config = dataclasses.replace(args.sim, world_count=world_count, gain_scale=args.gain_scale)
    sim = Simulator(config, device=device)
    sim.capture()
    for _ in range(args.warmup_steps):
        sim.step()
    wp.synchronize_device(device)
    start = time.perf_counter()
    for _ in range(args.steps):
        sim.step()
    wp.synchronize_device(device)
    elapsed = time.perf_counter() - start
    overflowed = int((sim.overflow.numpy() != 0).sum())
    result = {
        "num_envs": world_count,
        "physics_steps_per_s": world_count * args.steps * config.decimation / elapsed,
        "control_steps_per_s": world_count * args.steps / elapsed,
        "ms_per_control_step": 1e3 * elapsed / args.steps,
        "gpu_mem_mb": _used_mb(device),
        "overflowed_worlds": overflowed,
    }
    del sim
    gc.collect()
    return result


def main(args: Args) -> None:
    wp.config.quiet = True
    wp.init()
    results = [measure_physics(args, n) for n in args.num_envs]
    solver = dataclasses.replace(args.sim, gain_scale=args.gain_scale).solver_settings()
    print(f"{args.mode} throughput on {args.device} ({solver})")
    print(f"{'envs':>7} {'physics steps/s':>16} {'control steps/s':>16} {'ms/control step':>16} {'GPU MB':>8} {'overflow':>8}")
    for r in results:
        print(f"{r['num_envs']:>7} {r['physics_steps_per_s']:>16,.0f} {r['control_steps_per_s']:>16,.0f} "
              f"{r['ms_per_control_step']:>16.2f} {r['gpu_mem_mb'] or float('nan'):>8.0f} {r['overflowed_worlds']:>8}")
    print(json.dumps({"device": str(wp.get_device(args.device)), "mode": args.mode, "solver": solver,
                      "results": results}))


if __name__ == "__main__":
    main(tyro.cli(Args))
