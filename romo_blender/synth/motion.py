"""Procedural full-body and finger motion on the template skeleton (numpy only).

A motion is a timeline of activities (walk, run, turn, reach, squat, jump, bend, idle
sway, range-of-motion sweep, random smooth trajectories) cross-faded into each other,
plus a finger timeline (relaxed, grasp, point, spread, pinch, single-finger flexion,
fast waving). Every activity is a closed-form function of time, so a motion can be
evaluated at any frame times: a take uses a regular 120 Hz grid, the fast batch source
uses sparse random times. Joint rotations are rotation vectors clamped into the
skeleton's limits (``skeleton.LIMIT_LO/HI``); the root stays on the floor by foot
contact (the lowest contact point touches z = 0) except in jump flights, and on a
regular time grid the root moves so that the supporting foot does not slide.
"""

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..body.rotations import matrix_to_rotvec, rotvec_to_matrix, yaw_matrix
from ..body.skeleton import (DIP_PIP_RATIO, FOUR_FINGERS, JOINT_DOF, JOINT_INDEX, LEFT_HAND, LIMIT_HI, LIMIT_LO,
                             N_JOINTS, RIGHT_HAND, Skeleton, clamp_rotvec, forward_kinematics, make_skeleton, mirror_rotvec)
from ..errors import RomoError

ACTIVITIES = ("walk", "run", "turn", "reach", "squat", "jump", "bend", "idle", "rom", "random", "dance",
              "floor", "acro", "kick", "crossturn", "lying", "static")
HAND_ACTIVITIES = ("relaxed", "grasp", "point", "spread", "pinch", "single", "wave")
DEFAULT_WEIGHTS = {"walk": 3, "run": 1.5, "turn": 1.5, "reach": 2.5, "squat": 1, "jump": 1,
                   "bend": 1, "idle": 1.2, "rom": 1, "random": 1.5, "dance": 2.5, "floor": 0.8,
                   "acro": 0.0, "kick": 0.0, "crossturn": 0.0, "lying": 0.0, "static": 0.0}
# acrobatics and the hard poses only when asked for (weights=, opt_in_weights): takes stay as they were
OPT_IN = {"acro": ("acro",), "hard": ("kick", "crossturn", "lying", "static")}
J = JOINT_INDEX
FADE_S = 0.45  # cross-fade between activities, seconds
_LEGS = [J[f"{s}_{n}"] for s in ("left", "right") for n in ("hip", "knee", "ankle", "foot")]
_NOISE_AMP = np.full(N_JOINTS, 0.025)  # small always-on variation per joint (radians)
_NOISE_AMP[_LEGS] = 0.006
_NOISE_AMP[J["pelvis"]] = 0.008


@dataclass
class Motion:
    """Local joint rotations and root trajectory at ``times``."""

    rotvec: np.ndarray  # [T, 52, 3] local rotation vectors (inside the limits)
    root_pos: np.ndarray  # [T, 3] pelvis position, metres, world
    times: np.ndarray  # [T] seconds
    rate: float = 120.0  # nominal frame rate (regular grids)

    @property
    def local_rot(self) -> np.ndarray:
        return rotvec_to_matrix(self.rotvec)

    @property
    def n_frames(self) -> int:
        return len(self.times)


# ---------------------------------------------------------------- helpers


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def envelope(t, dur, rise):
    """0 -> 1 -> 0 over [0, dur] with smooth ramps of ``rise`` seconds."""
    return smoothstep(t / rise) * smoothstep((dur - t) / rise)


def smooth_noise(t, shape, rng, fmax=1.0, fmin=0.05, n=4):
    """Band-limited noise [len(t), *shape] with unit-ish std: sum of random sinusoids."""
    shape = tuple(np.atleast_1d(shape))
    f = rng.uniform(fmin, fmax, (n,) + shape)
    ph = rng.uniform(0, 2 * np.pi, (n,) + shape)
    a = rng.uniform(0.5, 1.0, (n,) + shape)
    a /= np.sqrt((a ** 2).sum(0) / 2.0)
    arg = 2 * np.pi * f[None] * t.reshape((-1, 1) + (1,) * len(shape)) + ph[None]
    return (a[None] * np.sin(arg)).sum(1)


def _side(rv, name, value, right=False):
    """Set a left-side joint's rotation vector, or its mirror on the right."""
    if right:
        rv[:, J[name.replace("left_", "right_")]] += mirror_rotvec(value)
    else:
        rv[:, J[name]] += value


def _xyz(x=0.0, y=0.0, z=0.0):
    parts = [np.asarray(v, dtype=np.float64) for v in (x, y, z)]
    n = max(p.size for p in parts)
    return np.stack([np.broadcast_to(p, (n,)) if p.ndim else np.full(n, float(p)) for p in parts], -1)


def neutral_pose(n, rng=None, arm_down=1.22, elbow=0.45, neck=0.18):
    """Standing rest: arms hanging, elbows slightly bent, relaxed neck. [n, J, 3].
    With ``rng`` the stance varies per call (a person's habitual posture)."""
    if rng is not None:
        arm_down, elbow, neck = rng.uniform(1.05, 1.4), rng.uniform(0.1, 0.8), rng.uniform(0.0, 0.3)
    rv = np.zeros((n, N_JOINTS, 3))
    for right in (False, True):
        _side(rv, "left_shoulder", _xyz(0.0, arm_down, -0.12), right)
        _side(rv, "left_collar", _xyz(0, 0.08, 0), right)
        _side(rv, "left_elbow", _xyz(0.8, 0, -elbow), right)  # elbow bend, forearm pronated
        _side(rv, "left_wrist", _xyz(0, 0.1, 0.05), right)
    rv[:, J["spine3"]] += _xyz(0.06)  # slight thoracic and neck flexion
    rv[:, J["neck"]] += _xyz(neck)
    rv[:, J["head"]] += _xyz(0.05)
    return rv


# ---------------------------------------------------------------- body activities
# Each takes (t local seconds [n], dur, rng) and returns (rv [n, J, 3] added to the
# neutral pose, forward speed [n] m/s, yaw rate [n] rad/s, lift [n] m) and optionally a
# whole-body turn [n, 2] (pitch about the lateral axis, roll about the forward axis, rad).


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _gait(t, rng, freq, hip_amp, knee_amp, arm_amp, elbow, lean, bounce=0.0):
    n = len(t)
    rv = np.zeros((n, N_JOINTS, 3))
    phase = 2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi)
    for right, ph in ((False, phase), (True, phase + np.pi)):
        # hip flexion peaks at ph = pi/2; the swing phase is ph in (-pi/2, pi/2)
        s = np.sin(ph)
        _side(rv, "left_hip", _xyz(-hip_amp * s - 0.1 * hip_amp, 0.02 * np.cos(ph)), right)
        # the other foot lands at ph = -pi/2: this knee flexes after that (early swing)
        swing = np.exp(-0.5 * (_wrap(ph + 0.35) / 0.55) ** 2)
        _side(rv, "left_knee", _xyz(0.08 + knee_amp * swing), right)
        push = np.exp(-0.5 * (_wrap(ph + 1.6) / 0.3) ** 2)  # push-off in double support
        _side(rv, "left_ankle", _xyz(0.3 * push * hip_amp / 0.35 - 0.12 * swing), right)
        _side(rv, "left_foot", _xyz(-0.3 * np.exp(-0.5 * (_wrap(ph + 1.6) / 0.35) ** 2)), right)
        _side(rv, "left_shoulder", _xyz(0, -0.05, arm_amp * s), right)
        _side(rv, "left_elbow", _xyz(0, 0, -elbow - 0.35 * arm_amp * np.clip(-s, 0, None)), right)
    rv[:, J["pelvis"]] += _xyz(lean * 0.5, 0.04 * np.sin(phase), 0.1 * np.sin(phase))
    rv[:, J["spine2"]] += _xyz(lean * 0.5, 0, -0.12 * np.sin(phase))
    rv[:, J["spine3"]] += _xyz(0.0, 0, -0.06 * np.sin(phase))
    lift = bounce * np.clip(np.sin(2 * phase - 0.5), 0, None)
    return rv, lift


def act_walk(t, dur, rng, turn=0.0):
    f = rng.uniform(0.8, 1.05)  # stride frequency (two steps)
    stride = rng.uniform(1.1, 1.6)
    amp = 0.28 + 0.12 * (stride - 1.1)
    rv, lift = _gait(t, rng, f, amp, rng.uniform(0.9, 1.15), rng.uniform(0.15, 0.4), 0.25, 0.05)
    speed = stride * f * smoothstep(t / 0.6) * smoothstep((dur - t) / 0.6)
    return rv, speed, np.full(len(t), turn), lift


def act_run(t, dur, rng):
    f = rng.uniform(1.25, 1.5)
    stride = rng.uniform(1.8, 2.6)
    rv, lift = _gait(t, rng, f, rng.uniform(0.5, 0.7), rng.uniform(1.4, 1.9), rng.uniform(0.5, 0.8),
                     rng.uniform(1.2, 1.6), 0.2)  # grounded: no flight phase
    speed = stride * f * smoothstep(t / 0.8) * smoothstep((dur - t) / 0.8)
    return rv, speed, np.zeros(len(t)), lift


def act_turn(t, dur, rng):
    rate = rng.choice([-1, 1]) * rng.uniform(0.6, 2.2)
    if rng.random() < 0.5:  # turn while walking
        return act_walk(t, dur, rng, turn=rate * 0.6)
    rv, lift = _gait(t, rng, rng.uniform(0.9, 1.2), 0.15, 0.5, 0.1, 0.3, 0.0)
    env = envelope(t, dur, 0.4)
    return rv * env[:, None, None], np.zeros(len(t)), rate * env, lift * env


def _arm_target(rng):
    # shoulder (twist X, raise/lower Y, forward/back Z), elbow flexion
    return (_xyz(rng.uniform(-0.8, 0.8), rng.uniform(-2.4, 0.3), rng.uniform(-1.4, 0.6))[0],
            _xyz(rng.uniform(-0.5, 0.5), 0, -rng.uniform(0.0, 1.8))[0])


def act_reach(t, dur, rng):
    n = len(t)
    rv = np.zeros((n, N_JOINTS, 3))
    k = max(1, int(dur // rng.uniform(0.8, 1.6)))
    edges = np.linspace(0, dur, k + 1)
    for i in range(k):
        env = envelope(t - edges[i], edges[i + 1] - edges[i], 0.25)[:, None]
        for right in (False, True):
            if rng.random() < 0.65 or (right and rng.random() < 0.5):
                sh, el = _arm_target(rng)
                _side(rv, "left_shoulder", env * sh, right)
                _side(rv, "left_elbow", env * el, right)
                _side(rv, "left_wrist", env * _xyz(0, rng.uniform(-0.5, 0.6), rng.uniform(-0.2, 0.3))[0], right)
        spine = _xyz(rng.uniform(-0.15, 0.35), rng.uniform(-0.25, 0.25), rng.uniform(-0.35, 0.35))[0]
        for jn in ("spine1", "spine2", "spine3"):
            rv[:, J[jn]] += env * spine / 2
        rv[:, J["neck"]] += env * _xyz(rng.uniform(-0.3, 0.4), 0, rng.uniform(-0.6, 0.6))[0]
    return rv, np.zeros(n), np.zeros(n), np.zeros(n)


def act_squat(t, dur, rng):
    n = len(t)
    reps = max(1, int(dur // rng.uniform(1.6, 3.0)))
    depth = rng.uniform(0.5, 1.0)
    d = depth * 0.5 * (1 - np.cos(2 * np.pi * reps * t / dur))
    rv = np.zeros((n, N_JOINTS, 3))
    knee = 2.1 * d
    for right in (False, True):
        _side(rv, "left_hip", _xyz(-1.75 * d, 0.15 * d, 0.15 * d), right)
        _side(rv, "left_knee", _xyz(knee), right)
        _side(rv, "left_ankle", _xyz(-0.45 * d), right)
        _side(rv, "left_shoulder", _xyz(0, -1.1 * d, -1.1 * d), right)
    rv[:, J["pelvis"]] += _xyz(0.55 * d)
    rv[:, J["spine1"]] += _xyz(0.1 * d)
    rv[:, J["neck"]] += _xyz(-0.3 * d)
    return rv, np.zeros(n), np.zeros(n), np.zeros(n)


def act_jump(t, dur, rng):
    n = len(t)
    height = rng.uniform(0.1, 0.45)
    flight = 2 * np.sqrt(2 * height / 9.81)
    t0 = rng.uniform(0.6, max(0.61, dur - flight - 0.6))
    crouch = np.exp(-0.5 * ((t - t0 + 0.15) / 0.18) ** 2) + np.exp(-0.5 * ((t - t0 - flight - 0.1) / 0.15) ** 2)
    air = (t > t0) & (t < t0 + flight)
    tt = t - t0
    lift = np.where(air, 0.5 * 9.81 * tt * (flight - tt), 0.0)
    rv = np.zeros((n, N_JOINTS, 3))
    c = 0.8 * crouch
    for right in (False, True):
        _side(rv, "left_hip", _xyz(-1.1 * c), right)
        _side(rv, "left_knee", _xyz(1.5 * c + 0.1), right)
        _side(rv, "left_ankle", _xyz(-0.35 * c + 0.5 * air), right)
        _side(rv, "left_shoulder", _xyz(0, -1.6 * air * rng.uniform(0.3, 1.0), 0.9 * c - 0.6 * air), right)
    rv[:, J["pelvis"]] += _xyz(0.45 * c)
    forward = rng.uniform(0.0, 1.5) * air
    return rv, forward, np.zeros(n), lift


def act_bend(t, dur, rng):
    n = len(t)
    env = envelope(t, dur, rng.uniform(0.6, 1.2))
    amt = rng.uniform(0.4, 1.0) * env
    side = rng.uniform(-0.3, 0.3)
    rv = np.zeros((n, N_JOINTS, 3))
    rv[:, J["pelvis"]] += _xyz(0.9 * amt)
    for jn, k in (("spine1", 0.5), ("spine2", 0.45), ("spine3", 0.3)):
        rv[:, J[jn]] += _xyz(k * amt, side * amt, 0.2 * side * amt)
    for right in (False, True):
        _side(rv, "left_hip", _xyz(-0.9 * amt), right)
        _side(rv, "left_knee", _xyz(0.25 * amt), right)
        _side(rv, "left_shoulder", _xyz(0, 0.0, -1.2 * amt), right)
    rv[:, J["neck"]] += _xyz(-0.4 * amt)
    return rv, np.zeros(n), np.zeros(n), np.zeros(n)


def act_idle(t, dur, rng):
    n = len(t)
    rv = 0.04 * smooth_noise(t, (N_JOINTS, 3), rng, fmax=0.6)
    rv[:, _LEGS] *= 0.2  # feet stay put: the legs barely move when standing
    rv[:, J["pelvis"]] *= 0.3
    shift = 0.06 * smooth_noise(t, 1, rng, fmax=0.3)[:, 0]
    for right, sg in ((False, 1), (True, -1)):
        _side(rv, "left_hip", _xyz(0, -sg * shift), right)
    rv[:, J["pelvis"]] += _xyz(0, shift * 0.5)
    return rv, np.zeros(n), 0.15 * smooth_noise(t, 1, rng, fmax=0.3)[:, 0], np.zeros(n)


def act_rom(t, dur, rng):
    """Range-of-motion sweep: a few joints swing through most of their limit range."""
    n = len(t)
    rv = np.zeros((n, N_JOINTS, 3))
    env = envelope(t, dur, 0.5)
    groups = [["left_shoulder", "left_elbow", "left_wrist"], ["right_shoulder", "right_elbow", "right_wrist"],
              ["spine1", "spine2", "spine3"], ["neck", "head"], ["left_hip", "left_knee", "left_ankle"],
              ["right_hip", "right_knee", "right_ankle"]]
    for gi in rng.choice(len(groups), size=rng.integers(1, 4), replace=False):
        for jn in groups[gi]:
            j = J[jn]
            lo, hi = np.maximum(LIMIT_LO[j], -2.5), np.minimum(LIMIT_HI[j], 2.5)
            mid, half = (lo + hi) / 2, (hi - lo) / 2 * rng.uniform(0.6, 0.95)
            f = rng.uniform(0.25, 0.8, 3)
            ph = rng.uniform(0, 2 * np.pi, 3)
            rv[:, j] += env[:, None] * (mid + half * np.sin(2 * np.pi * f * t[:, None] + ph))
    return rv, np.zeros(n), np.zeros(n), np.zeros(n)


def act_random(t, dur, rng):
    """Random smooth joint trajectories over a fraction of every joint's range."""
    n = len(t)
    lo, hi = np.maximum(LIMIT_LO, -2.0), np.minimum(LIMIT_HI, 2.0)
    frac = rng.uniform(0.15, 0.45)
    rv = ((hi - lo) / 2 * frac)[None] * smooth_noise(t, (N_JOINTS, 3), rng, fmax=rng.uniform(0.4, 1.2))
    rv += ((hi + lo) / 2 * frac)[None]
    rv[:, J["pelvis"]] *= 0.3
    rv[:, LEFT_HAND + RIGHT_HAND] = 0.0  # fingers follow the hand timeline (tendon-coupled)
    rv *= envelope(t, dur, 0.5)[:, None, None]
    return rv, np.zeros(n), 0.3 * smooth_noise(t, 1, rng, fmax=0.4)[:, 0], np.zeros(n)


def act_dance(t, dur, rng):
    """Energetic free movement: stepping in place, bouncing, fast arm and trunk swings."""
    freq = rng.uniform(0.9, 1.6)
    rv, lift = _gait(t, rng, freq, rng.uniform(0.1, 0.4), rng.uniform(0.3, 0.9), 0.0, 0.5, 0.1)
    bounce = 0.5 - 0.5 * np.cos(2 * np.pi * 2 * freq * t + rng.uniform(0, 6.3))
    for right in (False, True):
        _side(rv, "left_knee", _xyz(0.3 * bounce), right)
        _side(rv, "left_hip", _xyz(-0.25 * bounce), right)
        amp = rng.uniform(0.4, 1.0)
        _side(rv, "left_shoulder", amp * smooth_noise(t, 3, rng, fmax=2.0, fmin=0.4) * [0.5, 1.0, 0.9]
              - _xyz(0, 0.5 * amp, 0.2), right)
        _side(rv, "left_elbow", _xyz(0, 0, -0.6 - 0.6 * smooth_noise(t, 1, rng, fmax=2.0, fmin=0.4)[:, 0]), right)
    for jn, k in (("spine1", 0.15), ("spine2", 0.15), ("spine3", 0.1), ("neck", 0.25)):
        rv[:, J[jn]] += k * smooth_noise(t, 3, rng, fmax=1.5, fmin=0.3)
    rv[:, J["pelvis"]] += _xyz(0.1 * bounce)
    return rv, np.abs(0.6 * smooth_noise(t, 1, rng, fmax=0.5)[:, 0]), 1.2 * smooth_noise(t, 1, rng, fmax=0.5)[:, 0], lift


def act_floor(t, dur, rng):
    """Going down to the floor and back: kneeling on one or both knees, or sitting."""
    n = len(t)
    env = envelope(t, dur, rng.uniform(0.6, 1.0))[:, None]
    rv = np.zeros((n, N_JOINTS, 3))
    kind = rng.integers(0, 3)
    down_right = rng.random() < 0.5
    for right in (False, True):
        if kind == 0 or (kind == 1 and right == down_right):  # knee on the floor
            hip, knee, ankle = rng.uniform(-0.3, 0.0), rng.uniform(1.9, 2.3), 0.6
        elif kind == 1:  # the other foot planted in front
            hip, knee, ankle = -1.5, 1.6, -0.3
        else:  # sitting, legs forward and a little bent
            hip, knee, ankle = rng.uniform(-1.6, -1.3), rng.uniform(0.0, 0.9), 0.3
        _side(rv, "left_hip", env * _xyz(hip, -0.1 if kind == 2 else 0.0), right)
        _side(rv, "left_knee", env * _xyz(knee), right)
        _side(rv, "left_ankle", env * _xyz(ankle), right)
        if kind == 2:  # leaning back on the hands
            _side(rv, "left_shoulder", env * _xyz(0, 0.15, 0.5), right)
    if kind == 2:
        rv[:, J["spine1"]] += env[:, 0, None] * _xyz(0.2)
    rv[:, J["neck"]] += env[:, 0, None] * 0.2 * smooth_noise(t, 3, rng, fmax=0.5)
    return rv, np.zeros(n), np.zeros(n), np.zeros(n)


ACRO_KINDS = ("somersault", "handspring", "cartwheel", "handstand", "scramble")
_ACRO_LIMBS = [J[f"{s}_{n}"] for s in ("left", "right") for n in ("hip", "knee", "ankle", "collar", "shoulder",
                                                                 "elbow", "wrist")] + [J["spine1"], J["spine2"], J["spine3"], J["neck"]]


def act_acro(t, dur, rng):
    """Acrobatics: the whole body turns once about its lateral axis (somersault tucked,
    handspring or walkover with the arms overhead, handstand held upside down) or its
    forward axis (cartwheel, arms up and legs apart), or tips over about a random horizontal
    axis part way or all the way with the limbs anywhere in their range (scramble: round-offs,
    breakdance, falls; CMU 85_02's flip reaches 130 deg with one leg tucked, one straight and
    the shoulders twisted): inverted poses the other activities never make."""
    n = len(t)
    kind = ACRO_KINDS[rng.integers(len(ACRO_KINDS))]
    hold = rng.uniform(0.5, 1.5) if kind == "handstand" else 0.0
    turn_s = rng.uniform(0.9, 1.6)
    t0 = rng.uniform(0.4, max(0.41, dur - turn_s - hold - 0.5))
    s = smoothstep((t - t0) / turn_s * 2) * 0.5  # first half turn up to upside down
    s = s + smoothstep((t - t0 - turn_s / 2 - hold) / turn_s * 2) * 0.5
    angle = rng.choice([-1.0, 1.0]) * 2 * np.pi * s
    pose = smoothstep((t - t0 + 0.35) / 0.35) * smoothstep((t0 + turn_s + hold + 0.35 - t) / 0.35)
    e = pose[:, None]
    rv = np.zeros((n, N_JOINTS, 3))
    lift = np.zeros(n)
    if kind == "scramble":
        lo, hi = np.maximum(LIMIT_LO[_ACRO_LIMBS], -2.5), np.minimum(LIMIT_HI[_ACRO_LIMBS], 2.5)
        frac = rng.uniform(0.5, 0.85)
        rv[:, _ACRO_LIMBS] += e[..., None] * (((hi - lo) / 2 * frac)[None] * smooth_noise(
            t, (len(_ACRO_LIMBS), 3), rng, fmax=rng.uniform(0.5, 1.5)) + ((hi + lo) / 2 * frac)[None])
        full = rng.random() < 0.4
        peak = 2 * np.pi if full else rng.uniform(1.5, 3.0)
        s_turn = smoothstep((t - t0) / turn_s)
        angle = rng.choice([-1.0, 1.0]) * (peak * s_turn if full else peak * np.sin(np.pi * s_turn))
        axis = rng.uniform(0, 2 * np.pi)
        turn = np.stack([np.cos(axis) * angle, np.sin(axis) * angle], 1)
        return rv, rng.uniform(0.0, 0.8) * pose, np.zeros(n), np.zeros(n), turn
    # the others: their pose, varied a little on each side (people are not symmetric)
    rv[:, _ACRO_LIMBS] += e[..., None] * 0.25 * smooth_noise(t, (len(_ACRO_LIMBS), 3), rng, fmax=1.0)
    if kind == "somersault":  # tucked: knees to the chest, hands on the shins
        for right in (False, True):
            _side(rv, "left_hip", e * _xyz(rng.uniform(-2.15, -1.7)), right)
            _side(rv, "left_knee", e * _xyz(rng.uniform(1.9, 2.5)), right)
            _side(rv, "left_shoulder", e * _xyz(0, rng.uniform(-0.6, 0.2), rng.uniform(-1.3, -0.6)), right)
            _side(rv, "left_elbow", e * _xyz(0, 0, -rng.uniform(0.6, 1.6)), right)
        for jn, k in (("spine1", 0.5), ("spine2", 0.45), ("spine3", 0.3), ("neck", 0.5)):
            rv[:, J[jn]] += e[:, 0, None] * _xyz(k * rng.uniform(0.5, 1.0))
        if rng.random() < 0.5:  # in the air (else rolled along the floor)
            height = rng.uniform(0.3, 0.9)
            tt = np.clip((t - t0) / turn_s, 0, 1)
            lift = 4 * height * tt * (1 - tt)
    else:  # arms overhead, legs straight, together or apart
        spread = rng.uniform(0.4, 0.85) if kind == "cartwheel" else rng.uniform(0.0, 0.3)
        split = 0.0 if kind == "cartwheel" else rng.uniform(0.0, 1.6) * (rng.random() < 0.6)
        lead = rng.random() < 0.5
        arch = rng.uniform(-0.25, 0.1)  # back arched (walkover) to a little bent
        for right in (False, True):
            _side(rv, "left_shoulder", e * _xyz(0, -rng.uniform(2.6, 2.9), rng.uniform(-0.4, 0.1)), right)  # from hanging to overhead
            _side(rv, "left_elbow", e * _xyz(0, 0, -rng.uniform(0.0, 0.35)), right)
            _side(rv, "left_wrist", e * _xyz(0, rng.uniform(-0.9, -0.4), 0), right)  # palms on the floor
            flex = -split if right == lead else 0.4 * split / 1.6
            _side(rv, "left_hip", e * _xyz(flex, -spread), right)
            _side(rv, "left_knee", e * _xyz(rng.uniform(0.0, 0.3)), right)
        for jn in ("spine1", "spine2", "spine3"):
            rv[:, J[jn]] += e[:, 0, None] * _xyz(arch)
    turn = np.zeros((n, 2))
    turn[:, 1 if kind == "cartwheel" else 0] = angle
    speed = (0.0 if kind == "cartwheel" else rng.uniform(0.3, 1.2)) * pose
    return rv, speed, np.zeros(n), lift, turn


def act_kick(t, dur, rng):
    """High kicks, one leg: to the front (hip flexed up to 130 deg, knee chambered then
    straight), to the side (the leg out and up, the trunk leaning away) or to the back (the
    trunk tipping forward); the standing knee gives a little and the arms go out for balance."""
    n = len(t)
    rv = np.zeros((n, N_JOINTS, 3))
    kind, right = rng.integers(3), rng.random() < 0.5
    reps = max(1, int(dur // rng.uniform(0.9, 1.8)))
    phase = (t / dur * reps) % 1.0
    k = np.sin(np.pi * phase) ** 2 * envelope(t, dur, 0.3)
    chamber = np.sin(np.pi * phase) ** 2 * (1 - k) * 2.0  # the knee bends on the way up and down
    height = rng.uniform(0.6, 1.0)
    kx = lambda *v: _xyz(*v)  # noqa: E731
    if kind == 0:
        _side(rv, "left_hip", kx(-2.25 * height * k, 0.0, 0.1 * k), right)
        rv[:, J["pelvis"]] += kx(-0.3 * k)  # the pelvis tips back under a high front kick
    elif kind == 1:
        _side(rv, "left_hip", kx(-0.4 * k, -1.3 * height * k, 0.5 * k), right)
        rv[:, J["spine1"]] += kx(0, (0.35 if not right else -0.35) * k)
    else:
        _side(rv, "left_hip", kx(0.5 * height * k), right)
        rv[:, J["pelvis"]] += kx(0.6 * height * k)
    _side(rv, "left_knee", kx(1.5 * chamber + 0.05), right)
    _side(rv, "left_ankle", kx(0.35 * k), right)  # toes pointed
    _side(rv, "left_knee", kx(0.25 * k), not right)
    for side in (False, True):
        _side(rv, "left_shoulder", kx(0, -rng.uniform(0.5, 1.1) * k, rng.uniform(-0.4, 0.2) * k), side)
        _side(rv, "left_elbow", kx(0, 0, -rng.uniform(0.2, 1.2) * k), side)
    return rv, np.zeros(n), np.zeros(n), np.zeros(n)


def act_crossturn(t, dur, rng):
    """Pivot turns and spins with the legs crossed (dance: one leg across the other, on the
    balls of the feet), the arms wrapped in or held out."""
    n = len(t)
    env = envelope(t, dur, 0.3)
    e = env[:, None]
    rv = np.zeros((n, N_JOINTS, 3))
    rate = rng.choice([-1.0, 1.0]) * rng.uniform(2.5, 6.5)
    lead = rng.random() < 0.5
    cross = rng.uniform(0.3, 0.6)  # the front leg's adduction: its foot lands past the other
    for right in (False, True):
        front = right == lead
        _side(rv, "left_hip", e * _xyz(-0.35 if front else 0.1, cross if front else 0.0,
                                       0.3 if front else -0.1), right)
        _side(rv, "left_knee", e * _xyz(rng.uniform(0.1, 0.6)), right)
        _side(rv, "left_ankle", e * _xyz(rng.uniform(0.2, 0.6)), right)  # up on the balls of the feet
        wrapped = rng.random() < 0.5
        _side(rv, "left_shoulder", e * (_xyz(0, -0.4, -0.9) if wrapped else _xyz(0, -1.2, -0.2)), right)
        _side(rv, "left_elbow", e * _xyz(0, 0, -(1.4 if wrapped else 0.3)), right)
    rv[:, J["spine2"]] += e * _xyz(0, 0, 0.25 * np.sign(rate))
    rv[:, J["neck"]] += e * _xyz(0, 0, 0.4 * np.sign(rate))  # spotting: the head leads the turn
    return rv, np.zeros(n), rate * env, np.zeros(n)


def act_lying(t, dur, rng):
    """Down to the floor and lying on the back, the front or a side, limbs moving (legs raised
    and cycling, arms overhead or out), then up again: floor work the standing poses never show."""
    n = len(t)
    down = rng.uniform(0.7, 1.2)
    s = smoothstep(t / down) * smoothstep((dur - t) / down)
    e = s[:, None]
    rv = np.zeros((n, N_JOINTS, 3))
    kind = rng.integers(3)  # back, front, side
    for right in (False, True):
        raise_leg = rng.uniform(-1.4, 0.0) if kind != 1 else rng.uniform(0.0, 0.3)
        _side(rv, "left_hip", e * (_xyz(raise_leg, -rng.uniform(0.0, 0.5)) + 0.5 * smooth_noise(
            t, 3, rng, fmax=1.0) * [1.0, 0.4, 0.3]), right)
        _side(rv, "left_knee", e * _xyz(rng.uniform(0.0, 1.6) + 0.5 * smooth_noise(t, 1, rng, fmax=1.0)[:, 0]), right)
        _side(rv, "left_shoulder", e * (_xyz(0, -rng.uniform(0.0, 2.6), rng.uniform(-0.8, 0.4))
                                        + 0.5 * smooth_noise(t, 3, rng, fmax=0.8)), right)
        _side(rv, "left_elbow", e * _xyz(0, 0, -rng.uniform(0.0, 1.5)), right)
    rv[:, J["neck"]] += e * _xyz(rng.uniform(-0.4, 0.5), 0, rng.uniform(-0.6, 0.6))
    turn = np.zeros((n, 2))
    if kind == 2:  # on a side: a quarter turn about the forward axis
        turn[:, 1] = rng.choice([-1.0, 1.0]) * (np.pi / 2) * s
    else:  # pitch +90 deg lays the body on its front, -90 deg on its back
        turn[:, 0] = (np.pi / 2 if kind == 1 else -np.pi / 2) * s
    return rv, np.zeros(n), np.zeros(n), np.zeros(n), turn


def act_static(t, dur, rng):
    """A calibration pose held still, as every lab records one (a static trial): arms raised
    to a T- or A-pose, forearms turned palms down to palms forward, elbows nearly straight,
    feet apart; only sway. The walking and reaching poses never hold the arms out like this."""
    n = len(t)
    e = (smoothstep(t / 0.6) * smoothstep((dur - t) / 0.6))[:, None]
    rv = 0.01 * smooth_noise(t, (N_JOINTS, 3), rng, fmax=0.5)
    lift = rng.uniform(0.25, 1.3)  # from the hanging arm: 0.25 an arm still low, 1.3 a T-pose
    for right in (False, True):
        _side(rv, "left_shoulder", e * _xyz(0, -lift * rng.uniform(0.92, 1.08), rng.uniform(-0.2, 0.2)), right)
        _side(rv, "left_elbow", e * _xyz(rng.uniform(-0.9, 0.7), 0, rng.uniform(0.0, 0.35)), right)
        _side(rv, "left_hip", e * _xyz(0, -rng.uniform(0.0, 0.15)), right)
    return rv, np.zeros(n), np.zeros(n), np.zeros(n)


_BODY_FUNCS = {"static": act_static, "kick": act_kick, "crossturn": act_crossturn, "lying": act_lying, "acro": act_acro, "floor": act_floor, "dance": act_dance, "walk": act_walk, "run": act_run, "turn": act_turn, "reach": act_reach, "squat": act_squat,
               "jump": act_jump, "bend": act_bend, "idle": act_idle, "rom": act_rom, "random": act_random}
_DURATIONS = {"floor": (3.0, 7.0), "dance": (3.0, 8.0), "walk": (2.0, 6.0), "run": (1.5, 4.0), "turn": (1.0, 3.0), "reach": (1.5, 5.0),
              "squat": (2.0, 5.0), "jump": (1.6, 2.8), "bend": (2.0, 4.0), "idle": (1.0, 4.0),
              "rom": (2.0, 6.0), "random": (2.0, 5.0), "acro": (2.5, 4.5), "kick": (2.0, 5.0),
              "crossturn": (1.2, 3.0), "lying": (3.5, 7.0), "static": (2.0, 5.0)}


# ---------------------------------------------------------------- fingers

_FINGER_GAIN = {1: 1.2, 2: 1.6}  # MCP, PIP flexion per unit curl (the DIP follows the PIP: couple_distal)
_SPREAD = {"index": -0.28, "middle": -0.05, "ring": 0.14, "pinky": 0.33}
# Neighbouring fingers follow each other (tendon coupling): rows mix the raw curls.
_COUPLING = np.array([[0.85, 0.15, 0.0, 0.0], [0.1, 0.75, 0.15, 0.0], [0.0, 0.2, 0.65, 0.15],
                      [0.0, 0.0, 0.3, 0.7]])  # index, middle, ring, pinky


def _hand_state(t, dur, rng, kind):
    """Per-frame (curl [n, 4] index..pinky, spread [n], thumb curl [n], wrist [n, 3])."""
    n = len(t)
    base = 0.25 + 0.08 * smooth_noise(t, 4, rng, fmax=0.7)
    spread = np.full(n, 0.3)
    thumb = np.full(n, 0.25)
    wrist = 0.12 * smooth_noise(t, 3, rng, fmax=0.8)
    env = envelope(t, dur, rng.uniform(0.15, 0.4))
    if kind == "grasp":
        base = base + env[:, None] * (rng.uniform(0.5, 0.75) - base)
        thumb = thumb + env * 0.5
    elif kind == "point":
        target = np.array([0.0, 0.95, 0.95, 0.95])
        base = base + env[:, None] * (target - base)
        thumb = thumb + env * 0.45
    elif kind == "spread":
        base = base * (1 - env[:, None])
        spread = spread + env * 0.7
        thumb = thumb * (1 - env) - 0.2 * env
    elif kind == "pinch":
        base = base + env[:, None] * (np.array([0.55, 0.35, 0.3, 0.3]) - base)
        thumb = thumb + env * 0.6
    elif kind == "single":
        f = rng.integers(0, 4)
        freq = rng.uniform(0.8, 2.5)
        base = base.copy()
        base[:, f] += env * 0.7 * (0.5 - 0.5 * np.cos(2 * np.pi * freq * t))
    elif kind == "wave":
        freq = rng.uniform(2.5, 4.5)
        wrist = wrist + env[:, None] * np.array([0, 0.6, 0.15]) * np.sin(2 * np.pi * freq * t)[:, None]
        base = base * (1 - 0.8 * env[:, None])
    curl = np.clip(base @ _COUPLING.T, -0.1, 1.0)
    return curl, spread, thumb, wrist


def finger_motion(times: np.ndarray, rng: np.random.Generator, seg=(0.6, 2.5)) -> np.ndarray:
    """Rotation vectors [T, 52, 3] holding only the two hands' finger joints and wrists (the
    four fingers' end joints stay 0: couple_distal sets them from the middle joints)."""
    times = np.asarray(times, dtype=np.float64)
    out = np.zeros((len(times), N_JOINTS, 3))
    for right in (False, True):
        def pick():
            dur = rng.uniform(*seg)
            return dur, lambda tl: _hand_rv(tl, dur, rng, right)
        out += _timeline(times, rng, pick, FADE_S * 0.5)
    return out


def _hand_rv(t, dur, rng, right):
    kind = HAND_ACTIVITIES[rng.choice(len(HAND_ACTIVITIES), p=[0.3, 0.2, 0.1, 0.1, 0.1, 0.12, 0.08])]
    curl, spread, thumb, wrist = _hand_state(t, dur, rng, kind)
    rv = np.zeros((len(t), N_JOINTS, 3))
    for fi, f in enumerate(("index", "middle", "ring", "pinky")):
        for k in (1, 2):
            val = _xyz(0, _FINGER_GAIN[k] * curl[:, fi], spread * _SPREAD[f] if k == 1 else 0.0)
            _side(rv, f"left_{f}{k}", val, right)
    _side(rv, "left_thumb1", _xyz(0.4 * thumb, 0.1 * thumb, 0.5 * thumb), right)
    _side(rv, "left_thumb2", _xyz(0.15 * thumb, 0, 0.6 * thumb), right)
    _side(rv, "left_thumb3", _xyz(0, 0, 0.8 * thumb), right)
    _side(rv, "left_wrist", wrist, right)
    return rv


# Free motion: a finger's distal joint (DIP) cannot flex alone, it follows the middle one (PIP)
# (skeleton.DIP_PIP_RATIO and its sources; Roda-Sales, Sancho-Bru & Vergara 2022 fit the ratio
# finger by finger, hence a spread). The generator's per-joint sway once moved every DIP on its
# own (1.4 deg sd): no hand does that.
DIP_PIP_SPREAD = 0.07  # sd of the ratio per finger and take
_SIDE_FINGERS = LEFT_HAND + RIGHT_HAND


def distal_ratios(rng: np.random.Generator) -> np.ndarray:
    """[2 sides, 4 fingers] DIP/PIP flexion ratios of one take's hands, drawn from a child of
    ``rng`` so that the parent's stream (the body's motion, the noise) stays as it was."""
    return np.clip(rng.spawn(1)[0].normal(DIP_PIP_RATIO, DIP_PIP_SPREAD, (2, 4)), 0.5, 0.85)


def couple_distal(rv: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rotation vectors [T, J, 3] with each finger's distal joint flexed (its Y axis) in
    proportion to its middle joint (``distal_ratios``); everything else as it was."""
    ratios = distal_ratios(rng)
    out = np.array(rv, dtype=np.float64)
    for s, side in enumerate(("left", "right")):
        for k, f in enumerate(FOUR_FINGERS):
            out[:, J[f"{side}_{f}3"]] = 0.0
            out[:, J[f"{side}_{f}3"], 1] = ratios[s, k] * out[:, J[f"{side}_{f}2"], 1]
    return out


# ---------------------------------------------------------------- timeline


def _timeline(times, rng, pick, fade):
    """Cross-faded sum of segments. ``pick()`` -> (duration, f) and ``f(t_local)`` -> array
    [n, ...] for the segment; segments follow each other and overlap by ``fade``."""
    t0, t1 = float(times.min()), float(times.max())
    start = t0 - rng.uniform(0, 2.0)
    acc, wsum = None, np.zeros(len(times))
    while start < t1:
        dur, make = pick()
        sel = (times > start - fade) & (times < start + dur + fade)
        if sel.any():
            tl = times[sel] - start
            val = make(tl)
            w = smoothstep((tl + fade) / (2 * fade)) * smoothstep((dur + fade - tl) / (2 * fade)) + 1e-6
            if acc is None:
                acc = np.zeros((len(times),) + val.shape[1:])
            acc[sel] += w.reshape((-1,) + (1,) * (val.ndim - 1)) * val
            wsum[sel] += w
        start += dur
    return acc / wsum.reshape((-1,) + (1,) * (acc.ndim - 1))


def opt_in_weights(acro=0.0, hard=0.0):
    """procedural_motion weights giving acrobatics about ``acro`` of the activity segments and
    the hard poses (high kicks, crossed-leg turns, lying: the poses real dance and floor takes
    have that the default mix lacks) about ``hard``, split evenly (None for 0, 0: the defaults)."""
    shares = {"acro": acro or 0.0, "hard": hard or 0.0}
    for name, share in shares.items():
        if not 0 <= share < 1:
            raise RomoError(f"{'acrobatics' if name == 'acro' else 'hard-pose'} share must be between 0 and 1, "
                            f"got {share}")
    total = sum(shares.values())
    if total == 0:
        return None
    if total >= 1:
        raise RomoError(f"acrobatics and hard-pose shares add up to {total:g}: they must leave room for the rest")
    base = sum(DEFAULT_WEIGHTS.values()) / (1 - total)
    return {a: share * base / len(OPT_IN[k]) for k, share in shares.items() for a in OPT_IN[k] if share}


def acro_weights(share):
    """procedural_motion weights giving acrobatics about ``share`` of the activity
    segments (None for 0: the defaults, which have none)."""
    return opt_in_weights(acro=share)


def procedural_motion(n_frames: int, rng: np.random.Generator, rate: float = 120.0,
                      skeleton: Optional[Skeleton] = None, activities: Optional[Sequence[str]] = None,
                      times: Optional[np.ndarray] = None, hands: bool = True,
                      energy: Optional[float] = None, weights: Optional[dict] = None) -> Motion:
    """A procedural motion of ``n_frames`` at ``rate`` Hz (or at explicit ``times``).

    ``activities``: names from ACTIVITIES to draw from (default: all, weighted by
    DEFAULT_WEIGHTS). The root walks a path that stays inside about +-3 m of the origin.
    ``energy`` speeds every activity up (>1) or down (<1); default random in 0.85-1.35.
    ``weights``: activity weights replacing DEFAULT_WEIGHTS' (e.g. {"acro": 1.0}); an
    activity named in ``activities`` is drawn even where its default weight is 0.
    """
    skeleton = skeleton or make_skeleton()
    regular = times is None
    times = np.arange(n_frames) / rate if times is None else np.sort(np.asarray(times, dtype=np.float64))
    names = list(activities or ACTIVITIES)
    for a in names:
        if a not in _BODY_FUNCS:
            raise RomoError(f"unknown activity {a!r} (one of {', '.join(ACTIVITIES)})")
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    p = np.array([w[a] if w[a] > 0 or not activities else 1.0 for a in names], dtype=np.float64)
    if p.sum() <= 0:
        raise RomoError("activity weights are all zero")
    p /= p.sum()
    speed_scale = float(rng.uniform(0.85, 1.35) if energy is None else energy)
    ts = times * speed_scale

    def pick():
        name = names[rng.choice(len(names), p=p)]
        dur = rng.uniform(*_DURATIONS[name])

        def make(tl):
            rv, speed, yaw, lift, *turn = _BODY_FUNCS[name](tl, dur, rng)
            turn = turn[0] if turn else np.zeros((len(tl), 2))
            # turns are blended as (cos, sin): a full turn ends where it began
            return np.concatenate([rv.reshape(len(tl), -1), np.cos(turn), np.sin(turn),
                                   speed[:, None], yaw[:, None], lift[:, None]], 1)
        return dur, make

    acc = _timeline(ts, rng, pick, FADE_S)
    n = len(times)
    rv = acc[:, :N_JOINTS * 3].reshape(n, N_JOINTS, 3) + neutral_pose(n, rng)
    speed, yaw_rate, lift = acc[:, -3] * speed_scale, acc[:, -2] * speed_scale, acc[:, -1]
    c = N_JOINTS * 3
    pitch, roll = np.arctan2(acc[:, c + 2], acc[:, c]), np.arctan2(acc[:, c + 3], acc[:, c + 1])
    tumbles = bool(np.abs(pitch).max() > 1e-6 or np.abs(roll).max() > 1e-6)
    rv += _NOISE_AMP[:, None] * smooth_noise(ts, (N_JOINTS, 3), rng, fmax=1.5)
    if hands:
        hand_idx = LEFT_HAND + RIGHT_HAND + [J["left_wrist"], J["right_wrist"]]
        rv[:, hand_idx] += finger_motion(ts, rng)[:, hand_idx]
    # every joint turns in its anatomical axes only (finger hinges, knuckles without a turn
    # about the bone), as in the solved skeletons studio ground truth comes from
    rv = clamp_rotvec(couple_distal(rv, rng) * JOINT_DOF)
    root = _root_path(times, speed, yaw_rate, rng)
    heading = root[:, 3]
    pelvis = rotvec_to_matrix(rv[:, 0])
    glob = yaw_matrix(heading) @ pelvis
    if tumbles:  # whole-body turns about the heading's lateral (X) and forward (Y) axes
        glob = yaw_matrix(heading) @ rotvec_to_matrix(pitch[:, None] * [1.0, 0, 0]) \
            @ rotvec_to_matrix(roll[:, None] * [0, 1.0, 0]) @ pelvis
    rv[:, 0] = matrix_to_rotvec(glob)
    pos = np.concatenate([root[:, :2], np.zeros((n, 1))], 1)
    if regular:  # a take: feet stay planted; sparse batch times keep the commanded path
        pos = plant_feet(skeleton, rv, pos, lift, times, hands_down=tumbles)
        pos[:, :2] -= (pos[:, :2].min(0) + pos[:, :2].max(0)) / 2  # centred in the volume
    pos = ground(skeleton, rv, pos, lift, hands_down=tumbles)
    return Motion(rotvec=rv, root_pos=pos, times=times, rate=rate)


def _root_path(times, speed, yaw_rate, rng, radius=3.0):
    """Integrate heading and forward speed; steer back towards the centre near the edge."""
    n = len(times)
    dt = np.diff(times, prepend=times[0])
    out = np.zeros((n, 4))
    x, y, h = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)
    for i in range(n):  # sequential by nature; cheap next to the FK
        r = np.hypot(x, y)
        if r > radius * 0.7 and speed[i] > 0.05:
            want = np.arctan2(-x, y)  # heading whose forward (sin h, -cos h) points home
            err = (want - h + np.pi) % (2 * np.pi) - np.pi
            h += np.clip(err, -1, 1) * 2.0 * dt[i] * min(1.0, (r - radius * 0.7) / (radius * 0.3) + 0.3)
        h += yaw_rate[i] * dt[i]
        x += speed[i] * np.sin(h) * dt[i]
        y -= speed[i] * np.cos(h) * dt[i]
        out[i] = x, y, 0.0, h
    return out


# Points that can touch the floor, with their depth below the joint (fractions of height):
# balls of the feet, heels (under the ankles), kneecaps, the buttocks (under the pelvis).
FOOT_POINTS = ("left_foot", "right_foot", "left_ankle", "right_ankle", "left_knee", "right_knee", "pelvis")
FOOT_DEPTH = np.array([0.009, 0.009, 0.039, 0.039, 0.03, 0.03, 0.07])
# upside down the hands (palms under the wrists), elbows, shoulders, the head and the upper
# back touch too;
# only motions that tumble use them, so the other takes stay as they were
_HAND_POINTS = ("left_wrist", "right_wrist", "left_middle2", "right_middle2", "head", "spine3",
                "left_elbow", "right_elbow", "left_shoulder", "right_shoulder")
_HAND_DEPTH = np.array([0.02, 0.02, 0.008, 0.008, 0.07, 0.07, 0.03, 0.03, 0.05, 0.05])


def _contacts(skeleton: Skeleton, R, root_pos, offsets=None, hands_down=False):
    """Floor-contact candidates: positions [T, C, 3] (each lowered to its skin surface)."""
    off = skeleton.offsets if offsets is None else offsets
    G, P = forward_kinematics(R, off, root_pos)
    names, depth = FOOT_POINTS, FOOT_DEPTH
    if hands_down:
        names, depth = names + _HAND_POINTS, np.concatenate([depth, _HAND_DEPTH])
    pts = P[:, [J[n] for n in names]].copy()
    pts[..., 2] -= depth * skeleton.height
    ends = [k for k, nm in enumerate(skeleton.end_names) if nm.endswith("toe_tip")]
    tips = P[:, skeleton.end_parents[ends]] + np.einsum("tkij,kj->tki", G[:, skeleton.end_parents[ends]],
                                                        skeleton.end_offsets[ends])
    tips[..., 2] -= 0.009 * skeleton.height
    return np.concatenate([pts, tips], 1)


def ground(skeleton: Skeleton, rv, root_pos, lift=None, offsets=None, hands_down=False):
    """Set the root height so the lowest contact point touches the floor (plus ``lift``)."""
    pos0 = root_pos.copy()
    pos0[:, 2] = 0.0
    low = _contacts(skeleton, rotvec_to_matrix(rv), pos0, offsets, hands_down)[..., 2].min(1)
    out = root_pos.copy()
    out[:, 2] = -low + (0.0 if lift is None else lift)
    return out


def plant_feet(skeleton: Skeleton, rv, root_pos, lift, times, hands_down=False):
    """Move the root so that the supporting point (the lowest contact) does not slide on
    the floor; in flight (``lift`` > 1 cm) the commanded root velocity is kept."""
    rel = _contacts(skeleton, rotvec_to_matrix(rv), np.zeros_like(root_pos), hands_down=hands_down)
    k = rel[..., 2].argmin(1)
    t = np.arange(1, len(times))
    sup = k[t - 1]  # the point that was the support during the interval
    planted = -(rel[t, sup, :2] - rel[t - 1, sup, :2])
    commanded = np.diff(root_pos[:, :2], axis=0)
    step = np.where((lift[1:] > 0.01)[:, None], commanded, planted)
    # support changes can kink the path: bound each step and smooth over ~50 ms
    dt = np.diff(times)[:, None]
    cap = np.maximum(1.6 * np.linalg.norm(commanded, axis=1, keepdims=True), 1.2 * dt)
    norm = np.linalg.norm(step, axis=1, keepdims=True)
    step = step * np.minimum(1.0, cap / np.maximum(norm, 1e-12))
    width = min(7, len(step))  # a kernel longer than a very short take would lengthen it
    kernel = np.ones(width) / width
    step = np.stack([np.convolve(step[:, i], kernel, mode="same") for i in range(2)], 1)
    out = root_pos.copy()
    out[1:, :2] = root_pos[0, :2] + np.cumsum(step, 0)
    return out
