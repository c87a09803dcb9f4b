"""Online DAgger: it distils a random teacher on the real env (CVAE and MLP), the deployed student ignores the oracle
observation, invalid samples do not reach the update, teacher mixing, bitwise resume, data parallelism."""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp
from state_compare import assert_states_equal
from target_env import TargetEnv, make_learner

from unitracker.learn import PPO, ActorCritic, ActorCriticConfig, PPOConfig, destroy_distributed, init_distributed
from unitracker.learn.cvae import CVAE, CVAEConfig, LatentSource
from unitracker.learn.dagger import DAgger, DAggerConfig
from unitracker.learn.student import MLPStudent, MLPStudentConfig

# The toy env --------------------------------------------------------------------------------------------------

TOY_ENVS = 16
TOY_STUDENT_DIM, TOY_PROPRIO_DIM = 3, 1
TOY_CVAE = CVAEConfig(latent_dim=4, encoder_hidden_dims=(32,), prior_hidden_dims=(32,), decoder_hidden_dims=(32,),
                      rollout_latent=LatentSource.PRIOR_SAMPLE)
TOY_DAGGER = DAggerConfig(steps_per_env=8, epoch_count=3, mini_batch_count=4, learning_rate=1e-3)


class StudentTargetEnv(TargetEnv):
    """The 1-D target env plus a deployable observation ``student = [x, phase, target]`` (``x`` the proprio part);
    the teacher reads ``[x, target - x]``."""

    def __init__(self, env_count: int, *, seed: int = 0) -> None:
        super().__init__(env_count, seed=seed)
        self.obs["student"] = torch.zeros(env_count, TOY_STUDENT_DIM)
        self._write_obs(self.obs)

    def _write_obs(self, out: dict[str, torch.Tensor]) -> None:
        super()._write_obs(out)
        if "student" in out:
            out["student"].copy_(torch.stack([self.x, self.t.float() / self.episode_length, self.g], -1))


def toy_teacher():
    """A random teacher with O(1) actions (output gain 1)."""
    nets = ActorCriticConfig(actor_hidden_dims=(16,), critic_hidden_dims=(16,), actor_output_gain=1.0)
    return make_learner(1, init_seed=7, nets=nets, steps_per_env=1, mini_batch_count=1).act_inference


def toy_cvae(seed: int = 0) -> CVAE:
    return CVAE(2, TOY_STUDENT_DIM, TOY_PROPRIO_DIM, 1, TOY_CVAE, generator=torch.Generator().manual_seed(seed))


def toy_mlp(seed: int = 0) -> MLPStudent:
    return MLPStudent(2, TOY_STUDENT_DIM, 1, MLPStudentConfig(hidden_dims=(32,)),
                      generator=torch.Generator().manual_seed(seed))


def iterate(learner: DAgger, env, obs, iterations: int):
    history = []
    for _ in range(iterations):
        obs = learner.collect(env, obs)
        history.append(learner.update())
    return obs, history


def test_resume_continues_bitwise_identically():
    config = dataclasses.replace(TOY_DAGGER, teacher_mix_start=0.5, teacher_mix_decay=0.8, ema_decay=0.7)
    learner_a = DAgger(toy_cvae(), toy_teacher(), TOY_ENVS, config, device="cpu")
    env_a = StudentTargetEnv(TOY_ENVS, seed=5)
    _, stats_a = iterate(learner_a, env_a, env_a.reset(), 5)

    learner_b = DAgger(toy_cvae(), toy_teacher(), TOY_ENVS, config, device="cpu")
    env_b = StudentTargetEnv(TOY_ENVS, seed=5)
    iterate(learner_b, env_b, env_b.reset(), 3)
    saved, saved_env = copy.deepcopy(learner_b.state_dict()), copy.deepcopy(env_b.state_dict())
    torch.manual_seed(1234)  # the run must not depend on the global RNG
    learner_c = DAgger(toy_cvae(seed=9), toy_teacher(), TOY_ENVS, config, device="cpu")
    env_c = StudentTargetEnv(TOY_ENVS, seed=77)
    learner_c.load_state_dict(saved)
    env_c.load_state_dict(saved_env)
    _, stats_c = iterate(learner_c, env_c, env_c.reset(), 2)
    assert_states_equal(learner_a.state_dict(), learner_c.state_dict())
    assert_states_equal(stats_a[3:], stats_c)


def test_the_moving_average_is_the_mean_of_the_first_iterates_then_exponential_and_never_acts():
    """Decay 0.5 (a window of 2): ema_1 = w_1, ema_2 = (w_1 + w_2) / 2, ema_k = (ema_{k-1} + w_k) / 2 after; the
    training run is bitwise the one without an average; a resume from a state without one starts it over."""
    runs = {}
    for decay in (0.0, 0.5):
        learner = DAgger(toy_cvae(), toy_teacher(), TOY_ENVS, dataclasses.replace(TOY_DAGGER, ema_decay=decay),
                         device="cpu")
        env = StudentTargetEnv(TOY_ENVS, seed=2)
        obs, weights, averages = env.reset(), [], []
        for _ in range(4):
            obs, _ = iterate(learner, env, obs, 1)
            weights.append(copy.deepcopy(learner.network.state_dict()))
            averages.append(None if learner.ema is None else copy.deepcopy(learner.ema.weights))
        runs[decay] = learner, weights, averages
    plain, averaged = runs[0.0], runs[0.5]
    assert plain[0].ema is None and "ema" not in plain[0].state_dict()
    assert_states_equal(plain[1], averaged[1])  # the average never acts
    weights, averages = averaged[1], averaged[2]
    expected = weights[0]
    for k, (weight, average) in enumerate(zip(weights, averages)):
        if k > 0:
            expected = {name: (expected[name] + weight[name]) / 2 for name in weight}
        for name in weight:
            torch.testing.assert_close(average[name], expected[name], rtol=0, atol=1e-6)
    assert not torch.equal(averages[-1]["decoder.0.weight"], weights[-1]["decoder.0.weight"])
    state = averaged[0].state_dict()["ema"]
    assert state["count"] == 4 and state["decay"] == 0.5

    # The deployed average: the average's weights and the learner's normaliser; the learner's network is untouched.
    learner = averaged[0]
    student_obs = torch.randn(5, TOY_STUDENT_DIM, generator=torch.Generator().manual_seed(1))
    ema_student = learner.ema_deployed()
    assert ema_student.normalizer is learner.normalizers["student"]
    reference = copy.deepcopy(learner.network)
    reference.load_state_dict(averages[-1])
    assert torch.equal(ema_student(student_obs), reference.deploy(learner.normalize("student", student_obs)))
    assert_states_equal(learner.network.state_dict(), weights[-1])
    with pytest.raises(RuntimeError, match="no moving average"):
        plain[0].ema_deployed()

    # Switched on at a resume: it starts from the resumed weights.
    resumed = DAgger(toy_cvae(seed=3), toy_teacher(), TOY_ENVS, dataclasses.replace(TOY_DAGGER, ema_decay=0.5),
                     device="cpu")
    resumed.load_state_dict(plain[0].state_dict())
    assert resumed.ema.count == 0
    env = StudentTargetEnv(TOY_ENVS, seed=2)
    iterate(resumed, env, env.reset(), 1)
    assert resumed.ema.count == 1
    assert_states_equal(resumed.ema.weights, resumed.network.state_dict())
    with pytest.raises(ValueError, match="ema_decay"):
        DAgger(toy_mlp(), toy_teacher(), TOY_ENVS, dataclasses.replace(TOY_DAGGER, ema_decay=1.0), device="cpu")


def test_invalid_samples_do_not_affect_the_update():
    results = []
    for garbage in (None, math.nan, 1e6):
        learner = DAgger(toy_cvae(), toy_teacher(), TOY_ENVS, TOY_DAGGER, device="cpu")
        env = StudentTargetEnv(TOY_ENVS, seed=3)
        obs = env.reset()
        learner.storage.clear()
        for t in range(TOY_DAGGER.steps_per_env):
            if t in (2, 5):
                env.poison([1, 9] if t == 2 else [4])
            obs, reward, terminated, truncated, info = env.step(learner.act(obs))
            learner.process_env_step(reward, terminated, truncated, info)
        storage = learner.storage
        assert int((~storage.valid).sum()) == 3
        if garbage is not None:
            for buffer in (*storage.obs.values(), storage.teacher_actions, storage.student_actions):
                buffer[~storage.valid] = garbage
        results.append((learner.update(), learner.state_dict()))
    (stats, state), others = results[0], results[1:]
    assert math.isfinite(stats["loss"]) and stats["invalid_fraction"] == pytest.approx(3 / (8 * TOY_ENVS))
    for other_stats, other_state in others:
        assert_states_equal(state["network"], other_state["network"])
        assert_states_equal(state["normalizers"], other_state["normalizers"])
        for key in ("loss", "loss_action", "kl", "rollout_action_error"):
            assert other_stats[key] == stats[key], key


def test_teacher_mixing_per_env_and_step_with_a_decaying_probability():
    teacher = toy_teacher()
    always = DAgger(toy_mlp(), teacher, TOY_ENVS, dataclasses.replace(TOY_DAGGER, teacher_mix_start=1.0,
                                                                      teacher_mix_decay=1.0), device="cpu")
    env = StudentTargetEnv(TOY_ENVS, seed=2)
    obs = env.reset()
    always.storage.clear()
    executed = always.act(obs)
    assert torch.equal(executed, teacher(obs)) and not torch.allclose(executed, always.storage.student_actions[0])

    never = DAgger(toy_mlp(), teacher, TOY_ENVS, TOY_DAGGER, device="cpu")
    never.storage.clear()
    assert torch.equal(never.act(obs), never.storage.student_actions[0])

    config = dataclasses.replace(TOY_DAGGER, steps_per_env=64, mini_batch_count=1, teacher_mix_start=0.5,
                                 teacher_mix_decay=0.5)
    mixed = DAgger(toy_mlp(), teacher, TOY_ENVS, config, device="cpu")
    _, history = iterate(mixed, env, env.reset(), 2)
    assert [stats["teacher_mix"] for stats in history] == [0.5, 0.25]
    for stats in history:  # 1024 Bernoulli draws per iteration: a 4-sigma band
        assert abs(stats["teacher_step_fraction"] - stats["teacher_mix"]) < 4 * math.sqrt(0.25 / 1024)
    # Per env and per step: within one step some envs follow the teacher and some the student.
    per_step = mixed.storage.mixed.float().mean(-1)
    assert ((per_step > 0) & (per_step < 1)).any()


@pytest.mark.parametrize("make_student", [toy_cvae, toy_mlp], ids=["cvae", "mlp"])
def test_the_acting_student_learns_the_teacher_on_the_toy_env(make_student):
    """No teacher mixing: the student's own states, labelled by the teacher; the on-policy error falls."""
    config = dataclasses.replace(TOY_DAGGER, steps_per_env=16, epoch_count=4)
    learner = DAgger(make_student(), toy_teacher(), TOY_ENVS, config, device="cpu")
    env = StudentTargetEnv(TOY_ENVS, seed=4)
    _, history = iterate(learner, env, env.reset(), 25)
    first = sum(stats["rollout_action_error"] for stats in history[:3]) / 3
    last = sum(stats["rollout_action_error"] for stats in history[-3:]) / 3
    assert all(stats["teacher_step_fraction"] == 0.0 for stats in history)
    assert last < 0.3 * first
    assert history[-1]["loss_action"] < 0.3 * history[0]["loss_action"]


def test_the_prior_action_weight_adds_the_deployed_actions_error_to_the_loss():
    """``w · ||mu_0 - a_T||² / A`` on top of the paper's loss; ``mu_0`` the deployed action the rollout executed."""
    def learner(weight: float) -> DAgger:
        cvae = dataclasses.replace(TOY_CVAE, rollout_latent=LatentSource.PRIOR_MEAN, prior_action_weight=weight)
        network = CVAE(2, TOY_STUDENT_DIM, TOY_PROPRIO_DIM, 1, cvae, generator=torch.Generator().manual_seed(0))
        return DAgger(network, toy_teacher(), TOY_ENVS, TOY_DAGGER, device="cpu")

    plain, weighted = learner(0.0), learner(2.5)
    env = StudentTargetEnv(TOY_ENVS, seed=3)
    plain.collect(env, env.reset())
    batch = {key: value.clone() for key, value in plain.storage.flat().items()}
    valid = batch["valid"]
    deployed_error = (batch["student_actions"] - batch["teacher_actions"]).square().mean(-1)[valid].mean().item()
    assert deployed_error > 0.0
    base, with_prior = plain.evaluate(batch), weighted.evaluate(batch)
    assert with_prior["loss"] == pytest.approx(base["loss"] + 2.5 * deployed_error, rel=1e-5)
    assert with_prior["loss_action"] == base["loss_action"] and with_prior["kl"] == base["kl"]


def test_free_nats_above_every_samples_kl_leave_only_the_action_loss():
    """KL weight 1 with free nats far above any KL updates exactly as KL weight 0; with no free nats it does not."""
    def update(cvae: CVAEConfig):
        network = CVAE(2, TOY_STUDENT_DIM, TOY_PROPRIO_DIM, 1, cvae, generator=torch.Generator().manual_seed(0))
        learner = DAgger(network, toy_teacher(), TOY_ENVS, TOY_DAGGER, device="cpu")
        env = StudentTargetEnv(TOY_ENVS, seed=2)
        learner.collect(env, env.reset())
        return learner.update(), learner.state_dict()["network"]

    no_kl_stats, no_kl = update(dataclasses.replace(TOY_CVAE, kl_weight=0.0))
    free_stats, free = update(dataclasses.replace(TOY_CVAE, kl_weight=1.0, kl_free_nats=1e4))
    plain_stats, plain = update(dataclasses.replace(TOY_CVAE, kl_weight=1.0))
    for name in no_kl:
        torch.testing.assert_close(free[name], no_kl[name], rtol=1e-6, atol=1e-7, msg=name)
    assert no_kl_stats["kl"] > 0.0 and free_stats["kl"] == no_kl_stats["kl"]  # the logged KL is the unclamped one
    assert free_stats["loss"] == pytest.approx(no_kl_stats["loss"] + 1e4 / 1, rel=1e-6)
    assert plain_stats["kl"] != no_kl_stats["kl"]
    assert not torch.allclose(plain["encoder.mean.weight"], no_kl["encoder.mean.weight"])


# Data parallelism ------------------------------------------------------------------------------------------------

WORLD_SIZE = 2
PARALLEL = dataclasses.replace(TOY_DAGGER, mini_batch_count=1, epoch_count=3)


def _worker(rank: int, port: int, initial_state, snapshot, out_dir: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), LOCAL_RANK=str(rank),
                      WORLD_SIZE=str(WORLD_SIZE))
    torch.set_num_threads(1)
    context = init_distributed(device="cpu")
    try:
        half = TOY_ENVS // WORLD_SIZE
        learner = DAgger(toy_mlp(seed=rank), toy_teacher(), half, PARALLEL, device="cpu", distributed=context)
        if rank == 0:
            learner.network.load_state_dict(initial_state["network"])
            learner.normalizers.load_state_dict(initial_state["normalizers"])
        context.broadcast_module_(learner.network)
        context.broadcast_module_(learner.normalizers)
        storage, envs = learner.storage, slice(rank * half, (rank + 1) * half)
        for key, buffer in storage.obs.items():
            buffer.copy_(snapshot[f"obs/{key}"][:, envs])
        for name in ("teacher_actions", "student_actions", "mixed", "valid"):
            getattr(storage, name).copy_(snapshot[name][:, envs])
        storage.step = storage.step_count
        stats = learner.update()
        torch.save({"state": learner.state_dict(), "stats": stats}, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        destroy_distributed()


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_two_processes_update_like_one_process_on_the_concatenated_data(tmp_path):
    learner = DAgger(toy_mlp(), toy_teacher(), TOY_ENVS, PARALLEL, device="cpu")
    env = StudentTargetEnv(TOY_ENVS, seed=2)
    env.poison([3, 12])  # invalid samples on both halves
    learner.collect(env, env.reset())
    storage = learner.storage
    snapshot = {f"obs/{key}": buffer.clone() for key, buffer in storage.obs.items()}
    snapshot |= {name: getattr(storage, name).clone() for name in ("teacher_actions", "student_actions", "mixed",
                                                                  "valid")}
    initial_state = copy.deepcopy(learner.state_dict())
    expected_stats = learner.update()
    expected = learner.state_dict()

    mp.spawn(_worker, args=(_free_port(), initial_state, snapshot, str(tmp_path)), nprocs=WORLD_SIZE)
    results = [torch.load(tmp_path / f"rank{rank}.pt", weights_only=False) for rank in range(WORLD_SIZE)]
    for result in results:
        for name, param in expected["network"].items():
            torch.testing.assert_close(result["state"]["network"][name], param, rtol=0.0, atol=1e-6, msg=name)
        for name, buffer in expected["normalizers"].items():
            torch.testing.assert_close(result["state"]["normalizers"][name], buffer, rtol=1e-9, atol=1e-9, msg=name)
        for key in ("loss", "loss_action", "rollout_action_error", "teacher_step_fraction", "grad_norm"):
            assert result["stats"][key] == pytest.approx(expected_stats[key], rel=1e-5, abs=1e-7), key
    assert not torch.allclose(expected["network"]["mlp.0.weight"], initial_state["network"]["mlp.0.weight"])


# The tracking env ------------------------------------------------------------------------------------------------

ENV_COUNT = 8
REAL_DAGGER = DAggerConfig(steps_per_env=16, epoch_count=4, mini_batch_count=2, learning_rate=1e-3)


@pytest.fixture(scope="module")
def tracking_setup(device):
    """The stage-2 env (dynamics randomisation, noise level 1), a random teacher, and the env's state after both."""
    from unitracker.env import TrackingEnv, student_env_config
    from unitracker.motion.generator import generate_default_clips
    from unitracker.motion.library import MotionLibrary

    clips = generate_default_clips(seed_count=1, families=("idle_sway", "squat"))
    env = TrackingEnv(student_env_config(ENV_COUNT, noise_level=1), MotionLibrary.from_clips(clips, device=device),
                      device=device)
    teacher = make_random_teacher(env)
    return env, teacher, env.state_dict()


@pytest.fixture
def tracking(tracking_setup):
    """The env restored to its fixture state (each test independent of the others) and the teacher."""
    env, teacher, state = tracking_setup
    env.load_state_dict(state)
    return env, teacher


def make_random_teacher(env) -> PPO:
    """An untrained teacher (ActorCritic + PPO) whose actions are a random function of the joint positions only.

    Its first layer keeps only the ``q - q_default`` columns of the oracle observation (rescaled to unit-scale
    pre-activations), so its labels are a function of what the student also sees (its latest proprio step, with
    noise): the distillation error can go to the noise floor. Its normaliser is fitted on a short zero-action run,
    as a trained teacher's would be.
    """
    from unitracker.layout import TEACHER_JOINT_POS

    layout = env.obs_layout
    nets = ActorCriticConfig(actor_hidden_dims=(64,), critic_hidden_dims=(16,), actor_output_gain=0.5)
    model = ActorCritic(layout.teacher_size, layout.critic_size, env.joint_count, nets,
                        generator=torch.Generator().manual_seed(11))
    joint_pos = slice(TEACHER_JOINT_POS, TEACHER_JOINT_POS + layout.joint_count)
    with torch.no_grad():
        weight = model.actor[0].weight
        kept = weight[:, joint_pos] * math.sqrt(layout.teacher_size / layout.joint_count)
        weight.zero_()
        weight[:, joint_pos] = kept
    teacher = PPO(model, 1, PPOConfig(steps_per_env=1, mini_batch_count=1), device="cpu")
    obs = env.reset()
    for _ in range(16):
        teacher.normalizers["teacher"].update(obs["teacher"])
        obs = env.step(torch.zeros(ENV_COUNT, env.joint_count))[0]
    teacher.normalizers.eval()
    return teacher


def real_student(env, arch: str):
    layout = env.obs_layout
    generator = torch.Generator().manual_seed(0)
    if arch == "cvae":
        config = CVAEConfig(latent_dim=16, encoder_hidden_dims=(64,), prior_hidden_dims=(64,),
                            decoder_hidden_dims=(64,))
        return CVAE(layout.teacher_size, layout.student_size, layout.history_length * layout.proprio_size,
                    env.joint_count, config, generator=generator)
    return MLPStudent(layout.teacher_size, layout.student_size, env.joint_count, MLPStudentConfig(hidden_dims=(64,)),
                      generator=generator)


@pytest.mark.parametrize("arch", ["cvae", "mlp"])
def test_dagger_loss_decreases_on_the_tracking_env(tracking, arch):
    """The teacher drives (mixing 1): a random teacher cannot balance, and a student imitating it on its own
    states walks the robot into ever new falls, so only the teacher's state distribution is stationary enough
    to compare losses across a few iterations. The student acting is tested on the toy env."""
    tracking_env, teacher = tracking
    config = dataclasses.replace(REAL_DAGGER, teacher_mix_start=1.0, teacher_mix_decay=1.0)
    learner = DAgger(real_student(tracking_env, arch), teacher.act_inference, ENV_COUNT, config, device="cpu")
    obs = learner.collect(tracking_env, tracking_env.reset())
    held_out = {key: value.clone() for key, value in learner.storage.flat().items()}
    before = learner.evaluate(held_out)
    _, history = iterate(learner, tracking_env, obs, 6)
    after = learner.evaluate(held_out)
    for stats in history:
        assert all(math.isfinite(v) for k, v in stats.items() if not k.startswith("episode")), stats
        assert stats["teacher_step_fraction"] == 1.0
    assert after["loss_action"] < 0.5 * before["loss_action"]
    assert history[-1]["loss_action"] < history[0]["loss_action"]
    assert history[-1]["action_std_mean"] < history[0]["action_std_mean"]
    if arch == "cvae":
        assert history[0]["kl"] > 0.0 and all(stats["kl"] >= 0.0 for stats in history)
    else:
        assert all(stats["kl"] == 0.0 for stats in history)


def test_deployed_student_ignores_teacher_only_inputs(tracking):
    tracking_env, teacher = tracking
    learner = DAgger(real_student(tracking_env, "cvae"), teacher.act_inference, ENV_COUNT, REAL_DAGGER, device="cpu")
    obs = learner.collect(tracking_env, tracking_env.reset())
    learner.update()  # non-trivial normalisers and weights
    clean = {key: value.clone() for key, value in obs.items()}
    perturbed = dict(clean)
    generator = torch.Generator().manual_seed(5)
    for key in ("teacher", "critic"):
        perturbed[key] = clean[key] + torch.randn(clean[key].shape, generator=generator)

    deployed = learner.deployed()
    assert torch.equal(learner.act_inference(clean), learner.act_inference(perturbed))
    assert torch.equal(deployed(clean["student"]), learner.act_inference(clean))
    learner.storage.clear()
    executed_clean = learner.act(clean)
    executed_perturbed = learner.act(perturbed)  # the rollout action is the deployed one (prior mean)
    assert torch.equal(executed_clean, executed_perturbed)
    assert torch.equal(executed_clean, learner.act_inference(clean))
    # The check can fail: the teacher's labels and the training path do read the oracle observation,
    teacher_clean, teacher_perturbed = learner.storage.teacher_actions[:2]
    assert not torch.allclose(teacher_clean, teacher_perturbed)
    network, key = learner.network, "teacher"
    with torch.no_grad():
        prior_mean, _ = network.prior_distribution(learner.normalize("student", clean["student"]))
        posterior = [network.posterior_distribution(learner.normalize(key, o[key]), prior_mean)[0]
                     for o in (clean, perturbed)]
    assert not torch.allclose(*posterior)
    # and the deployed action does read the deployable observation.
    noisy_student = clean["student"] + torch.randn(clean["student"].shape, generator=generator)
    assert not torch.allclose(learner.act_inference(clean), learner.act_inference({"student": noisy_student}))
