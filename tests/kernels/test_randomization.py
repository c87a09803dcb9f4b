"""Domain randomisation kernels: ranges, spread, masking, no accumulation, env-count independence, perturbations.

The Newton model is a stand-in of flat Warp arrays with the model's field names (per-world slices of
``ENV_COUNT`` worlds of 30 bodies, 29 DoFs and ``SHAPE_COUNT`` robot shapes, plus one global ground shape).
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest
import warp as wp

from oracle import BODY_COUNT
from structs import tracking_data
from unitracker import robot
from unitracker.env.config import RandomizationConfig
from unitracker.layout import (
    PRIVILEGED_ACTION_DELAY,
    PRIVILEGED_COM_OFFSET,
    PRIVILEGED_FRICTION,
    PRIVILEGED_KD_SCALE,
    PRIVILEGED_KP_SCALE,
    PRIVILEGED_MASS_SCALE,
    PRIVILEGED_SIZE,
    ROOT_DOF_COUNT,
    ROOT_LIN_VEL,
)
from unitracker.kernels.randomization import NominalModel, advance_draws, draw_asset, draw_dynamics, perturb

TOLERANCE = 1e-5
INVERSE_TOLERANCE = 1e-4  # float32 inverse of inertias with condition numbers up to ~100
ENV_COUNT = 16
DOF_COUNT = 29
SHAPE_COUNT = 3
MAX_DELAY = 2
SENTINEL = 7.0
GROUND_MU = 0.123
TORSO = robot.BODY_NAMES.index("torso_link")
DYNAMICS_PRIVILEGED = [PRIVILEGED_KP_SCALE, PRIVILEGED_KD_SCALE, PRIVILEGED_ACTION_DELAY]
HORIZONTAL = slice(ROOT_LIN_VEL, ROOT_LIN_VEL + 2)  # root linear velocity x, y in joint_qd
CONFIG = RandomizationConfig(seed=5, asset=True, dynamics=True, delay=True)
# Ranges away from 1 and 0: a draw applied to the previous draw instead of the nominal value leaves them.
NARROW = dataclasses.replace(CONFIG, mass_scale_range=(1.5, 1.6), com_offset_range=(0.1, 0.2),
                             gain_scale_range=(1.5, 1.6), effort_scale_range=(1.5, 1.6))


def _f32(x):
    return np.ascontiguousarray(x, dtype=np.float32)


def _nominal_np(env_count: int, rng: np.random.Generator) -> dict:
    """Random nominal per-world fields of ``env_count`` worlds (smaller benches take the first rows)."""
    a = rng.normal(size=(env_count, BODY_COUNT, 3, 3))
    return {
        "body_mass": rng.uniform(0.5, 5.0, (env_count, BODY_COUNT)),
        "body_inertia": a @ np.swapaxes(a, -1, -2) + 0.5 * np.eye(3),
        "body_com": rng.normal(scale=0.05, size=(env_count, BODY_COUNT, 3)),
        "joint_target_ke": rng.uniform(20.0, 200.0, (env_count, DOF_COUNT)),
        "joint_target_kd": rng.uniform(1.0, 10.0, (env_count, DOF_COUNT)),
        "joint_effort_limit": rng.uniform(5.0, 140.0, (env_count, DOF_COUNT)),
    }


_DTYPE = {"body_inertia": wp.mat33, "body_com": wp.vec3}


class _Bench:
    """The stand-in model, the nominal copies and the per-env randomisation buffers of ``env_count`` envs."""

    def __init__(self, nominal: dict, env_count: int, device):
        self.env_count = env_count
        self.nominal_np = {k: v[:env_count] for k, v in nominal.items()}
        self.nominal = NominalModel(shape_count=SHAPE_COUNT, **{
            k: wp.array(_f32(v), dtype=_DTYPE.get(k, float), device=device) for k, v in self.nominal_np.items()})
        flat = {k: _f32(v.reshape((env_count * v.shape[1],) + v.shape[2:])) for k, v in self.nominal_np.items()}
        mu = np.full(env_count * SHAPE_COUNT + 1, GROUND_MU, dtype=np.float32)
        starts = np.append(np.arange(env_count + 1) * SHAPE_COUNT, env_count * SHAPE_COUNT + 1).astype(np.int32)
        self.model = types.SimpleNamespace(
            device=wp.get_device(device),
            shape_material_mu=wp.array(mu, device=device),
            shape_world_start=wp.array(starts, dtype=wp.int32, device=device),
            body_mass=wp.array(flat["body_mass"], device=device),
            body_inv_mass=wp.array(1.0 / flat["body_mass"], device=device),
            body_inertia=wp.array(flat["body_inertia"], dtype=wp.mat33, device=device),
            body_inv_inertia=wp.array(_f32(np.linalg.inv(flat["body_inertia"])), dtype=wp.mat33, device=device),
            body_com=wp.array(flat["body_com"], dtype=wp.vec3, device=device),
            joint_target_ke=wp.array(flat["joint_target_ke"], device=device),
            joint_target_kd=wp.array(flat["joint_target_kd"], device=device),
            joint_effort_limit=wp.array(flat["joint_effort_limit"], device=device),
        )
        self.data = tracking_data(env_count, device, max_delay=MAX_DELAY,
                                  privileged=np.full((env_count, PRIVILEGED_SIZE), SENTINEL),
                                  action_delay=np.full(env_count, 9))
        d = self.data
        self.draw_count, self.privileged, self.mass_scale = d.draw_count, d.privileged, d.mass_scale
        self.action_delay, self.gain_scale = d.action_delay, d.gain_scale
        self.device = device

    def mask(self, values=None) -> wp.array:
        values = np.ones(self.env_count, bool) if values is None else np.asarray(values, bool)
        return wp.array(values, dtype=wp.bool, device=self.device)

    def draw_asset(self, config=CONFIG, mask=None) -> None:
        """Draw the asset properties and count the draw, as one asset-only TrackingEnv.apply_randomization does."""
        mask = self.mask(mask)
        draw_asset(config, self.nominal, self.model, self.data, mask)
        advance_draws(mask, self.draw_count)

    def draw_dynamics(self, config=CONFIG, mask=None) -> None:
        draw_dynamics(config, self.nominal, self.model, self.data, self.mask(mask))

    def snapshot(self) -> dict:
        """Copies of every array the draws write, per env where the field is per env (CPU ``numpy()`` is a view)."""
        e = self.env_count
        m = self.model
        out = {name: getattr(m, name).numpy().reshape((e, -1) + getattr(m, name).numpy().shape[1:]).copy()
               for name in ("body_mass", "body_inv_mass", "body_inertia", "body_inv_inertia", "body_com",
                            "joint_target_ke", "joint_target_kd", "joint_effort_limit")}
        mu = m.shape_material_mu.numpy().copy()
        out["shape_mu"], out["ground_mu"] = mu[:-1].reshape(e, SHAPE_COUNT), mu[-1]
        for name in ("draw_count", "privileged", "mass_scale", "action_delay", "gain_scale"):
            out[name] = getattr(self, name).numpy().copy()
        return out


@pytest.fixture(scope="module")
def nominal() -> dict:
    return _nominal_np(ENV_COUNT, np.random.default_rng(0))


@pytest.fixture
def bench(nominal, device) -> _Bench:
    return _Bench(nominal, ENV_COUNT, device)


def _in_range(x, bounds) -> bool:
    return bool(np.all(x >= bounds[0] - TOLERANCE) and np.all(x <= bounds[1] + TOLERANCE))


def _scales(s: dict, nominal: dict) -> dict:
    """Drawn multipliers and offsets recovered from the model fields against the nominal values."""
    hinge = slice(ROOT_DOF_COUNT, None)
    return {
        "mass": s["body_mass"] / nominal["body_mass"],
        "com": s["body_com"][:, TORSO] - nominal["body_com"][:, TORSO],
        "kp": s["joint_target_ke"][:, hinge] / nominal["joint_target_ke"][:, hinge],
        "kd": s["joint_target_kd"][:, hinge] / nominal["joint_target_kd"][:, hinge],
        "effort": s["joint_effort_limit"][:, hinge] / nominal["joint_effort_limit"][:, hinge],
    }


# Asset ---------------------------------------------------------------------------------------------------------------


def test_asset_draws_in_range_and_consistent(bench):
    """Friction, mass scale (inertia alike, inverses updated) and torso COM offset lie in range; summary matches."""
    bench.draw_asset()
    s, n = bench.snapshot(), bench.nominal_np
    c = _scales(s, n)
    mu = s["shape_mu"]
    assert _in_range(mu, CONFIG.friction_range)
    np.testing.assert_array_equal(mu, np.repeat(mu[:, :1], SHAPE_COUNT, axis=1))  # one friction per env
    assert s["ground_mu"] == np.float32(GROUND_MU)  # other worlds' and global shapes untouched
    assert _in_range(c["mass"], CONFIG.mass_scale_range)
    np.testing.assert_allclose(s["body_inv_mass"], 1.0 / s["body_mass"], rtol=TOLERANCE)
    np.testing.assert_allclose(s["body_inertia"], n["body_inertia"] * c["mass"][..., None, None], rtol=TOLERANCE,
                               atol=TOLERANCE)
    identity = np.broadcast_to(np.eye(3), n["body_inertia"].shape)
    np.testing.assert_allclose(s["body_inv_inertia"] @ s["body_inertia"], identity, atol=INVERSE_TOLERANCE)
    np.testing.assert_allclose(s["mass_scale"], c["mass"], rtol=TOLERANCE)
    assert _in_range(c["com"], CONFIG.com_offset_range)
    others = np.arange(BODY_COUNT) != TORSO
    np.testing.assert_allclose(s["body_com"][:, others], n["body_com"][:, others], atol=TOLERANCE, rtol=0)
    p = s["privileged"]
    np.testing.assert_allclose(p[:, PRIVILEGED_FRICTION], mu[:, 0], rtol=TOLERANCE)
    np.testing.assert_allclose(p[:, PRIVILEGED_MASS_SCALE], c["mass"].mean(-1), rtol=TOLERANCE)
    np.testing.assert_allclose(p[:, PRIVILEGED_COM_OFFSET:PRIVILEGED_COM_OFFSET + 3], c["com"], atol=TOLERANCE)
    np.testing.assert_array_equal(p[:, DYNAMICS_PRIVILEGED], SENTINEL)  # the dynamics' part is not the asset draw's
    np.testing.assert_array_equal(s["draw_count"], 1)


def test_com_offset_axes_are_drawn_separately(bench):
    """Draw the torso COM offset independently per axis (x, y, z differ)."""
    bench.draw_asset()
    com = _scales(bench.snapshot(), bench.nominal_np)["com"]
    assert not np.allclose(com[:, 0], com[:, 1]) and not np.allclose(com[:, 1], com[:, 2])


# Dynamics ------------------------------------------------------------------------------------------------------------


def test_dynamics_draws_in_range_and_consistent(bench):
    """kp, kd and effort scales lie in range on the hinge DoFs only; the delay is an integer in [0, max]."""
    before = bench.snapshot()
    bench.draw_dynamics()
    s, n = bench.snapshot(), bench.nominal_np
    c = _scales(s, n)
    assert _in_range(c["kp"], CONFIG.gain_scale_range) and _in_range(c["kd"], CONFIG.gain_scale_range)
    assert _in_range(c["effort"], CONFIG.effort_scale_range)
    for name in ("joint_target_ke", "joint_target_kd", "joint_effort_limit"):
        root = slice(0, ROOT_DOF_COUNT)
        np.testing.assert_array_equal(s[name][:, root], before[name][:, root])  # root DoFs untouched
    np.testing.assert_allclose(s["gain_scale"][..., 0], c["kp"], rtol=TOLERANCE)
    np.testing.assert_allclose(s["gain_scale"][..., 1], c["kd"], rtol=TOLERANCE)
    assert np.all((s["action_delay"] >= 0) & (s["action_delay"] <= MAX_DELAY))
    p = s["privileged"]
    np.testing.assert_allclose(p[:, PRIVILEGED_KP_SCALE], c["kp"].mean(-1), rtol=TOLERANCE)
    np.testing.assert_allclose(p[:, PRIVILEGED_KD_SCALE], c["kd"].mean(-1), rtol=TOLERANCE)
    np.testing.assert_array_equal(p[:, PRIVILEGED_ACTION_DELAY], s["action_delay"].astype(np.float32))
    np.testing.assert_array_equal(s["draw_count"], 0)  # read, not advanced


def test_dynamics_off_restores_nominal(bench):
    """With gains and delay off, a draw writes the nominal gains, unit scales and zero delay."""
    bench.draw_dynamics(NARROW)
    bench.draw_dynamics(dataclasses.replace(CONFIG, dynamics=False, delay=False))
    s, n = bench.snapshot(), bench.nominal_np
    for name in ("joint_target_ke", "joint_target_kd", "joint_effort_limit"):
        np.testing.assert_allclose(s[name][:, ROOT_DOF_COUNT:], n[name][:, ROOT_DOF_COUNT:], rtol=TOLERANCE)
    np.testing.assert_array_equal(s["gain_scale"], 1.0)
    np.testing.assert_array_equal(s["action_delay"], 0)
    np.testing.assert_array_equal(s["privileged"][:, DYNAMICS_PRIVILEGED], np.tile([1.0, 1.0, 0.0], (ENV_COUNT, 1)))


def test_dynamics_redraw_repeats_unless_the_counter_advances(bench):
    """Redraw dynamics alone: the counter is read, not advanced, so the draw repeats until advance_draws counts one
    (TrackingEnv.apply_randomization calls it once per apply, whichever draws ran)."""
    bench.draw_dynamics()
    first = bench.snapshot()
    bench.draw_dynamics()
    np.testing.assert_array_equal(bench.snapshot()["gain_scale"], first["gain_scale"])
    advance_draws(bench.mask(None), bench.draw_count)
    bench.draw_dynamics()
    assert not np.array_equal(bench.snapshot()["gain_scale"], first["gain_scale"])


def test_kp_and_kd_are_drawn_separately(bench):
    """Draw the kp and kd multipliers of a joint separately (as RandomizationConfig.gain_scale_range says)."""
    bench.draw_dynamics()
    c = _scales(bench.snapshot(), bench.nominal_np)
    assert not np.allclose(c["kp"], c["kd"])


# Shared properties ---------------------------------------------------------------------------------------------------


def test_draws_vary_across_envs(bench):
    """Give at least two distinct values over 16 envs for every randomised quantity."""
    bench.draw_asset()
    bench.draw_dynamics()
    s = bench.snapshot()
    c = _scales(s, bench.nominal_np)
    quantities = {"friction": s["shape_mu"][:, 0], "mass": c["mass"][:, TORSO], "com_x": c["com"][:, 0],
                  "com_z": c["com"][:, 2], "kp": c["kp"][:, 0], "kd": c["kd"][:, 5], "effort": c["effort"][:, 9],
                  "delay": s["action_delay"]}
    for name, values in quantities.items():
        assert len(np.unique(np.round(values, 6))) >= 2, name
    assert len(np.unique(np.round(c["mass"][0], 6))) >= 2  # per link, not one scale per env


def test_only_masked_envs_change(bench):
    """Leave every field of the envs outside the mask bitwise unchanged, and change the masked ones."""
    mask = np.arange(ENV_COUNT) % 3 == 1
    before = bench.snapshot()
    bench.draw_asset(mask=mask)
    bench.draw_dynamics(mask=mask)
    after = bench.snapshot()
    for name, value in after.items():
        if name == "ground_mu":
            assert value == before[name]
            continue
        np.testing.assert_array_equal(value[~mask], before[name][~mask], err_msg=name)
        assert not np.array_equal(value[mask], before[name][mask]), name


def test_redraw_starts_from_nominal(bench):
    """Draw twice (as two rollouts do): the second draw is in range of the nominal values and differs from the first."""
    draws = []
    for _ in range(2):
        bench.draw_asset(NARROW)  # advances the draw counter, which the dynamics draw then reads
        bench.draw_dynamics(NARROW)
        draws.append(_scales(bench.snapshot(), bench.nominal_np))
    for name, bounds in (("mass", NARROW.mass_scale_range), ("com", NARROW.com_offset_range),
                         ("kp", NARROW.gain_scale_range), ("kd", NARROW.gain_scale_range),
                         ("effort", NARROW.effort_scale_range)):
        assert _in_range(draws[1][name], bounds), name
        assert not np.allclose(draws[1][name], draws[0][name]), name


def test_draws_do_not_depend_on_the_env_count(nominal, device):
    """Envs 0..3 of a 4-env and of an 8-env bench get bitwise the same draws."""
    results = []
    for env_count in (4, 8):
        bench = _Bench(nominal, env_count, device)
        bench.draw_asset()
        bench.draw_dynamics()
        results.append(bench.snapshot())
    for name, value in results[0].items():
        if name != "ground_mu":
            np.testing.assert_array_equal(results[1][name][:4], value, err_msg=name)


# Per-step perturbations ----------------------------------------------------------------------------------------------


def _perturb(config, env_count: int, step: int, episode_step, device) -> tuple[np.ndarray, np.ndarray]:
    data = tracking_data(env_count, device, joint_f=np.full((env_count, DOF_COUNT), SENTINEL),
                         step_count=np.array([step]), episode_step=np.broadcast_to(episode_step, env_count))
    perturb(config, data)
    return data.joint_f.numpy(), data.joint_qd.numpy()


def test_torque_noise_on_hinges_with_the_configured_spread(device):
    """Write Gaussian torque noise of the configured std to the 23 hinge DoFs only, fresh each step."""
    f, _ = _perturb(CONFIG, ENV_COUNT, 10, 1, device)
    np.testing.assert_array_equal(f[:, :ROOT_DOF_COUNT], SENTINEL)
    noise = f[:, ROOT_DOF_COUNT:]
    assert abs(noise.std() / CONFIG.torque_noise_std - 1.0) < 0.2
    assert abs(noise.mean()) < 0.2 * CONFIG.torque_noise_std
    assert not np.allclose(_perturb(CONFIG, ENV_COUNT, 11, 1, device)[0][:, ROOT_DOF_COUNT:], noise)
    small, _ = _perturb(CONFIG, 4, 10, 1, device)
    np.testing.assert_array_equal(small, f[:4])  # independent of the env count


def test_pushes_are_periodic_bounded_and_horizontal(device):
    """Push each env once per interval, at per-env phases, by at most push_velocity in x and y only."""
    interval = 5
    config = dataclasses.replace(CONFIG, push_interval_steps=interval)
    pushed = np.zeros((2 * interval, ENV_COUNT), bool)
    for s in range(2 * interval):
        _, qd = _perturb(config, ENV_COUNT, 100 + s, s, device)
        np.testing.assert_array_equal(qd[:, HORIZONTAL.stop:], 0.0)
        assert np.all(np.abs(qd[:, HORIZONTAL]) <= config.push_velocity + TOLERANCE)
        pushed[s] = np.any(qd[:, HORIZONTAL] != 0.0, axis=1)
    np.testing.assert_array_equal(pushed.sum(axis=0), 2)
    first = pushed.argmax(axis=0)
    np.testing.assert_array_equal(pushed[first + interval, np.arange(ENV_COUNT)], True)
    assert len(np.unique(first)) >= 2  # envs are not all pushed on the same step
    _, qd = _perturb(dataclasses.replace(config, push_interval_steps=0), ENV_COUNT, 100, interval - 1, device)
    np.testing.assert_array_equal(qd, 0.0)
