"""Double-support families: both feet stay planted, the IK moves the pelvis to keep the CoM over the feet.

Each writer follows :data:`unitracker.motion.generator.style.Writer`.
"""

from __future__ import annotations

import numpy as np

from unitracker.motion.generator.plan import MotionBuilder
from unitracker.motion.generator.profiles import envelope, plateau
from unitracker.motion.generator.style import SIDES, add_arm_style, arm, leg, local_time, merge, pick, ramp_for, uniform

__all__ = ["write_arms", "write_bow", "write_deep_squat", "write_floor_reach", "write_idle_sway", "write_squat",
           "write_torso", "write_weight_shift"]

TAU = 2.0 * np.pi


def _sine(rng: np.random.Generator, t: np.ndarray, period_range: tuple[float, float]) -> np.ndarray:
    """``sin(2π t / P + φ)`` with a random period P [s] and phase φ."""
    return np.sin(TAU * t / rng.uniform(*period_range) + rng.uniform(0.0, TAU))


def _soft_positive(x: np.ndarray, width: float = 0.05) -> np.ndarray:
    """A smooth ``max(x, 0)`` [rad]: ``(x + sqrt(x² + width²)) / 2 − width / 2``, 0 at x = 0."""
    return 0.5 * (x + np.sqrt(x * x + width * width)) - 0.5 * width


def _repetitions(t: np.ndarray, duration: float, period_range: tuple[float, float], rng: np.random.Generator,
                 ramp: float) -> np.ndarray:
    """0 → 1 → 0 repetitions ``(1 − cos)/2`` of a random period between rests of ``ramp / 2`` [s] at both ends,
    as a fraction [0, 1].

    The period is stretched so that a whole number of repetitions fits between the rests: the motion ends at 0
    with zero velocity without the envelope having to cut a repetition short.
    """
    rest = 0.5 * ramp
    active = duration - 2.0 * rest
    count = max(1, int(round(active / rng.uniform(*period_range))))
    phase = np.clip((t - rest) / active, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(TAU * count * phase)) * envelope(t, duration, rest)


def write_idle_sway(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Standing with a small CoM sway, knee 'breathing', a little waist and arm motion."""
    frames = b.hold(duration)
    t = local_time(b, frames)
    env = envelope(t, duration, ramp_for(duration))
    sway = np.stack([uniform(rng, 0.004, 0.02, scale) * _sine(rng, t, (2.5, 5.0)),
                     uniform(rng, 0.008, 0.035, scale) * _sine(rng, t, (2.0, 5.0))], axis=-1)
    b.add_com(frames, env[:, None] * sway)
    knees = uniform(rng, 0.0, 0.1, scale) * env * (0.5 + 0.5 * _sine(rng, t, (2.0, 4.0)))
    b.add_joints(frames, merge(*(leg(s, hip_pitch=-knees / 2, knee=knees, ankle_pitch=-knees / 2) for s in SIDES)))
    b.add_joints(frames, {"waist_yaw_joint": env * uniform(rng, 0.0, 0.12, scale) * _sine(rng, t, (3.0, 6.0))})
    for side in SIDES:
        b.add_joints(frames, arm(side, pitch=env * uniform(rng, 0.0, 0.12, scale) * _sine(rng, t, (2.0, 5.0))))
    add_arm_style(b, frames, rng, scale)


def _squats(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float, *,
            period: tuple[float, float], knee: tuple[float, float], lean: tuple[float, float],
            ankle_share: float) -> tuple[slice, np.ndarray]:
    """Repeated squats with flat feet: knee k, hip −k/2 − lean, ankle −``ankle_share``·k, the pelvis pitched by the
    lean. Returns the frames and the depth profile in [0, 1]."""
    frames = b.hold(duration)
    t = local_time(b, frames)
    depth = _repetitions(t, duration, period, rng, ramp_for(duration))
    bend = uniform(rng, *knee, scale) * depth
    tilt = uniform(rng, *lean, scale) * depth
    b.add_joints(frames, merge(*(leg(s, hip_pitch=-bend / 2 - tilt, knee=bend, ankle_pitch=-ankle_share * bend)
                                 for s in SIDES)))
    b.add_root(frames, pitch=tilt)
    return frames, depth


def write_squat(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Squats and half-squats: knee k, hip −k/2, ankle −k/2 (flat feet), optionally arms forward and a lean."""
    frames, depth = _squats(b, rng, scale, duration, period=(1.8, 4.0), knee=(0.2, 0.85), lean=(0.0, 0.2),
                            ankle_share=0.5)
    if rng.uniform() < 0.6:
        reach = uniform(rng, 0.3, 1.3, scale) * depth
        for side in SIDES:
            b.add_joints(frames, arm(side, pitch=-reach, elbow=-0.4 * reach * rng.uniform()))
    add_arm_style(b, frames, rng, scale)


def write_arms(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Arm swings (in or out of phase), reaches (one or both arms, several targets) or circles."""
    frames = b.hold(duration)
    t = local_time(b, frames)
    ramp = ramp_for(duration)
    env = envelope(t, duration, ramp)
    mode = pick(rng, ("swing", "reach", "circle"))
    if mode == "swing":
        period = rng.uniform(1.0, 2.5)
        opposite = rng.uniform() < 0.6
        amplitude = uniform(rng, 0.3, 0.9, scale)
        for k, side in enumerate(SIDES):
            sign = -1.0 if (opposite and k == 1) else 1.0
            wave = np.sin(TAU * t / period) * sign
            b.add_joints(frames, arm(side, pitch=env * amplitude * wave,
                                     elbow=env * uniform(rng, 0.0, 0.5, scale) * (0.5 + 0.5 * wave)))
    elif mode == "reach":
        count = int(rng.integers(1, 4))
        edges = np.linspace(0.0, duration, count + 1)
        for i in range(count):
            phase = (t - edges[i]) / (edges[i + 1] - edges[i])
            shape = plateau(phase, uniform(rng, 0.25, 0.45), start=0.05)
            sides = pick(rng, (("left",), ("right",), SIDES))
            pitch, roll = uniform(rng, -1.8, -0.3, scale), uniform(rng, -0.1, 1.2, scale)
            elbow = uniform(rng, -0.6, 0.4, scale)
            for side in sides:
                b.add_joints(frames, arm(side, pitch=shape * pitch, roll=shape * roll, elbow=shape * elbow,
                                         yaw=shape * uniform(rng, -0.3, 0.3, scale)))
    else:
        period = rng.uniform(1.5, 3.5)
        radius = uniform(rng, 0.2, 0.6, scale)
        direction = pick(rng, (-1.0, 1.0))
        for side in SIDES:
            angle = TAU * t / period * direction
            b.add_joints(frames, arm(side, pitch=env * radius * (np.sin(angle) - 0.5),
                                     roll=env * radius * (1.0 - np.cos(angle)) * 0.5 + env * 0.15 * scale,
                                     elbow=env * uniform(rng, -0.3, 0.2, scale)))
    add_arm_style(b, frames, rng, scale)


def write_torso(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Torso twists (waist yaw), side bends (waist roll) and forward bends (waist pitch), alone or mixed."""
    frames = b.hold(duration)
    t = local_time(b, frames)
    env = envelope(t, duration, ramp_for(duration))
    main = pick(rng, ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint", "mixed"))
    ranges = {"waist_yaw_joint": (0.2, 0.9), "waist_roll_joint": (0.08, 0.38), "waist_pitch_joint": (0.08, 0.4)}
    waist = {}
    for joint, (low, high) in ranges.items():
        amplitude = uniform(rng, low, high, scale) * (1.0 if main in (joint, "mixed") else 0.15)
        wave = _sine(rng, t, (2.0, 5.0))
        if joint == "waist_pitch_joint":
            wave = 0.5 * (1.0 + wave)  # bends forward more than back
        waist[joint] = env * amplitude * wave
    b.add_joints(frames, waist)
    # In a side bend the arm on the low side would slide down the thigh: it opens sideways instead, and both
    # arms open a little for the twists. Positive waist roll lowers the right shoulder.
    roll = waist["waist_roll_joint"]
    b.add_joints(frames, merge(arm("left", roll=1.5 * _soft_positive(-roll) + 0.1 * env),
                               arm("right", roll=1.5 * _soft_positive(roll) + 0.1 * env)))
    # Arms counter-swing a little against the twist.
    twist = uniform(rng, 0.0, 0.3, scale) * env * _sine(rng, t, (2.0, 5.0))
    b.add_joints(frames, merge(arm("left", pitch=twist), arm("right", pitch=-twist)))
    add_arm_style(b, frames, rng, scale)


def write_weight_shift(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Lateral (and some fore-aft) weight shifts between the planted feet: hip and ankle roll move the pelvis."""
    frames = b.hold(duration)
    t = local_time(b, frames)
    env = envelope(t, duration, ramp_for(duration))
    lateral = uniform(rng, 0.25, 0.7, scale) * b.half_width * env * _sine(rng, t, (2.0, 5.0))
    forward = uniform(rng, 0.0, 0.025, scale) * env * _sine(rng, t, (2.5, 5.0))
    b.add_com(frames, np.stack([forward, lateral], axis=-1))
    # Hip and ankle roll that shift the pelvis over the loaded foot (the IK refines them).
    roll = lateral / 0.7
    b.add_joints(frames, merge(leg("left", hip_roll=-roll, ankle_roll=roll),
                               leg("right", hip_roll=roll, ankle_roll=-roll)))
    b.add_root(frames, roll=uniform(rng, -0.4, 0.4) * roll)
    add_arm_style(b, frames, rng, scale)


def _bends(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float, *, rise: tuple[float, float],
           hips: tuple[float, float], knee: tuple[float, float], waist: tuple[float, float], arms) -> slice:
    """One or two bends forward at the hips and waist with the knees bent (flat feet), each a plateau; ``arms(shape,
    hips, waist)`` gives each bend's ``(pitch, roll, elbow)`` arm offsets [rad]. Returns the frames."""
    frames = b.hold(duration)
    t = local_time(b, frames)
    ramp = ramp_for(duration)
    count = int(rng.integers(1, 3))
    edges = np.linspace(0.0, duration, count + 1)
    for i in range(count):
        phase = (t - edges[i]) / (edges[i + 1] - edges[i])
        shape = plateau(phase, uniform(rng, *rise), start=min(0.05, ramp / duration))
        bend = uniform(rng, *hips, scale) * shape
        bent_knee = uniform(rng, *knee, scale) * shape
        lean = uniform(rng, *waist, scale) * shape
        b.add_joints(frames, merge(*(leg(s, hip_pitch=-bend - bent_knee / 2, knee=bent_knee,
                                         ankle_pitch=-bent_knee / 2) for s in SIDES)))
        b.add_joints(frames, {"waist_pitch_joint": lean})
        b.add_root(frames, pitch=bend)
        pitch, roll, elbow = arms(shape, bend, lean)
        for side in SIDES:
            b.add_joints(frames, arm(side, pitch=pitch, roll=roll, elbow=elbow))
    return frames


def write_bow(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Bows and reaching down: pelvis pitched forward at the hips, waist pitch, knees bent, arms down/forward."""

    def arms(shape, hips, waist):
        reach = uniform(rng, 0.0, 1.0, scale) * shape
        return -reach, 0.0, -0.5 * reach

    frames = _bends(b, rng, scale, duration, rise=(0.25, 0.42), hips=(0.15, 0.6), knee=(0.0, 0.45),
                    waist=(0.05, 0.45), arms=arms)
    add_arm_style(b, frames, rng, scale)


def write_deep_squat(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Deep squats, heels flat: knees to 1.5–2.1 rad (the pelvis near 0.45 m), the torso leaning forward and the arms
    reaching ahead to keep the CoM over the feet (the ankles' 0.87 rad of dorsiflexion bound the depth)."""
    frames, depth = _squats(b, rng, scale, duration, period=(2.5, 4.5), knee=(1.5, 2.1), lean=(0.25, 0.45),
                            ankle_share=0.4)
    reach = uniform(rng, 0.8, 1.4, scale) * depth
    for side in SIDES:
        b.add_joints(frames, arm(side, pitch=-reach, elbow=-0.3 * reach))


def write_floor_reach(b: MotionBuilder, rng: np.random.Generator, scale: float, duration: float) -> None:
    """Bending down to reach the floor: hips and waist pitched forward, knees bent, arms down towards the ground
    in front of the feet, one or two reaches."""

    def arms(shape, hips, waist):
        # The arms hang towards the floor: forward by about the torso's own pitch (hips and waist).
        return -(hips + waist) * rng.uniform(0.8, 1.0), 0.1 * shape, 0.0

    _bends(b, rng, scale, duration, rise=(0.3, 0.42), hips=(1.0, 1.4), knee=(0.8, 1.5), waist=(0.35, 0.5), arms=arms)
