"""Export a deployable policy to ONNX, with its observation and actuation contract in the file.

    python train/export.py --checkpoint runs/student/cvae_latent64_future5_kl0.1_noise0/checkpoint.pt
    python train/export.py --checkpoint runs/adapt/<run>/checkpoint.pt --out out/adapted.onnx   # student + residual
    python train/export.py --module runs/student/student_module.pt --out out/policy.onnx
    python train/export.py --random-hidden 1024 512 256 --out out/random.onnx     # pipeline and timing checks
    python train/export.py --checkpoint checkpoints/student.pt --output-joints all   # 29 outputs, wrists held

The graph maps the student observation [N, D] to ``action`` [N, J] and ``joint_target`` [N, J] (the PD targets,
``default + scale · clip(action)``), J = 23 actuated joints or, with ``--output-joints all``, all 29 with the wrists
held at their default (for 29-DoF deploy stacks). The metadata holds unitracker's contract (joint order, default
pose, gains, effort limits, action scale and clip, rates, conventions and the observation layout with its hash)
and, beside it, the comma-separated keys mjlab/BeyondMimic deploy code reads (``joint_names``,
``default_joint_pos``, ``joint_stiffness``, ``joint_damping``, ``action_scale``, ``observation_names``); see
:mod:`unitracker.export.contract` (and :mod:`unitracker.export.onnx` for the graph).
After writing, the file is loaded back through :func:`unitracker.export.onnx.load_policy_onnx` (every contract
check) and compared with the torch module on ``--check-count`` random observations; the script exits non-zero if
they differ by more than ``--tolerance``. The last line printed is a JSON summary.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from unitracker import checks


@dataclass(frozen=True)
class Args:
    checkpoint: Path | None = None
    """A ``train/student.py`` checkpoint (the deployed student: prior mean for the CVAE) or a ``train/adapt.py`` one
    (the student plus its residual decoder, ``a + ã``; both read the deployable observation only), with the windows,
    gains and action settings of its training env (the flags below are then ignored)."""
    module: Path | None = None
    """The student as a torch file: TorchScript (``torch.jit.save``) or a whole pickled ``nn.Module``
    (``torch.save(module)``; only load files you trust). Its ``forward(obs [N, D]) -> action [N, 23]`` holds the
    normaliser."""
    random_hidden: tuple[int, ...] = ()
    """Instead of ``--module``: a random-weight MLP with these hidden sizes (ELU), for pipeline and timing checks."""
    out: Path = Path("out/policy.onnx")
    """The ONNX file to write."""
    output_joints: Literal["actuated", "all"] = "actuated"
    """The graph's output joints: the 23 the policy drives, or all 29 (the six wrists held at their default: action
    0, target 0 rad), the action size 29-DoF deploy stacks expect."""
    history_length: int = 25
    """Proprio steps of the observation the policy was trained on."""
    future_count: int = 5
    """Future reference frames of the observation the policy was trained on."""
    gain_scale: float = 1.0
    """The training env's multiplier on the robot table's kp and kd."""
    action_scale_multiplier: float = 1.0
    """The training env's multiplier on the robot table's action scale."""
    action_clip: float = 10.0
    """The training env's bound on each action entry."""
    check_count: int = 1000
    """Random observations of the torch-vs-onnxruntime check."""
    tolerance: float = 1e-5
    """Largest accepted absolute difference of the check."""
    seed: int = 0
    """Seed of the random MLP and the check's observations."""
    debug: bool = False
    """Show the traceback of an error instead of its one-line message."""


def load_module(path: Path) -> torch.nn.Module:
    """A TorchScript file, else a whole pickled module, on the CPU."""
    try:
        return torch.jit.load(str(path), map_location="cpu")
    except RuntimeError:
        pass
    try:
        module = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # unpickling raises many types
        raise SystemExit(f"{path}: neither TorchScript nor a pickled torch module ({type(e).__name__}: {e})") from e
    if not isinstance(module, torch.nn.Module):
        raise SystemExit(f"{path}: holds a {type(module).__name__}, not a torch module (save the module itself, or "
                         f"TorchScript)")
    return module


def random_mlp(obs_size: int, hidden: tuple[int, ...], joint_count: int, seed: int) -> torch.nn.Module:
    """An MLP ``obs -> action`` with random weights (small last layer, so actions stay near zero)."""
    generator = torch.Generator().manual_seed(seed)
    sizes = (obs_size, *hidden, joint_count)
    layers: list[torch.nn.Module] = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        linear = torch.nn.Linear(fan_in, fan_out)
        gain = 0.01 if i == len(sizes) - 2 else 1.0
        with torch.no_grad():
            linear.weight.copy_(gain * torch.randn(fan_out, fan_in, generator=generator) / fan_in**0.5)
            linear.bias.zero_()
        layers.append(linear)
        if i < len(sizes) - 2:
            layers.append(torch.nn.ELU())
    return torch.nn.Sequential(*layers)


def main(args: Args) -> None:
    checks.require_positive(history_length=args.history_length, future_count=args.future_count,
                            gain_scale=args.gain_scale, action_scale_multiplier=args.action_scale_multiplier,
                            action_clip=args.action_clip, check_count=args.check_count, tolerance=args.tolerance)
    checks.require_file("checkpoint", args.checkpoint)
    checks.require_file("module", args.module)
    checks.require_writable_file("out", args.out)
    from unitracker import robot
    from unitracker.env.config import student_env_config
    from unitracker.learn.checkpoint import trained_env_config
    from unitracker.export.contract import OutputJoints, contract_from_env_config, layout_hash
    from unitracker.export.onnx import export_policy_onnx, load_policy_onnx, parity_error

    base = student_env_config(1)
    if args.checkpoint is not None:
        config = trained_env_config(base, args.checkpoint)
    else:
        config = dataclasses.replace(
            base,
            obs=dataclasses.replace(base.obs, history_length=args.history_length),
            reference=dataclasses.replace(base.reference, future_count=args.future_count),
            sim=dataclasses.replace(base.sim, gain_scale=args.gain_scale),
            action=dataclasses.replace(base.action, clip=args.action_clip,
                                       scale_multiplier=args.action_scale_multiplier),
        )
    contract = contract_from_env_config(config)
    if args.checkpoint is not None:
        from unitracker.learn.checkpoint import load_deployable

        try:
            policy = load_deployable(args.checkpoint, config.obs_layout, "cpu")
        except ValueError as e:
            raise SystemExit(f"{e}: export a student or an adapted student") from e
    elif args.module is not None:
        policy = load_module(args.module)
    elif args.random_hidden:
        policy = random_mlp(contract.obs_size, args.random_hidden, len(robot.ACTUATED_JOINT_NAMES), args.seed)
    else:
        raise SystemExit("give --checkpoint or --module (the trained student), or --random-hidden")

    output_joints = OutputJoints(args.output_joints)
    path = export_policy_onnx(policy, args.out, contract, output_joints=output_joints)
    loaded = load_policy_onnx(path)
    obs = np.random.default_rng(args.seed).normal(size=(args.check_count, contract.obs_size)).astype(np.float32)
    error = parity_error(policy, loaded, obs)
    output_count = len(output_joints.joint_names)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB): obs [N, {contract.obs_size}] -> action, joint_target "
          f"[N, {output_count}]; torch vs onnxruntime on {args.check_count} random obs: max |diff| {error:.2e}")
    print(json.dumps({"path": str(path), "obs_size": contract.obs_size, "output_joint_count": output_count,
                      "parity_max_abs": error, "layout_hash": layout_hash(contract.layout)}))
    if not error <= args.tolerance:
        raise SystemExit(f"torch and onnxruntime differ by {error:.2e} > {args.tolerance:.0e}")


if __name__ == "__main__":
    checks.run_script(main, tyro.cli(Args))
