"""Checkpoints: bitwise resume, layout refusal, atomic save, kept copies, weight averaging."""

from __future__ import annotations

import enum

import numpy as np
import pytest
import torch

from state_compare import assert_states_equal
from target_env import SMALL_PPO, TargetEnv, make_learner
from unitracker.learn import CheckpointMismatchError, load_checkpoint, save_checkpoint
from unitracker.learn.checkpoint import read_checkpoint
from unitracker.learn.runs import keep_checkpoint
from unitracker.learn.shipping import average_checkpoints, strip_checkpoint

ENV_COUNT = 32
LAYOUT = {"obs_layout": "teacher:x,error;critic:x,error,phase", "joint_order": "sha256:0123abcd"}


def _iterate(learner, env, obs, iterations: int):
    stats = []
    for _ in range(iterations):
        obs = learner.collect(env, obs)
        stats.append(learner.update())
    return obs, stats


def test_resume_continues_bitwise_identically(tmp_path):
    first, more = 3, 2
    # A: first + more iterations without interruption.
    learner_a, env_a = make_learner(ENV_COUNT), TargetEnv(ENV_COUNT, seed=5)
    _, stats_a = _iterate(learner_a, env_a, env_a.reset(), first + more)

    # B: first iterations, save, then a fresh learner and env (another init seed) resume from the file.
    learner_b, env_b = make_learner(ENV_COUNT), TargetEnv(ENV_COUNT, seed=5)
    _, stats_b = _iterate(learner_b, env_b, env_b.reset(), first)
    path = save_checkpoint(tmp_path / "model.pt", iteration=first, learner=learner_b.state_dict(), layout=LAYOUT,
                           config=SMALL_PPO, extra={"env": env_b.state_dict()})
    del learner_b, env_b
    torch.manual_seed(1234)  # the global RNG is scrambled; the run must not depend on it
    checkpoint = load_checkpoint(path, layout=LAYOUT)
    learner_c, env_c = make_learner(ENV_COUNT, init_seed=99), TargetEnv(ENV_COUNT, seed=77)
    learner_c.load_state_dict(checkpoint.learner)
    env_c.load_state_dict(checkpoint.extra["env"])
    assert checkpoint.iteration == first
    assert checkpoint.config["mini_batch_count"] == SMALL_PPO.mini_batch_count
    _, stats_c = _iterate(learner_c, env_c, env_c.reset(), more)

    assert stats_b + stats_c == stats_a
    # Models, optimiser moments, normaliser count/mean/var, generator, learning rate, iteration, episode counters.
    assert_states_equal(learner_a.state_dict(), learner_c.state_dict())
    assert_states_equal(env_a.state_dict(), env_c.state_dict())
    assert learner_c.optimizer.state_dict()["state"][0]["exp_avg_sq"].abs().sum() > 0
    assert learner_c.normalizers["teacher"].count.item() == (first + more) * ENV_COUNT * SMALL_PPO.steps_per_env


def test_checkpoint_with_another_layout_is_refused(tmp_path):
    learner = make_learner(8, steps_per_env=2, mini_batch_count=1)
    path = save_checkpoint(tmp_path / "model.pt", iteration=1, learner=learner.state_dict(), layout=LAYOUT)
    other = {**LAYOUT, "joint_order": "sha256:ffff0000"}
    with pytest.raises(CheckpointMismatchError, match="joint_order") as error:
        load_checkpoint(path, layout=other)
    assert "sha256:0123abcd" in str(error.value) and "sha256:ffff0000" in str(error.value)
    with pytest.raises(CheckpointMismatchError, match="layout"):
        load_checkpoint(path, layout="teacher:x,error")
    assert load_checkpoint(path, layout=dict(LAYOUT)).iteration == 1


def test_interrupted_save_leaves_the_previous_checkpoint_loadable(tmp_path, monkeypatch):
    learner = make_learner(8, steps_per_env=2, mini_batch_count=1)
    path = save_checkpoint(tmp_path / "model.pt", iteration=1, learner=learner.state_dict(), layout=LAYOUT)
    saved_bytes = path.read_bytes()

    def dying_save(obj, file, *args, **kwargs):
        file.write(b"half a checkpoint")
        raise KeyboardInterrupt("killed while writing")

    monkeypatch.setattr(torch, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, iteration=2, learner=learner.state_dict(), layout=LAYOUT)
    monkeypatch.undo()
    assert path.read_bytes() == saved_bytes
    assert load_checkpoint(path, layout=LAYOUT).iteration == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pt"]  # no temporary file left behind


class _Mode(enum.IntEnum):
    A = 3


def test_extra_state_round_trips_and_global_rng_is_restored(tmp_path):
    extra = {"sampler": {"bin_cdf": np.linspace(0.1, 1.0, 5, dtype=np.float32), "env_start_bin": np.arange(4),
                         "mode": _Mode.A, "update_count": np.int64(7)},
             "curriculum": {"penalty_scale": 0.25, "levels": (1, 2)}}
    np.random.seed(3)
    torch.manual_seed(3)
    path = save_checkpoint(tmp_path / "c.pt", iteration=0, learner={}, layout="v1", extra=extra)
    expected_numpy, expected_torch = np.random.rand(3), torch.rand(3)
    np.random.seed(4)
    torch.manual_seed(4)
    loaded = load_checkpoint(path, layout="v1").extra
    assert np.array_equal(np.random.rand(3), expected_numpy) and torch.equal(torch.rand(3), expected_torch)
    sampler = loaded["sampler"]
    assert isinstance(sampler["bin_cdf"], np.ndarray) and sampler["bin_cdf"].dtype == np.float32
    assert np.array_equal(sampler["bin_cdf"], extra["sampler"]["bin_cdf"])
    assert np.array_equal(sampler["env_start_bin"], np.arange(4))
    assert sampler["mode"] == 3 and sampler["update_count"] == 7
    assert loaded["curriculum"] == {"penalty_scale": 0.25, "levels": (1, 2)}


def test_unstorable_state_is_rejected_before_writing(tmp_path):
    with pytest.raises(TypeError, match=r"extra\.sampler\.library"):
        save_checkpoint(tmp_path / "c.pt", iteration=0, learner={}, layout="v1",
                        extra={"sampler": {"library": object()}})
    assert not any(tmp_path.iterdir())


def _student_like(path, iteration: int, weight: torch.Tensor, *, layout=LAYOUT, teacher: str = "abc", steps=None,
                  student: dict | None = None):
    """A checkpoint shaped like a student's: a network, normalisers, resumable state to be dropped, a teacher digest
    (and, as an adapted policy's, a frozen student's record)."""
    network = {"mlp.0.weight": weight, "mlp.0.bias": weight[:, 0] * 2.0,
               "steps": torch.tensor([iteration if steps is None else steps])}
    learner = {"network": network, "normalizers": {"student": {"mean_running": torch.full((3,), float(iteration))}},
               "optimizer": {"state": {0: torch.zeros(2)}}, "update_count": iteration}
    return save_checkpoint(path, iteration=iteration, learner=learner, layout=layout, config={"args": {"n": iteration}},
                           extra={"env": {"sampler": np.arange(3)}, "teacher_digest": teacher,
                                  **({} if student is None else {"student": student})})


def test_a_kept_checkpoint_survives_the_next_save(tmp_path):
    first = _student_like(tmp_path / "checkpoint.pt", 20, torch.ones(2, 3))
    kept = keep_checkpoint(first, 20)
    assert kept == tmp_path / "kept" / "20.pt"
    _student_like(tmp_path / "checkpoint.pt", 40, torch.zeros(2, 3))
    assert load_checkpoint(kept, layout=LAYOUT).iteration == 20
    assert torch.equal(load_checkpoint(kept, layout=LAYOUT).learner["network"]["mlp.0.weight"], torch.ones(2, 3))
    assert load_checkpoint(tmp_path / "checkpoint.pt", layout=LAYOUT).iteration == 40
    assert keep_checkpoint(tmp_path / "checkpoint.pt", 40).is_file() and sorted(
        p.name for p in (tmp_path / "kept").iterdir()) == ["20.pt", "40.pt"]


def test_averaged_networks_are_the_mean_and_the_rest_is_the_last_checkpoints(tmp_path):
    weights = [torch.randn(2, 3, generator=torch.Generator().manual_seed(seed)) for seed in range(3)]
    paths = [_student_like(tmp_path / f"{it}.pt", it, w, steps=7) for it, w in zip((20, 40, 60), weights)]
    averaged = load_checkpoint(average_checkpoints(paths, tmp_path / "avg.pt"), layout=LAYOUT)
    network = averaged.learner["network"]
    assert torch.allclose(network["mlp.0.weight"], sum(weights) / 3, atol=1e-7, rtol=0)
    assert torch.allclose(network["mlp.0.bias"], sum(w[:, 0] * 2.0 for w in weights) / 3, atol=1e-7, rtol=0)
    assert network["mlp.0.weight"].dtype == torch.float32 and torch.equal(network["steps"], torch.tensor([7]))
    assert averaged.iteration == 60 and averaged.config == {"args": {"n": 60}}
    assert torch.equal(averaged.learner["normalizers"]["student"]["mean_running"], torch.full((3,), 60.0))
    assert averaged.learner.keys() == {"network", "normalizers"}
    assert averaged.extra == {"teacher_digest": "abc", "averaged_iterations": [20, 40, 60]}
    # One checkpoint averages to itself, bit for bit, and to what stripping it gives.
    alone = load_checkpoint(average_checkpoints(paths[-1:], tmp_path / "alone.pt"), layout=LAYOUT).learner
    stripped = load_checkpoint(strip_checkpoint(paths[-1], tmp_path / "strip.pt"), layout=LAYOUT).learner
    assert_states_equal(alone, stripped, "learner")
    assert torch.equal(alone["network"]["mlp.0.weight"], weights[-1])
    half = load_checkpoint(average_checkpoints(paths, tmp_path / "half.pt", half=True), layout=LAYOUT)
    assert half.learner["network"]["mlp.0.weight"].dtype == torch.float16


def test_averaging_refuses_checkpoints_of_different_runs_or_networks(tmp_path):
    base = _student_like(tmp_path / "a.pt", 20, torch.ones(2, 3))
    cases = {
        "layout": _student_like(tmp_path / "b.pt", 40, torch.ones(2, 3), layout={**LAYOUT, "joint_order": "x"}),
        "teacher": _student_like(tmp_path / "c.pt", 40, torch.ones(2, 3), teacher="other"),
        "mlp.0.weight": _student_like(tmp_path / "d.pt", 40, torch.ones(3, 3)),
        "steps": _student_like(tmp_path / "e.pt", 40, torch.ones(2, 3), steps=99),
        "frozen students": _student_like(tmp_path / "f.pt", 40, torch.ones(2, 3), student={"digest": "s2"}),
    }
    for match, other in cases.items():
        with pytest.raises(ValueError, match=match):
            average_checkpoints([base, other], tmp_path / "out.pt")
    with pytest.raises(ValueError, match="at least one"):
        average_checkpoints([], tmp_path / "out.pt")
    assert not (tmp_path / "out.pt").exists()
    # A frozen student is told by its digest, not by where it was loaded from.
    one = _student_like(tmp_path / "g.pt", 20, torch.ones(2, 3), steps=7, student={"digest": "s1", "source": "a/s.pt"})
    two = _student_like(tmp_path / "h.pt", 40, torch.ones(2, 3), steps=7, student={"digest": "s1", "source": "b/s.pt"})
    assert load_checkpoint(average_checkpoints([one, two], tmp_path / "ok.pt"), layout=LAYOUT).extra["student"] == {
        "digest": "s1", "source": "b/s.pt"}


def _adapted_like(path, iteration: int, weight: torch.Tensor, count: float):
    """A checkpoint shaped like an adapted policy's: its normalisers' statistics inside ``actor_critic``."""
    network = {"residual.0.weight": weight, "actor_normalizer.count": torch.tensor(count, dtype=torch.float64),
               "actor_normalizer.mean_running": torch.full((3,), 30.3 + iteration, dtype=torch.float64),
               "actor_normalizer.var_running": torch.full((3,), 1e6 * iteration, dtype=torch.float64)}
    return save_checkpoint(path, iteration=iteration, learner={"actor_critic": network}, layout=LAYOUT,
                           extra={"student": {"digest": "s1"}})


def test_normalisers_inside_a_network_are_neither_halved_nor_averaged(tmp_path):
    """An adapted policy's normaliser statistics keep float64 when shipped as float16 (a count of 49 M and a
    variance of 1e6 would overflow it) and come from the last checkpoint when averaged; its weights do not."""
    weights = [torch.randn(2, 3, generator=torch.Generator().manual_seed(seed)) for seed in range(2)]
    paths = [_adapted_like(tmp_path / f"{it}.pt", it, w, 4096 * 24.0 * it) for it, w in zip((100, 200), weights)]
    last = read_checkpoint(paths[-1])["learner"]["actor_critic"]
    half = load_checkpoint(strip_checkpoint(paths[-1], tmp_path / "half.pt", half=True), layout=LAYOUT)
    network = half.learner["actor_critic"]
    assert network["residual.0.weight"].dtype == torch.float16
    for name in ("actor_normalizer.count", "actor_normalizer.mean_running", "actor_normalizer.var_running"):
        assert network[name].dtype == torch.float64 and torch.equal(network[name], last[name]), name
    averaged = load_checkpoint(average_checkpoints(paths, tmp_path / "avg.pt"), layout=LAYOUT).learner["actor_critic"]
    assert torch.allclose(averaged["residual.0.weight"], sum(weights) / 2, atol=1e-7, rtol=0)
    for name in ("actor_normalizer.count", "actor_normalizer.mean_running", "actor_normalizer.var_running"):
        assert torch.equal(averaged[name], last[name]), name
