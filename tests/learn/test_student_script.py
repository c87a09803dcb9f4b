"""train/student.py end to end at a tiny size: a random teacher checkpoint, a run, a resume from its checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from scripts import run_train
from state_compare import assert_states_equal
from unitracker import robot
from unitracker.env import EnvConfig
from unitracker.learn import PPO, ActorCritic, ActorCriticConfig, PPOConfig, load_checkpoint, save_checkpoint
from unitracker.learn.checkpoint import load_student, plain, read_checkpoint, teacher_layout

TINY = ["--device", "cpu", "--env-count", "4", "--families", "idle_sway", "--seed-count", "1", "--save-every", "1",
        "--eval-clips", "1", "--dagger.steps-per-env", "8", "--dagger.epoch-count", "2",
        "--dagger.mini-batch-count", "2"]
TINY_CVAE = ["--cvae.latent-dim", "8", "--cvae.kl-weight", "0.05", "--cvae.encoder-hidden-dims", "32",
             "--cvae.prior-hidden-dims", "32", "--cvae.decoder-hidden-dims", "32"]


@pytest.fixture(scope="module")
def teacher_module(train_script):
    return train_script("teacher")


@pytest.fixture(scope="module")
def student_module(train_script):
    return train_script("student")


def write_random_teacher(teacher_module, path: Path) -> Path:
    """A teacher checkpoint as train/teacher.py writes it, with an untrained tiny ActorCritic."""
    layout = EnvConfig().obs_layout
    args = teacher_module.Args(run=teacher_module.RunConfig(device="cpu", env_count=8),
                               model=ActorCriticConfig(actor_hidden_dims=(32,), critic_hidden_dims=(32,)),
                               ppo=PPOConfig(steps_per_env=4, mini_batch_count=2))
    model = ActorCritic(layout.teacher_size, layout.critic_size, len(robot.ACTUATED_JOINT_NAMES), args.model,
                        generator=torch.Generator().manual_seed(3))
    ppo = PPO(model, args.run.env_count, args.ppo, device="cpu")
    return save_checkpoint(path, iteration=10, learner=ppo.state_dict(),
                           layout=teacher_layout(layout), config={"args": plain(args)})


def test_student_script_trains_evaluates_and_resumes(tmp_path, teacher_module):
    teacher = write_random_teacher(teacher_module, tmp_path / "teacher.pt")
    run_dir = tmp_path / "cvae"
    layout = {"layout": "unused"}  # the student's layout is checked below through the script's own resume

    first = run_train("student.py", *TINY, *TINY_CVAE, "--teacher", str(teacher), "--run-dir", str(run_dir),
                      "--iterations", "2", "--eval-every", "2", "--keep-every", "1", "--dagger.ema-decay", "0.5")
    lines = [json.loads(line) for line in first.stdout.splitlines() if line.startswith("{")]
    evaluation = next(line for line in lines if "eval/success_rate" in line)
    assert evaluation["iteration"] == 2
    assert 0.0 <= evaluation["eval/success_rate"] <= 1.0 and 0.0 <= evaluation["eval_teacher/success_rate"] <= 1.0
    assert 0.0 <= evaluation["eval_ema/success_rate"] <= 1.0
    assert lines[-1]["iteration"] == 2 and lines[-1]["loss_action"] >= 0.0
    config = json.loads((run_dir / "config.json").read_text())
    assert config["args"]["arch"] == "cvae" and config["args"]["cvae"]["latent_dim"] == 8
    assert config["args"]["cvae"]["kl_weight"] == 0.05
    assert config["env"]["obs"]["noise_level"] == 0 and config["env"]["randomization"]["dynamics"]
    assert list((run_dir / "tensorboard").glob("events.out.tfevents.*"))

    checkpoint_path = run_dir / "checkpoint.pt"
    raw = read_checkpoint(checkpoint_path)
    assert raw["iteration"] == 2 and raw["layout"]["arch"] == "cvae"
    assert {"env", "teacher_digest"} <= raw["extra"].keys() and "sampler" in raw["extra"]["env"]
    assert raw["learner"]["update_count"] == 2
    network_after_two = {k: v.clone() for k, v in raw["learner"]["network"].items()}
    assert network_after_two["prior.mean.weight"].shape[0] == 8
    with pytest.raises(Exception, match="another layout"):
        load_checkpoint(checkpoint_path, layout=layout)

    # The evaluator's loader rebuilds the deployed student (prior mean) from the checkpoint alone.
    student = load_student(checkpoint_path, EnvConfig().obs_layout, "cpu")
    student_obs = torch.randn(3, student.normalizer.mean.shape[0], generator=torch.Generator().manual_seed(0))
    action = student(student_obs)
    assert action.shape == (3, len(robot.ACTUATED_JOINT_NAMES)) and torch.isfinite(action).all()
    assert torch.equal(action, student(student_obs))

    # Shipped without the encoder (deployment does not read it): the same deployed actions, a smaller file.
    from unitracker.learn.shipping import strip_checkpoint
    from unitracker.learn.cvae import CVAE

    shipped = strip_checkpoint(checkpoint_path, tmp_path / "shipped.pt", drop_network=CVAE.training_only)
    assert not any(k.startswith("encoder.") for k in read_checkpoint(shipped)["learner"]["network"])
    obs_layout = EnvConfig().obs_layout
    assert torch.equal(load_student(shipped, obs_layout, "cpu")(student_obs), action)
    halved = strip_checkpoint(checkpoint_path, tmp_path / "half.pt", drop_network=CVAE.training_only, half=True)
    assert halved.stat().st_size < 0.6 * shipped.stat().st_size
    assert torch.allclose(load_student(halved, obs_layout, "cpu")(student_obs), action, atol=1e-2)
    # Weight averaging of the kept checkpoints (train/ship.py --average): a deployable student between the two.
    assert sorted(p.name for p in (run_dir / "kept").iterdir()) == ["1.pt", "2.pt"]
    run_train("ship.py", str(checkpoint_path), str(tmp_path / "avg.pt"), "--deployable", "--average",
              str(run_dir / "kept" / "1.pt"))
    first_weights = read_checkpoint(run_dir / "kept" / "1.pt")["learner"]["network"]
    averaged_weights = read_checkpoint(tmp_path / "avg.pt")["learner"]["network"]
    name = "decoder.0.weight"
    assert torch.allclose(averaged_weights[name], (first_weights[name] + network_after_two[name]) / 2, atol=1e-7)
    assert torch.isfinite(load_student(tmp_path / "avg.pt", obs_layout, "cpu")(student_obs)).all()
    # The moving average training kept (train/ship.py --ema): the mean of the two iterates at decay 0.5.
    run_train("ship.py", str(checkpoint_path), str(tmp_path / "ema.pt"), "--deployable", "--ema")
    ema = read_checkpoint(tmp_path / "ema.pt")
    assert ema["extra"]["ema"] == {"decay": 0.5, "count": 2}
    assert torch.allclose(ema["learner"]["network"][name], averaged_weights[name], atol=1e-6)
    assert not any(k.startswith("encoder.") for k in ema["learner"]["network"])
    assert torch.isfinite(load_student(tmp_path / "ema.pt", obs_layout, "cpu")(student_obs)).all()
    with pytest.raises(ValueError, match="no moving average"):
        strip_checkpoint(shipped, tmp_path / "none.pt", ema=True)
    broken = read_checkpoint(shipped)
    del broken["learner"]["network"]["decoder.0.weight"]
    torch.save(broken, tmp_path / "broken.pt")
    with pytest.raises(KeyError, match="decoder.0.weight"):
        load_student(tmp_path / "broken.pt", obs_layout, "cpu")

    exported = run_train("export.py", "--checkpoint", str(checkpoint_path), "--out", str(tmp_path / "student.onnx"),
                         "--check-count", "16")
    assert json.loads(exported.stdout.splitlines()[-1])["parity_max_abs"] <= 1e-5

    resumed = run_train("student.py", *TINY, *TINY_CVAE, "--teacher", str(teacher), "--run-dir", str(run_dir),
                        "--iterations", "3", "--eval-every", "0", "--resume", str(checkpoint_path))
    assert "resumed" in resumed.stdout and "at iteration 2" in resumed.stdout
    raw = read_checkpoint(checkpoint_path)
    assert raw["iteration"] == 3 and raw["learner"]["update_count"] == 3
    assert not torch.equal(raw["learner"]["network"]["decoder.0.weight"], network_after_two["decoder.0.weight"])


def test_two_gloo_ranks_resume_each_from_its_own_checkpoint(tmp_path, teacher_module):
    """Distil on 2 ranks for 1 iteration, then resume for 1 more: each rank writes and reads its own checkpoint (its
    envs, sampler and draws are seeded per rank), and the ranks' networks stay bitwise equal."""
    teacher = write_random_teacher(teacher_module, tmp_path / "teacher.pt")
    run_dir = tmp_path / "mlp"
    flags = [*TINY, "--arch", "mlp", "--mlp.hidden-dims", "32", "--teacher", str(teacher), "--run-dir", str(run_dir),
             "--eval-every", "0"]
    run_train("student.py", *flags, "--iterations", "1", processes=2, timeout=600)
    first = [read_checkpoint(run_dir / name) for name in ("checkpoint.pt", "checkpoint.rank1.pt")]
    seeds = [state["extra"]["env"]["sampler"]["config"]["seed"] for state in first]
    assert seeds[0] != seeds[1]
    resumed = run_train("student.py", *flags, "--iterations", "2", "--resume", str(run_dir / "checkpoint.pt"),
                        processes=2, timeout=600)
    assert "at iteration 1" in resumed.stdout
    rank0, rank1 = (read_checkpoint(run_dir / name) for name in ("checkpoint.pt", "checkpoint.rank1.pt"))
    assert rank0["iteration"] == rank1["iteration"] == 2
    for key, value in rank0["learner"]["network"].items():
        assert torch.equal(value, rank1["learner"]["network"][key]), key
    assert not torch.equal(rank0["learner"]["network"]["mlp.0.weight"], first[0]["learner"]["network"]["mlp.0.weight"])


def parse(student_module, *flags: str):
    import tyro

    return tyro.cli(student_module.Args, config=(tyro.conf.EnumChoicesFromValues,), args=list(flags))


def test_a_resumed_run_continues_bitwise(tmp_path, teacher_module, student_module):
    """In process (cheaper than three subprocesses): 2 iterations straight equal 1 + a resume for 1 more, with the
    randomness of every kind in use (sampled rollout latent, teacher mixing, dynamics randomisation, noise)."""
    teacher = write_random_teacher(teacher_module, tmp_path / "teacher.pt")
    flags = [*TINY, *TINY_CVAE, "--teacher", str(teacher), "--eval-every", "0", "--cvae.rollout-latent",
             "prior-sample", "--dagger.teacher-mix-start", "0.5", "--noise-level", "1"]
    student_module.main(parse(student_module, *flags, "--run-dir", str(tmp_path / "a"), "--iterations", "2"))
    student_module.main(parse(student_module, *flags, "--run-dir", str(tmp_path / "b"), "--iterations", "1"))
    student_module.main(parse(student_module, *flags, "--run-dir", str(tmp_path / "b"), "--iterations", "2",
                              "--resume", str(tmp_path / "b" / "checkpoint.pt")))
    a = read_checkpoint(tmp_path / "a" / "checkpoint.pt")
    b = read_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert a["iteration"] == b["iteration"] == 2
    assert_states_equal(a["learner"], b["learner"], "learner")
    assert_states_equal(a["extra"], b["extra"], "extra")


def test_the_mlp_baseline_runs(tmp_path, teacher_module, student_module):
    """An MLP student with a future window of 1 trains, and the evaluator scores it with that window."""
    teacher = write_random_teacher(teacher_module, tmp_path / "teacher.pt")
    run_dir = tmp_path / "mlp"
    student_module.main(parse(student_module, *TINY, "--arch", "mlp", "--mlp.hidden-dims", "32", "--future-count",
                              "1", "--teacher", str(teacher), "--run-dir", str(run_dir), "--iterations", "1",
                              "--eval-every", "0"))
    raw = read_checkpoint(run_dir / "checkpoint.pt")
    layout = json.loads(raw["layout"]["obs"])
    assert raw["layout"]["arch"] == "mlp" and layout["future_count"] == 1
    assert raw["learner"]["network"]["mlp.0.weight"].shape[1] == layout["student"]
    assert "teacher" not in {key.split(".")[0] for key in raw["learner"]["normalizers"]}
    # The evaluator builds its env with the checkpoint's windows (an ablation's future window of 1, not 5).
    scored = run_train("evaluate.py", "--checkpoint", str(run_dir / "checkpoint.pt"), "--device", "cpu", "--split",
                       "train", "--families", "idle_sway", "--seed-count", "1", "--env-count", "2", "--out-dir",
                       str(tmp_path / "eval"))
    assert json.loads(scored.stdout.splitlines()[-1])["clips"] >= 1


def test_each_ablation_is_one_command_with_its_own_run_dir(student_module):
    commands = [[], ["--arch", "mlp"], ["--cvae.latent-dim", "32"], ["--future-count", "10"],
                ["--cvae.kl-weight", "0.01"], ["--noise-level", "2"], ["--arch", "mlp", "--noise-level", "2"],
                ["--cvae.kl-free-nats", "3"], ["--cvae.prior-action-weight", "1"]]
    parsed = [parse(student_module, *command) for command in commands]
    default = parsed[0]
    assert default.arch == student_module.StudentArch.CVAE and default.cvae.latent_dim == 64
    assert default.cvae.kl_weight == 0.1 and default.future_count == 5 and default.history_length == 25
    assert parsed[2].cvae.latent_dim == 32 and parsed[3].future_count == 10 and parsed[4].cvae.kl_weight == 0.01
    assert default.cvae.kl_free_nats == 0.0 and parsed[7].cvae.kl_free_nats == 3.0
    assert default.cvae.prior_action_weight == 0.0 and parsed[8].cvae.prior_action_weight == 1.0
    run_dirs = [student_module.default_run_dir(args) for args in parsed]
    assert len(set(run_dirs)) == len(run_dirs)
    assert run_dirs[0] == Path("runs/student/cvae_latent64_future5_kl0.1_noise0")
