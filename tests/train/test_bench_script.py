"""train/bench.py's env and ppo modes at a tiny CPU size: the env mode measures the zero-action env, the
policy-driven env and both physics baselines; the ppo mode the rollout and the update at both precisions and the env
alone. Both report in their JSON last line. (Smoke tests of the script, not timings.)"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from unitracker.eval.bench import BenchConfig
from unitracker.motion.dataset import DatasetConfig

REPO = Path(__file__).resolve().parents[2]
ONE_SEED = DatasetConfig(seed_count=1, real=False)


def test_env_mode_with_a_policy_reports_both_regimes(train_script, capsys):
    bench = train_script("bench")
    bench.main(bench.Args(device="cpu", mode="env", env_count=(2,), dataset=ONE_SEED,
                          checkpoint=REPO / "checkpoints" / "teacher.pt",
                          bench=BenchConfig(steps=3, warmup_steps=1, profile_steps=1)))
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    (row,) = result["results"]
    assert row["num_envs"] == 2
    for key in ("env_steps_per_s", "physics_control_steps_per_s", "policy_env_steps_per_s",
                "standing_physics_control_steps_per_s"):
        assert row[key] > 0, key
    assert row["env_over_physics"] == row["env_steps_per_s"] / row["physics_control_steps_per_s"]
    assert row["policy_env_over_physics"] == row["policy_env_steps_per_s"] / row["physics_control_steps_per_s"]
    assert 0.0 <= row["policy_episode_end_fraction"] <= 1.0
    assert row["ms_env_kernels"] > 0
    assert row["physics_share_of_env_step"] == pytest.approx(1.0 - row["ms_env_kernels"] / row["ms_per_env_step"])
    assert row["policy_ms_physics"] > 0 and row["policy_ms_env_kernels"] > 0
    assert row["policy_physics_share_of_env_step"] == pytest.approx(
        row["policy_ms_physics"] / (row["policy_ms_physics"] + row["policy_ms_env_kernels"]))
    for prefix in ("physics_", "env_", "policy_", "standing_"):  # the solver's load in each regime
        for name, limit in (("constraint_rows", row["njmax"]), ("contacts", row["nconmax"]),
                            ("solver_iterations", row["solver_iteration_limit"])):
            mean, step_max, top = (row[f"{prefix}{name}_{stat}"] for stat in ("mean", "step_max_mean", "max"))
            assert 0 <= mean <= step_max <= top <= limit, (prefix, name)
        assert row[f"{prefix}contacts_mean"] > 0, prefix  # feet on the ground in every regime
    assert set(row["stage_ms"]) >= {"actions", "physics", "reference", "dones_rewards", "observations", "resets",
                                    "student_obs"}


def test_ppo_mode_times_rollout_and_update_beside_the_env_alone(train_script, capsys):
    bench = train_script("bench")
    bench.main(bench.Args(device="cpu", mode="ppo", env_count=(2,), dataset=ONE_SEED,
                          checkpoint=REPO / "checkpoints" / "teacher.pt",
                          bench=BenchConfig(iterations=1, profile_ppo=True)))
    out = capsys.readouterr().out
    for part in ("rollout", "update"):  # the operator tables, addmm in both
        table = out.split(f"torch profile of one {part} (2 envs):")[1].split("Self CPU time total")[0]
        assert "aten::addmm" in table, part
    result = json.loads(out.strip().splitlines()[-1])
    (row,) = result["results"]
    assert row["num_envs"] == 2 and row["samples_per_iteration"] == 24 * 2
    for precision in ("fp32", "tf32"):
        collect, update = row[f"collect_samples_per_s_{precision}"], row[f"update_samples_per_s_{precision}"]
        assert collect > 0 and update > 0
        assert row[f"ppo_samples_per_s_{precision}"] == pytest.approx(1.0 / (1.0 / collect + 1.0 / update))
        assert row[f"ppo_over_env_{precision}"] == pytest.approx(row[f"ppo_samples_per_s_{precision}"]
                                                                 / row["env_steps_per_s"])
