"""train/adapt.py end to end at a tiny size with a random student checkpoint: it trains, evaluates, checkpoints the
frozen student with the residual, resumes bitwise (the moving average of the decoder too), plays through the
evaluator's loader (residual on and off), ships the moving average, and train/adapt_compare.py plots it against a
from-scratch run."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from scripts import run_train
from state_compare import assert_states_equal
from unitracker.env import EnvConfig
from unitracker.learn import DAgger, save_checkpoint
from unitracker.learn.checkpoint import adapt_layout, load_adapted, load_student, plain, read_checkpoint, student_layout
from unitracker.learn.residual import student_digest
from unitracker.learn.shipping import strip_checkpoint
from unitracker.learn.student import MLPStudentConfig, StudentArch, build_student_network
from unitracker.motion.dataset import Dataset

LAYOUT = EnvConfig().obs_layout
CLIP = "proc/idle_sway/000"
TINY = ["--device", "cpu", "--env-count", "4", "--families", "idle_sway", "--seed-count", "1", "--clips", CLIP,
        "--save-every", "1", "--ppo.steps-per-env", "8", "--ppo.epoch-count", "2", "--ppo.mini-batch-count", "2",
        "--residual.hidden-dims", "32", "--residual.critic-hidden-dims", "32", "--ema-decay", "0.5"]


@pytest.fixture(scope="module")
def adapt_module(train_script):
    return train_script("adapt")


@pytest.fixture(scope="module")
def student_checkpoint(tmp_path_factory, train_script) -> Path:
    """A student checkpoint as train/student.py writes it, with an untrained tiny MLP student."""
    student_module = train_script("student")
    args = student_module.Args(arch=StudentArch.MLP, run=student_module.RunConfig(device="cpu", env_count=4),
                               mlp=MLPStudentConfig(hidden_dims=(32,)))
    network = build_student_network(args.arch, teacher_obs_dim=LAYOUT.teacher_size,
                                    student_obs_dim=LAYOUT.student_size,
                                    proprio_dim=LAYOUT.history_length * LAYOUT.proprio_size,
                                    action_dim=LAYOUT.joint_count, mlp=args.mlp,
                                    generator=torch.Generator().manual_seed(5))
    dagger = DAgger(network, lambda obs: None, args.run.env_count, args.dagger, device="cpu")
    with torch.no_grad():  # a normaliser that is not the identity, so the raw-observation path matters
        dagger.normalizers["student"].update(torch.randn(64, LAYOUT.student_size,
                                                         generator=torch.Generator().manual_seed(6)) * 2.0 + 1.0)
    path = tmp_path_factory.mktemp("student") / "checkpoint.pt"
    return save_checkpoint(path, iteration=3, learner=dagger.state_dict(), layout=student_layout(LAYOUT, args.arch),
                           config={"args": plain(args)})


def test_adapt_trains_evaluates_resumes_bitwise_and_plays(tmp_path, adapt_module, student_checkpoint, train_script):
    import tyro

    split = tmp_path / "split"
    first = run_train("adapt.py", *TINY, "--student", str(student_checkpoint), "--run-dir", str(split),
                      "--iterations", "1", "--eval-every", "1")
    lines = [json.loads(line) for line in first.stdout.splitlines() if line.startswith("{")]
    evaluation = next(line for line in lines if "eval/success_rate" in line)
    assert evaluation["iteration"] == 1 and 0.0 <= evaluation["eval/success_rate"] <= 1.0
    assert 0.0 <= evaluation["eval_student/success_rate"] <= 1.0 and evaluation["eval_student/mpkpe_mm"] > 0.0
    assert 0.0 <= evaluation["eval_ema/success_rate"] <= 1.0
    config = json.loads((split / "config.json").read_text())
    assert config["clips"] == [CLIP] and config["env"]["obs"]["noise_level"] == 0
    assert config["env"]["randomization"]["dynamics"] and config["env"]["penalty_scale"] == 1.0
    assert list((split / "tensorboard").glob("events.out.tfevents.*"))

    raw = read_checkpoint(split / "checkpoint.pt")
    assert raw["iteration"] == 1 and raw["layout"]["adapt"] == "residual" and raw["learner"]["update_count"] == 1
    assert not any(key.startswith("student") for key in raw["learner"]["actor_critic"])
    student = load_student(student_checkpoint, LAYOUT, "cpu")
    record = raw["extra"]["student"]
    assert record["digest"] == student_digest(student) == config["student_digest"]
    for name, value in student.state_dict().items():  # the frozen student, bitwise as it was loaded
        assert torch.equal(record["state"][name], value), name

    # The evaluator's loader: a_final by default, the student alone with the residual off.
    stand_in = SimpleNamespace(obs_layout=LAYOUT, action=torch.zeros(1, LAYOUT.joint_count))
    from unitracker.eval.policies import policy_from_checkpoint

    obs = {"student": torch.randn(3, LAYOUT.student_size, generator=torch.Generator().manual_seed(0)) * 3.0}
    adapted = load_adapted(split / "checkpoint.pt", LAYOUT, "cpu")
    assert torch.equal(policy_from_checkpoint(split / "checkpoint.pt", stand_in)(obs), adapted(obs["student"]))
    assert torch.equal(policy_from_checkpoint(split / "checkpoint.pt", stand_in, residual=False)(obs),
                       student(obs["student"]))
    assert torch.equal(adapted(obs["student"]),
                       student(obs["student"]) + adapted.residual_action(obs["student"]))
    with pytest.raises(ValueError, match="no residual"):
        policy_from_checkpoint(student_checkpoint, stand_in, residual=False)

    resumed = run_train("adapt.py", *TINY, "--student", str(student_checkpoint), "--run-dir", str(split),
                        "--iterations", "2", "--eval-every", "0", "--resume", str(split / "checkpoint.pt"))
    assert "resumed" in resumed.stdout and "at iteration 1" in resumed.stdout
    straight = tmp_path / "straight"
    adapt_module.main(tyro.cli(adapt_module.Args, args=[*TINY, "--student", str(student_checkpoint), "--run-dir",
                                                        str(straight), "--iterations", "2", "--eval-every", "0"]))
    a = read_checkpoint(straight / "checkpoint.pt")
    b = read_checkpoint(split / "checkpoint.pt")
    assert a["iteration"] == b["iteration"] == 2 and b["learner"]["update_count"] == 2
    assert_states_equal(a["learner"], b["learner"], "learner")
    assert_states_equal(a["extra"]["env"], b["extra"]["env"], "env")

    # The moving average of the decoder (the mean of its two iterates here) ships in its place; the rest stays.
    average = b["learner"]["ema"]
    assert average["count"] == 2 and set(average["weights"]) == \
        {name for name in b["learner"]["actor_critic"] if name.startswith("residual.")}
    shipped = strip_checkpoint(split / "checkpoint.pt", tmp_path / "adapted_ema.pt", ema=True)
    played = load_adapted(shipped, LAYOUT, "cpu").state_dict()
    for name, value in b["learner"]["actor_critic"].items():
        assert torch.equal(played[name], average["weights"].get(name, value)), name
    assert not torch.equal(played["residual.0.weight"], b["learner"]["actor_critic"]["residual.0.weight"])
    # The adapted policy (student + residual) exports to ONNX like a student, parity-checked against torch.
    exported = run_train("export.py", "--checkpoint", str(shipped), "--out", str(tmp_path / "adapted.onnx"),
                         "--check-count", "16")
    assert json.loads(exported.stdout.splitlines()[-1])["parity_max_abs"] <= 1e-5

    with pytest.raises(SystemExit, match="another student"):
        other = tmp_path / "other_student.pt"
        state = read_checkpoint(student_checkpoint)
        state["learner"]["network"]["mlp.0.bias"] += 1.0
        torch.save(state, other)
        adapt_module.main(tyro.cli(adapt_module.Args, args=[*TINY, "--student", str(other), "--run-dir",
                                                            str(tmp_path / "x"), "--iterations", "3",
                                                            "--eval-every", "0", "--resume",
                                                            str(split / "checkpoint.pt")]))

    # The paper's baseline on the same clip, and the figure comparing the two runs.
    scratch = tmp_path / "scratch"
    adapt_module.main(tyro.cli(adapt_module.Args, args=[*TINY, "--from-scratch", "--run-dir", str(scratch),
                                                        "--iterations", "1", "--eval-every", "0"]))
    raw = read_checkpoint(scratch / "checkpoint.pt")
    assert raw["layout"] == adapt_layout(LAYOUT, from_scratch=True) and raw["extra"]["student"] is None
    # From scratch the penalties start at the curriculum's scale; adaptation keeps them at full scale.
    assert raw["extra"]["penalty_scale"] < 1.0 and b["extra"]["penalty_scale"] == 1.0
    with pytest.raises(ValueError, match="from scratch"):
        policy_from_checkpoint(scratch / "checkpoint.pt", stand_in, residual=False)
    compare = train_script("adapt_compare")
    out = tmp_path / "compare.png"
    compare.main(compare.Args(adapt_dir=split, scratch_dir=scratch, out=out))
    assert out.stat().st_size > 10_000
    series = compare.read_scalars(split, ("perf/train_wall_s", "ppo/episode_length_mean"))
    assert sorted(series["perf/train_wall_s"]) == [1, 2]  # both commands of the resumed run
    assert series["perf/train_wall_s"][2] > series["perf/train_wall_s"][1] > 0.0


def test_the_worst_clips_of_an_evaluation_csv(tmp_path, adapt_module):
    path = tmp_path / "clips.csv"
    path.write_text("clip,family,frame_count,frames_tracked,success,mpkpe_mm,vel_dist,acc_dist\n"
                    "good,f,100,100,1,40.0,0,0\n"
                    "late_fail,f,100,90,0,80.0,0,0\n"
                    "worse,f,100,100,1,95.5,0,0\n"
                    "early_fail,f,100,10,0,60.0,0,0\n"
                    "no_frames,f,100,100,1,nan,0,0\n")
    assert adapt_module.worst_clips(path, 4) == ["early_fail", "late_fail", "no_frames", "worse"]
    assert adapt_module.worst_clips(path, 1) == ["early_fail"]
    args = adapt_module.Args(from_csv=path, worst=2)
    dataset = Dataset(clips=tuple(SimpleNamespace(name=name) for name in ("late_fail", "early_fail", "good")),
                      manifest=None, filter_report=None)
    assert [clip.name for clip in adapt_module.select_clips(dataset, args)] == ["early_fail", "late_fail"]
    with pytest.raises(SystemExit, match="not in the dataset"):
        adapt_module.select_clips(dataset, adapt_module.Args(clips=("good", "missing")))
    with pytest.raises(SystemExit, match="exactly one"):
        adapt_module.select_clips(dataset, adapt_module.Args(clips=("good",), from_csv=path))
    assert adapt_module.default_run_dir(adapt_module.Args(from_scratch=True), ["proc/jump/003", "b"]) == \
        Path("runs/adapt/scratch_proc-jump-003+1")
