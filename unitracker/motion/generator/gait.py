"""Walking and running plans: footsteps, swing feet with heel strike and toe-off, the ZMP path, and the CoM that
the cart-table model (:mod:`unitracker.motion.generator.lipm`) derives from it.

A gait is a list of body displacements, one per step, in the body's heading frame. Step ``k`` moves the body pose
``B_{k-1} → B_k`` and puts the swing foot down at ``B_k`` plus half the stance width to its side; the swing feet
alternate. The swing foot lifts ``lift_delay`` after the other foot landed: a positive delay is double support
(walking), a negative one a flight phase (running). The ZMP rolls from heel to toe along each stance foot and
moves between the feet as the weight transfers in double support; the CoM follows from it and from the planned
height profile (highest at mid-stance when walking; a spring-like stance and ballistic flight when running).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unitracker import robot
from unitracker.motion.generator.geometry import RobotGeometry
from unitracker.motion.generator.lipm import GRAVITY, com_for_zmp
from unitracker.motion.generator.plan import Plan, default_posture
from unitracker.motion.generator.profiles import bump, minimum_jerk, plateau, rot_rpy, rotz
from unitracker.motion.generator.style import SIDES, arm, merge

__all__ = ["GaitStyle", "Step", "footsteps", "gait_plan", "stance_flight_height"]

_RUN_CLEARANCE = 0.025
"""Height [m] a running swing foot gains over the first :data:`_RUN_CLEARANCE_RISE` of its swing (and loses over
the last)."""
_RUN_CLEARANCE_RISE = 0.08
"""Fraction of a running swing over which the foot gains :data:`_RUN_CLEARANCE`."""


@dataclass(frozen=True)
class Step:
    """One swing of one foot."""

    foot: int
    """Swing foot (0 = left, 1 = right)."""
    lift: float
    """Lift-off time [s]."""
    land: float
    """Touchdown time [s]."""
    xy: np.ndarray
    """Landing position of the foot's link origin [m], shape [2], world frame (foot flat)."""
    yaw: float
    """Landing yaw of the foot [rad]."""
    forward: float
    """Forward component [m] of the foot's move in its landing heading frame (negative: a backward step)."""
    kick: float = 0.0
    """Forward reach [m] of a kick in mid-swing, beyond the straight path (0: a plain step); the foot also rises by
    as much and points its toes."""


@dataclass(frozen=True)
class GaitStyle:
    """How a gait moves besides its footsteps."""

    com_height: float
    """Mean CoM height [m] while stepping (standing phases use it too)."""
    bob: float = 0.0
    """Peak-to-peak CoM height oscillation [m] of a walking step of :attr:`reference_step` length."""
    running: bool = False
    """Spring-like stance and ballistic flight for the CoM height (``lift_delay < 0``) instead of a walking bob."""
    apex: float = 0.06
    """Swing foot clearance [m] above its lift and landing heights at mid-swing."""
    swing_rise: float = 0.5
    """Fraction of a walking swing over which the foot rises to :attr:`apex` (and, mirrored, comes down): 0.5 is a
    bump that peaks in mid-swing; less lifts the foot off and sets it down faster, with a plateau between."""
    swing_delay: float = 0.08
    """Fraction of a walking swing at its start in which the foot only rises (and, at its end, only comes down):
    a slow step lifts the foot clear before it moves across; a fast one moves it at once, or the body runs ahead
    of the waiting foot and the swing must catch up with the knee folded (walking only)."""
    heel_strike: float = 0.0
    """Toe-up foot pitch [rad] at touchdown of a forward step of :attr:`reference_step` length."""
    toe_off: float = 0.0
    """Toe-down foot pitch [rad] at lift-off of a forward step of :attr:`reference_step` length."""
    toe_strike: float = 0.0
    """Toe-down foot pitch [rad] at touchdown of a backward step of :attr:`reference_step` length: the forefoot
    lands first and the heel rolls down."""
    heel_off: float = 0.0
    """Toe-up foot pitch [rad] at lift-off of a backward step of :attr:`reference_step` length: the toes rise first,
    the foot rolling back onto its heel."""
    rocker_time: float = 0.12
    """Duration [s] of the heel-strike and toe-off rotations in stance."""
    zmp_heel: float = 0.02
    """How far [m] behind the sole centre the ZMP enters a stance foot of a forward step."""
    zmp_toe: float = 0.035
    """How far [m] ahead of the sole centre the ZMP leaves a stance foot of a forward step."""
    zmp_inset: float = 0.006
    """How far [m] inside the sole centre line, towards the other foot, the ZMP runs in single support."""
    reference_step: float = 0.8
    """Distance [m] a swing foot travels at which the rocker angles, the ZMP roll, the bob and the arm swing take
    their full values (a stride: twice the step length)."""
    arm_swing: float = 0.0
    """Shoulder pitch amplitude [rad] when the feet are :attr:`reference_step` / 2 apart (arms against the legs)."""
    arm_out: float = 0.0
    """Shoulder roll outward [rad] while stepping, so that the swinging hands clear the hips."""
    elbow: float = 0.0
    """Extra elbow bend [rad] while stepping."""
    waist_counter: float = 0.0
    """Waist yaw amplitude [rad] turning the torso against the pelvis with the arm swing."""
    lean: float = 0.0
    """Forward pelvis pitch [rad] while stepping."""
    lean_per_acceleration: float = 0.03
    """Extra forward pelvis pitch [rad] per m/s² of forward CoM acceleration."""
    swing_peak: float = 0.5
    """Phase of a running swing (0 lift-off, 1 touchdown) at which the foot is highest: before mid-swing, the heel
    rises behind the body as the knee folds (running only)."""
    swing_pitch: float = 0.0
    """Toe-down pitch [rad] of a running swing foot at its highest, its orientation a soft target around it, so
    that the ankle follows the folding shank instead of holding the sole flat (running only)."""


def footsteps(start_xy: np.ndarray, start_yaw: float, moves: np.ndarray, durations: np.ndarray, *, first_foot: int,
              half_width: float, toe_out: float, start_time: float, lift_delay: float,
              close: bool = True) -> list[Step]:
    """The steps of a gait from body displacements.

    Args:
        start_xy: Body position [m] at the start (the midpoint of the feet), shape [2].
        start_yaw: Body heading [rad] at the start.
        moves: Body displacement of each step (forward, left [m], turn [rad]) in the heading frame before the step,
            shape [N, 3].
        durations: Time [s] from one touchdown to the next (the first: from lift-off to touchdown), shape [N].
        first_foot: The foot that swings first (0 = left).
        half_width: Half the lateral distance [m] of the feet's link origins.
        toe_out: Outward yaw of each foot [rad] from the heading.
        start_time: Lift-off time [s] of the first step.
        lift_delay: Time [s] from one touchdown to the next lift-off (negative: flight).
        close: End with a step of the trailing foot beside the other (no body motion).
    """
    side = np.array([1.0, -1.0])
    pose = np.array([start_xy[0], start_xy[1], start_yaw], dtype=np.float64)
    feet_xy = pose[None, :2] + side[:, None] * half_width * rotz(start_yaw)[:2, 1][None]
    steps: list[Step] = []
    lift = start_time
    foot = first_foot
    moves = list(np.asarray(moves, dtype=np.float64))
    durations = list(np.asarray(durations, dtype=np.float64))
    if close:
        moves.append(np.zeros(3))
        durations.append(durations[-1] if durations else 0.5)
    for k, (move, duration) in enumerate(zip(moves, durations)):
        heading = rotz(pose[2])[:2, :2]
        pose = pose + np.array([*(heading @ move[:2]), move[2]])
        across = rotz(pose[2])[:2, 1]
        xy = pose[:2] + side[foot] * half_width * across
        yaw = pose[2] + side[foot] * toe_out
        forward = float(rotz(pose[2])[:2, 0] @ (xy - feet_xy[foot]))
        swing = duration if k == 0 else duration - lift_delay
        steps.append(Step(foot=foot, lift=lift, land=lift + swing, xy=xy, yaw=float(yaw), forward=forward))
        feet_xy[foot] = xy
        lift = lift + swing + lift_delay
        foot = 1 - foot
    return steps


def _pivot_origin(pivot_w: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, pivot_b: np.ndarray) -> np.ndarray:
    """Foot link origins [m], shape [n, 3], of a foot pitched about a sole point ``pivot_b`` (foot frame) that stays
    at ``pivot_w`` [m], shape [n, 3]."""
    rot = rot_rpy(np.zeros_like(pitch), pitch, yaw)
    return pivot_w - rot @ pivot_b


@dataclass
class _FootTrack:
    pos: np.ndarray  # [T, 3]
    pitch: np.ndarray  # [T]
    yaw: np.ndarray  # [T]
    contact: np.ndarray  # [T] bool
    roll: np.ndarray  # [T] stance progress of the ZMP along the foot [m] (forward of the sole centre)
    release: np.ndarray  # [T] orientation release of the swing foot (Plan.orientation_release)


def _foot_track(times: np.ndarray, start_xy: np.ndarray, start_yaw: float, steps: list[Step], style: GaitStyle,
                geometry: RobotGeometry, foot: int) -> _FootTrack:
    """Per-frame pose, contact and ZMP roll of one foot."""
    frame_count = len(times)
    z0 = geometry.sole_height
    toe_b = np.array([geometry.sole_points_b[foot, :, 0].max(), 0.0, -z0])
    heel_b = np.array([geometry.sole_points_b[foot, :, 0].min(), 0.0, -z0])
    centre_x = float(geometry.sole_centre_b[foot, 0])
    pos = np.tile([start_xy[0], start_xy[1], z0], (frame_count, 1)).astype(np.float64)
    yaw = np.full(frame_count, start_yaw, dtype=np.float64)
    pitch = np.zeros(frame_count)
    contact = np.ones(frame_count, dtype=bool)
    roll = np.zeros(frame_count)
    release = np.zeros(frame_count)
    mine = [s for s in steps if s.foot == foot]

    def rock(rocking: np.ndarray, angle: np.ndarray, flat_xy: np.ndarray, flat_yaw: float, pivot_b: np.ndarray):
        """Pitch the foot by ``angle`` [rad] over the frames ``rocking`` about its sole point ``pivot_b``, which stays
        where it lies when the foot is flat at ``flat_xy``, ``flat_yaw``."""
        pivot_w = np.array([*flat_xy, 0.0]) + rotz(flat_yaw) @ (pivot_b * [1, 1, 0])
        count = int(rocking.sum())
        pitch[rocking] = angle
        pos[rocking] = _pivot_origin(np.repeat(pivot_w[None], count, 0), np.full(count, flat_yaw), angle, pivot_b)

    def rockers(share: float) -> tuple[float, np.ndarray, float, np.ndarray]:
        """``(lift-off pitch, its pivot, touchdown pitch, its pivot)`` of a step of ``share`` of the reference step:
        a forward step leaves off the toes (toe-down) and lands on the heel (toe-up); a backward one leaves off the
        heel (toe-up) and lands on the toes (toe-down), where the style has backward rockers."""
        if share < 0.0 and (style.heel_off or style.toe_strike):
            return -style.heel_off * -share, heel_b, style.toe_strike * -share, toe_b
        return style.toe_off * max(share, 0.0), toe_b, -(style.heel_strike * max(share, 0.0)), heel_b

    def landing_rocker(arrived: float, angle: float, pivot_b: np.ndarray, flat_xy: np.ndarray, flat_yaw: float,
                       within: np.ndarray):
        """From touchdown at ``arrived`` [s], the foot's ``angle`` [rad] rolls flat about ``pivot_b``."""
        rocking = within & (times >= arrived) & (times < arrived + style.rocker_time)
        u = np.clip((times[rocking] - arrived) / style.rocker_time, 0.0, 1.0)
        rock(rocking, angle * (1.0 - minimum_jerk(u)), flat_xy, flat_yaw, pivot_b)

    xy, heading, arrived = np.asarray(start_xy, dtype=np.float64), float(start_yaw), 0.0
    landed, landed_on = 0.0, heel_b  # the last touchdown's pitch and pivot
    forward_prev = 0.0
    for i, step in enumerate(mine):
        share = float(np.clip(step.forward / style.reference_step, -1.0, 1.0))
        lift_pitch, lift_pivot, land_pitch, land_pivot = rockers(share)
        # Stance before this lift: the rocker after the last touchdown, ZMP roll, the rocker before lift-off.
        stance = (times >= arrived) & (times < step.lift)
        if i > 0 and landed != 0.0:
            landing_rocker(arrived, landed, landed_on, xy, heading, stance)
        if lift_pitch != 0.0:
            rocking = stance & (times >= step.lift - style.rocker_time)
            u = np.clip((times[rocking] - (step.lift - style.rocker_time)) / style.rocker_time, 0.0, 1.0)
            rock(rocking, lift_pitch * minimum_jerk(u), xy, heading, lift_pivot)
        if i == 0:
            roll[stance] = centre_x  # the first stance stands still
        else:
            u = np.clip((times[stance] - arrived) / max(step.lift - arrived, 1e-6), 0.0, 1.0)
            scale = float(np.clip(abs(forward_prev) / style.reference_step, 0.0, 1.0)) * np.sign(forward_prev)
            roll[stance] = centre_x + scale * (-style.zmp_heel + (style.zmp_heel + style.zmp_toe) * u)
        # Swing from the lift-off pose to the landing pose.
        lift_pos = _pivot_origin((np.array([*xy, 0.0]) + rotz(heading) @ (lift_pivot * [1, 1, 0]))[None],
                                 np.array([heading]), np.array([lift_pitch]), lift_pivot)[0]
        land_at = np.array([*step.xy, 0.0]) + rotz(step.yaw) @ (land_pivot * [1, 1, 0])
        land_pos = _pivot_origin(land_at[None], np.array([step.yaw]), np.array([land_pitch]), land_pivot)[0]
        swinging = (times >= step.lift) & (times < step.land)
        s = (times[swinging] - step.lift) / (step.land - step.lift)
        # A walking foot rises before it moves across; a running foot moves off at once, as the body runs ahead.
        # A running foot also clears the ground quickly (_RUN_CLEARANCE over the first and last _RUN_CLEARANCE_RISE
        # of the swing), so that its sole does not skim the floor while it moves.
        if style.running:
            # The foot moves ahead over the whole swing (arriving early, it would wait for the body in front of
            # it, then be pulled back), its height peaking at swing_peak: the heel rises behind the body.
            across = minimum_jerk(s)
            rise = bump(s ** (np.log(0.5) / np.log(style.swing_peak)))
            height = style.apex * rise + _RUN_CLEARANCE * plateau(s, _RUN_CLEARANCE_RISE)
        else:
            across = minimum_jerk((s - style.swing_delay) / (1.0 - 2.0 * style.swing_delay))
            height = style.apex * (bump(s) if style.swing_rise >= 0.5 else plateau(s, style.swing_rise))
        pos[swinging, :2] = lift_pos[None, :2] + across[:, None] * (land_pos[:2] - lift_pos[:2])[None]
        pos[swinging, 2] = lift_pos[2] + minimum_jerk(s) * (land_pos[2] - lift_pos[2]) + height
        if step.kick > 0.0:  # out and up in mid-swing, toes pointed, back in before landing
            kick = step.kick * bump(s) ** 2
            pos[swinging, :2] += kick[:, None] * rotz(step.yaw)[:2, 0][None]
            pos[swinging, 2] += kick
        yaw[swinging] = heading + across * (step.yaw - heading)
        pitch[swinging] = (lift_pitch + minimum_jerk(s) * (land_pitch - lift_pitch)
                           + (0.6 * bump(s) ** 2 if step.kick > 0.0 else 0.0))
        if style.running and style.swing_pitch:
            pitch[swinging] += style.swing_pitch * rise
            release[swinging] = rise
        contact[swinging] = False
        # After landing: flat at the new pose (the landing rocker of the next stance overwrites its first frames).
        after = times >= step.land
        pos[after] = [step.xy[0], step.xy[1], z0]
        yaw[after] = step.yaw
        pitch[after] = 0.0
        roll[after] = centre_x
        xy, heading, arrived, forward_prev = np.asarray(step.xy), step.yaw, step.land, step.forward
        landed, landed_on = land_pitch, land_pivot
    if mine and landed != 0.0:
        landing_rocker(arrived, landed, landed_on, xy, heading, np.ones(frame_count, dtype=bool))
    return _FootTrack(pos=pos, pitch=pitch, yaw=yaw, contact=contact, roll=roll, release=release)


def _weights(times: np.ndarray, steps: list[Step], settle: float) -> np.ndarray:
    """Share of the support on each foot, shape [T, 2]: 0.5 each at rest, all on the stance foot in single support,
    moving linearly between the feet in double support (and over ``settle`` [s] before the first lift-off and
    after the last touchdown)."""
    keys_t = [0.0]
    keys_w = [0.5]
    if steps:
        first = steps[0]
        keys_t += [max(first.lift - settle, 0.0), first.lift]
        keys_w += [0.5, 1.0 if first.foot == 0 else 0.0]
        for step, following in zip(steps, steps[1:] + [None]):
            on_swing = 0.0 if step.foot == 0 else 1.0  # right share when the weight is on the landed foot
            keys_t.append(step.land)
            keys_w.append(keys_w[-1])
            if following is None:
                keys_t.append(step.land + settle)
                keys_w.append(0.5)
            else:
                keys_t.append(max(following.lift, step.land))
                keys_w.append(on_swing)
    right = np.interp(times, np.array(keys_t), np.array(keys_w))
    return np.stack([1.0 - right, right], axis=-1)


def _height_profile(times: np.ndarray, steps: list[Step], style: GaitStyle) -> np.ndarray:
    """CoM height [m] per frame."""
    z = np.full(len(times), style.com_height)
    if not steps:
        return z
    if style.running:
        return _running_height(times, steps, style)
    # Walking: highest at mid single support, lowest in double support; amplitude with the step length.
    mids = np.array([(s.lift + s.land) / 2.0 for s in steps])
    amps = np.array([style.bob * min(abs(s.forward) / style.reference_step, 1.0) for s in steps])
    phase = np.interp(times, mids, np.arange(len(steps)), left=np.nan, right=np.nan)
    amplitude = np.interp(times, mids, amps)
    ramp_in = minimum_jerk((times - steps[0].lift) / max(mids[0] - steps[0].lift, 1e-6))
    ramp_out = minimum_jerk((steps[-1].land - times) / max(steps[-1].land - mids[-1], 1e-6))
    wave = np.where(np.isnan(phase), 1.0, np.cos(2.0 * np.pi * np.nan_to_num(phase)))
    return z + 0.5 * amplitude * ramp_in * ramp_out * wave


def stance_flight_height(tau: np.ndarray, stance: float, flight: float) -> np.ndarray:
    """CoM height [m] relative to touchdown at times ``tau`` [s] into one period of ``stance`` [s] with a half-sine
    vertical support whose impulse is the weight's over the period, then ``flight`` [s] ballistic: each stance starts
    with the downward speed a symmetric flight lands with, so the period returns to its start."""
    v0 = -0.5 * GRAVITY * flight
    peak = GRAVITY * (stance + flight) / stance * 0.5 * np.pi
    on = tau < stance
    z = np.empty_like(tau, dtype=np.float64)
    ts = tau[on]
    z[on] = v0 * ts + peak * (stance / np.pi) * (ts - (stance / np.pi) * np.sin(np.pi * ts / stance)) \
        - 0.5 * GRAVITY * ts**2
    tf = tau[~on] - stance  # after take-off: up at -v0, ballistic (the take-off height equals the touchdown's)
    z[~on] = -v0 * tf - 0.5 * GRAVITY * tf**2
    return z


def _running_height(times: np.ndarray, steps: list[Step], style: GaitStyle) -> np.ndarray:
    """CoM height [m] of a run, sampled from its continuous solution: in each period (one touchdown to the next)
    a half-sine vertical support over the stance whose impulse equals the weight's over the period, then a
    ballistic flight, starting each stance with the downward speed the flight ends with, so that every period
    returns to its start. Frames before the first touchdown and after the last stance stay at
    :attr:`GaitStyle.com_height`."""
    stance_time = steps[0].land - steps[2].lift if len(steps) > 2 else 0.2
    starts = [s.land for s in steps]
    # Each landed foot stands until its next lift-off, two steps later.
    ends = [steps[k + 2].lift if k + 2 < len(steps) else steps[k].land + max(stance_time, 0.1)
            for k in range(len(steps))]
    height = np.zeros(len(times))
    active = np.zeros(len(times), dtype=bool)
    for k, (a, b) in enumerate(zip(starts, ends)):
        following = starts[k + 1] if k + 1 < len(starts) else b
        inside = (times >= a) & (times < following)
        height[inside] = stance_flight_height(times[inside] - a, max(b - a, 1e-6), max(following - b, 0.0))
        active |= inside
    out = np.full(len(times), style.com_height)
    if active.any():
        out[active] = style.com_height + height[active] - height[active].mean()
    return out


def gait_plan(*, start_xy: np.ndarray, start_yaw: float, half_width: float, toe_out: float, steps: list[Step],
              duration: float, style: GaitStyle, geometry: RobotGeometry, fps: float, settle: float = 0.4,
              posture: np.ndarray | None = None) -> Plan:
    """The plan of a gait from rest to rest (or through, for padded runs) over ``duration`` [s].

    Args:
        start_xy: Body position [m] at the start, shape [2]; the feet stand ``half_width`` to either side.
        start_yaw: Body heading [rad] at the start; each foot is turned out by ``toe_out`` [rad].
        steps: From :func:`footsteps`.
        duration: Length of the plan [s].
        style: Height, rockers, ZMP roll and posture.
        settle: Time [s] of the weight shifts before the first lift-off and after the last touchdown.
        posture: Joint posture [rad], shape [T, 29], to add the arm swing to (default: the default posture).
    """
    frame_count = int(round(duration * fps)) + 1
    times = np.arange(frame_count) / fps
    side = np.array([1.0, -1.0])
    across = rotz(start_yaw)[:2, 1]
    start_feet = np.asarray(start_xy)[None] + side[:, None] * half_width * across[None]
    tracks = [_foot_track(times, start_feet[f], start_yaw + side[f] * toe_out, steps, style, geometry, f)
              for f in range(2)]
    weights = _weights(times, steps, settle)
    # The ZMP: each foot's rolling point (a little inside its centre line), weighted by its share of the support.
    points = []
    for f, track in enumerate(tracks):
        inward = -side[f] * style.zmp_inset
        local = np.stack([track.roll, np.full(frame_count, float(geometry.sole_centre_b[f, 1]) + inward)], axis=-1)
        flat_yaw = rotz(track.yaw)[:, :2, :2]
        points.append(track.pos[:, :2] + np.einsum("tij,tj->ti", flat_yaw, local))
    weights = np.where(np.stack([t.contact for t in tracks], axis=-1), weights, 0.0)
    total = weights.sum(axis=1, keepdims=True)
    weights = np.where(total > 0.0, weights / np.maximum(total, 1e-9), 0.5)
    zmp_xy = weights[:, :1] * points[0] + weights[:, 1:] * points[1]
    flying = total[:, 0] <= 0.0
    if flying.any():
        # The CoM's second difference in the first and last frames of a flight reaches into the stance next to
        # them, so those frames have vertical support and a ZMP: the nearest stance's.
        index = np.arange(frame_count)
        before = np.maximum.accumulate(np.where(flying, -frame_count, index))
        after = np.minimum.accumulate(np.where(flying, 2 * frame_count, index)[::-1])[::-1]
        nearest = np.where(index - before <= after - index, before, after)
        zmp_xy[flying] = zmp_xy[np.clip(nearest[flying], 0, frame_count - 1)]
    com_z = _height_profile(times, steps, style)
    com_xy = com_for_zmp(zmp_xy, com_z, fps, start_xy=zmp_xy[0], end_xy=zmp_xy[-1])

    heading = np.unwrap(np.stack([t.yaw for t in tracks], axis=-1), axis=0).mean(axis=1)
    acc = np.gradient(np.gradient(com_xy, 1.0 / fps, axis=0), 1.0 / fps, axis=0)
    forward_acc = np.einsum("ti,ti->t", acc, np.stack([np.cos(heading), np.sin(heading)], axis=-1))
    kernel = np.hanning(int(fps * 0.5) | 1)
    forward_acc = np.convolve(forward_acc, kernel / kernel.sum(), mode="same")
    stepping = _stepping_envelope(times, steps, settle)
    pitch = stepping * style.lean + style.lean_per_acceleration * forward_acc
    root_rpy = np.stack([np.zeros(frame_count), pitch, heading], axis=-1)

    # Arms against the legs: the arm opposite to the forward foot swings forward.
    head = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    lead = np.einsum("ti,ti->t", tracks[0].pos[:, :2] - tracks[1].pos[:, :2], head) / (0.5 * style.reference_step)
    lead = np.clip(lead, -1.5, 1.5)
    joints = np.repeat(default_posture()[None], frame_count, 0) if posture is None else np.array(posture)
    offsets = merge(arm(SIDES[0], pitch=style.arm_swing * lead, roll=style.arm_out * stepping,
                        elbow=style.elbow * stepping),
                    arm(SIDES[1], pitch=-style.arm_swing * lead, roll=style.arm_out * stepping,
                        elbow=style.elbow * stepping),
                    {"waist_yaw_joint": -style.waist_counter * lead})
    for name, value in offsets.items():
        joints[:, robot.JOINT_NAMES.index(name)] += value
    foot_pos = np.stack([t.pos for t in tracks], axis=1)
    foot_rpy = np.stack([np.stack([np.zeros(frame_count), t.pitch, t.yaw], axis=-1) for t in tracks], axis=1)
    planted = np.stack([t.contact for t in tracks], axis=-1)
    return Plan(fps=fps, joint_target=joints, root_rpy=root_rpy, foot_pos=foot_pos, foot_rpy=foot_rpy,
                planted=planted, orientation_release=np.stack([t.release for t in tracks], axis=-1), com_xy=com_xy,
                com_z=com_z)


def _stepping_envelope(times: np.ndarray, steps: list[Step], settle: float) -> np.ndarray:
    """0 at rest, rising to 1 over the weight shift before the first lift-off and falling after the last
    touchdown."""
    if not steps:
        return np.zeros(len(times))
    start, end = steps[0].lift, steps[-1].land
    return minimum_jerk((times - (start - settle)) / settle) * minimum_jerk((end + settle - times) / settle)
