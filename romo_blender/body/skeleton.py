"""Template skeleton: SMPL+H topology (52 joints), anthropometric rest pose, limits, FK.

Conventions (used by every stage that touches joints):

* Units metres, Blender's world frame: +Z up, the subject faces -Y, its left is +X.
* Rest pose is a T-pose (arms along +-X, palms down, thumbs forward) and every joint's
  rest frame equals the world frame (as in SMPL): a local rotation ``R_j`` is expressed in
  axes X = subject's left, Y = backward, Z = up.
* ``offsets[j]`` is joint j's rest position minus its parent's; the root's offset is unused
  (the root translation is given per frame).
* Forward kinematics: ``G_j = G_parent @ R_j`` and ``p_j = p_parent + G_parent @ offsets[j]``.
  A point rigidly attached to joint j at rest offset ``o`` is at ``p_j + G_j @ o``.
* Bone axis of joint j (``bone_axis[j]``): the unit rest direction from joint j to its
  primary child (or end site): pelvis -> spine1, spine3 -> neck, wrist -> middle1,
  foot -> toe tip, head -> head top, finger3 -> finger tip. Twist is rotation about this
  axis, swing is the rest (minimal, Rodrigues) rotation of the bone direction:
  ``R = swing @ twist`` (twist is applied first, about the rest bone axis).
* Joint limits are boxes on the rotation vector of ``R_j`` (radians, per axis X, Y, Z in
  the rest frame); right-side limits are the mirror images of the left ones.
  Sign cues for the left side: hip flexion is -X, knee flexion +X, spine forward bend +X,
  shoulder lowering +Y, elbow flexion -Z, finger flexion +Y, thumb flexion +Z.
"""

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..errors import RomoError
from .rotations import matrix_to_rotvec, rotation_between, rotvec_to_matrix

BODY_JOINTS = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist",
]
BODY_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
FINGERS = ["index", "middle", "pinky", "ring", "thumb"]  # SMPL+H order


def _hand_names(side):
    return [f"{side}_{f}{k}" for f in FINGERS for k in (1, 2, 3)]


JOINT_NAMES = BODY_JOINTS + _hand_names("left") + _hand_names("right")


def _hand_parents(wrist, start):
    out = []
    for f in range(5):
        base = start + 3 * f
        out += [wrist, base, base + 1]
    return out


PARENTS = BODY_PARENTS + _hand_parents(20, 22) + _hand_parents(21, 37)
N_JOINTS = len(JOINT_NAMES)  # 52
N_BODY = len(BODY_JOINTS)  # 22
JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}
LEFT_HAND = list(range(22, 37))
RIGHT_HAND = list(range(37, 52))

# Per-segment scale keys of a subject (1.0 = reference proportions).
SEGMENTS = ("torso", "neck", "head", "hip_width", "shoulder_width", "upper_arm", "forearm",
            "hand", "thigh", "shank", "foot", "girth")

REFERENCE_HEIGHT = 1.75

# ---------------------------------------------------------------- rest pose (left side)
# Offsets from the parent as fractions of height (body) or metres at 1.75 m (hand),
# with the segment scale that stretches them.
_BODY_OFFSETS = {
    "pelvis": ((0.0, 0.0, 0.56), None),  # rest height of the root
    "left_hip": ((0.050, 0.004, -0.050), "hip_width"),
    "left_knee": ((0.004, -0.002, -0.230), "thigh"),
    "left_ankle": ((0.0, 0.010, -0.250), "shank"),
    "left_foot": ((0.004, -0.085, -0.030), "foot"),
    "spine1": ((0.0, 0.006, 0.065), "torso"),
    "spine2": ((0.0, 0.0, 0.065), "torso"),
    "spine3": ((0.0, -0.002, 0.035), "torso"),
    "neck": ((0.0, 0.006, 0.095), "torso"),
    "head": ((0.0, -0.004, 0.060), "neck"),
    "left_collar": ((0.040, 0.004, 0.058), "torso"),
    "left_shoulder": ((0.060, 0.004, 0.002), "shoulder_width"),
    "left_elbow": ((0.180, 0.0, 0.0), "upper_arm"),
    "left_wrist": ((0.146, 0.0, 0.0), "forearm"),
}
# Hand (left, metres at the reference height): per finger joint1 offset from the wrist,
# then joint2, joint3 and tip offsets.
_HAND = {
    "index": [(0.088, -0.025, 0.000), (0.040, -0.002, -0.002), (0.024, 0.0, -0.002), (0.021, 0.0, -0.002)],
    "middle": [(0.092, -0.005, 0.002), (0.045, 0.0, -0.002), (0.028, 0.0, -0.002), (0.023, 0.0, -0.002)],
    "ring": [(0.086, 0.014, 0.000), (0.041, 0.002, -0.002), (0.027, 0.0, -0.002), (0.022, 0.0, -0.002)],
    "pinky": [(0.078, 0.031, -0.004), (0.033, 0.003, -0.002), (0.019, 0.001, -0.002), (0.019, 0.0, -0.002)],
    "thumb": [(0.022, -0.022, -0.012), (0.030, -0.026, -0.008), (0.025, -0.020, -0.004), (0.022, -0.014, -0.002)],
}
# End sites: (name, parent joint, offset as height fraction or hand metres, segment).
_END_SITES_LEFT = [("left_toe_tip", "left_foot", (0.0, -0.034, 0.0), "foot")]
_HEAD_TOP = ("head_top", "head", (0.0, -0.010, 0.110), "head")

_DEG = np.pi / 180.0
# Rotation-vector box limits (degrees) for left-side and central joints: (lo xyz, hi xyz).
_LIMITS_DEG = {
    "left_hip": ((-125, -50, -45), (30, 30, 45)),
    "left_knee": ((0, -8, -20), (150, 8, 20)),
    "left_ankle": ((-30, -25, -25), (50, 25, 25)),
    "left_foot": ((-50, -5, -5), (25, 5, 5)),
    "spine1": ((-25, -25, -25), (45, 25, 25)),
    "spine2": ((-20, -20, -25), (40, 20, 25)),
    "spine3": ((-15, -15, -20), (30, 15, 20)),
    "neck": ((-35, -30, -45), (40, 30, 45)),
    "head": ((-25, -20, -40), (30, 20, 40)),
    "left_collar": ((-12, -30, -25), (12, 12, 20)),
    "left_shoulder": ((-90, -95, -100), (90, 95, 50)),
    "left_elbow": ((-90, -8, -150), (90, 8, 0)),
    "left_wrist": ((-25, -70, -20), (25, 80, 35)),
    "finger1": ((-6, -20, -22), (6, 95, 22)),
    "finger2": ((-4, 0, -4), (4, 110, 4)),
    "finger3": ((-4, 0, -4), (4, 85, 4)),
    # Thumb flexion/opposition (tip across the palm) is +Z with some +X.
    "left_thumb1": ((-20, -30, -25), (45, 30, 45)),
    "left_thumb2": ((-15, -20, -10), (30, 20, 55)),
    "left_thumb3": ((-10, -15, -10), (10, 15, 75)),
}


def mirror_name(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


def mirror_rotvec(rv: np.ndarray) -> np.ndarray:
    """Mirror image across the X=0 plane of a rotation vector [..., 3]: (x, -y, -z)."""
    return rv * np.array([1.0, -1.0, -1.0])


def _limit_key(name: str) -> str:
    left = name.replace("right_", "left_")
    if left in _LIMITS_DEG:
        return left
    for f in ("index", "middle", "ring", "pinky"):
        for k in (1, 2, 3):
            if left == f"left_{f}{k}":
                return f"finger{k}"
    return ""


def _limits() -> Tuple[np.ndarray, np.ndarray]:
    lo = np.full((N_JOINTS, 3), -np.pi)
    hi = np.full((N_JOINTS, 3), np.pi)
    for j, name in enumerate(JOINT_NAMES):
        key = _limit_key(name)
        if not key:
            continue  # the root is free
        a, b = np.array(_LIMITS_DEG[key][0]) * _DEG, np.array(_LIMITS_DEG[key][1]) * _DEG
        if name.startswith("right_"):
            a, b = mirror_rotvec(b), mirror_rotvec(a)
            a, b = np.minimum(a, b), np.maximum(a, b)
        lo[j], hi[j] = a, b
    return lo, hi


LIMIT_LO, LIMIT_HI = _limits()
# The four fingers' joints (knuckles, middle and end joints; not the thumbs, whose boxes are
# looser guesses), which the solve's refinement keeps in their boxes (SolveParams.finger_limits).
FINGER_JOINTS = np.array([_limit_key(n).startswith("finger") for n in JOINT_NAMES])


def _dof() -> np.ndarray:
    """bool [J, 3]: the rest-frame axes (X, Y, Z) each joint turns about. Anatomy, as the
    solved skeletons of studio ground truth have it: a finger's middle and end joints are
    hinges (flexion about Y), its knuckle flexes and spreads but does not turn about the
    bone (no X), the thumb flexes (Z) with some opposition (X) at its middle joint and is
    a hinge about Z at its end joint; the rest is free. Mirrored hands keep the same axes
    (mirroring negates Y and Z, not the axes)."""
    dof = np.ones((N_JOINTS, 3), dtype=bool)
    for side in ("left", "right"):
        for f in ("index", "middle", "ring", "pinky"):
            dof[JOINT_INDEX[f"{side}_{f}1"]] = (False, True, True)
            dof[[JOINT_INDEX[f"{side}_{f}2"], JOINT_INDEX[f"{side}_{f}3"]]] = (False, True, False)
        dof[JOINT_INDEX[f"{side}_thumb2"]] = (True, False, True)
        dof[JOINT_INDEX[f"{side}_thumb3"]] = (False, False, True)
    return dof


JOINT_DOF = _dof()

# Free motion: a finger's end joint (DIP) does not flex alone, it follows the middle one (PIP)
# at about two thirds of its angle (Rijpkema & Girard 1991, SIGGRAPH; Lin, Wu & Huang 2000,
# IEEE HUMO), with a spread between fingers and people (Roda-Sales et al. 2022, PeerJ 10:e14051).
DIP_PIP_RATIO = 2.0 / 3.0
FOUR_FINGERS = ("index", "middle", "ring", "pinky")


def distal_couplings(sides=("left", "right"), weight: float = 1.0) -> tuple:
    """Rows (end joint, middle joint, local flexion axis Y, DIP_PIP_RATIO, weight) of the four
    fingers of each side: a joint coupling for joint_fit and baseline.fit_chunk."""
    return tuple((JOINT_INDEX[f"{s}_{f}3"], JOINT_INDEX[f"{s}_{f}2"], 1, DIP_PIP_RATIO, weight)
                 for s in sides for f in FOUR_FINGERS)


@dataclass
class Skeleton:
    """A subject's template skeleton. Arrays are float64 and indexed like JOINT_NAMES."""

    offsets: np.ndarray  # [J, 3] rest offset from the parent (root: rest position)
    end_names: List[str]
    end_parents: np.ndarray  # [E] joint index
    end_offsets: np.ndarray  # [E, 3]
    height: float
    scales: Dict[str, float] = field(default_factory=dict)
    names: List[str] = field(default_factory=lambda: list(JOINT_NAMES))
    parents: np.ndarray = field(default_factory=lambda: np.array(PARENTS))
    limit_lo: np.ndarray = field(default_factory=lambda: LIMIT_LO.copy())
    limit_hi: np.ndarray = field(default_factory=lambda: LIMIT_HI.copy())

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def rest_positions(self) -> np.ndarray:
        """[J, 3] joint positions in the rest pose, root at its rest height."""
        pos = np.zeros((self.n_joints, 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] if p < 0 else pos[p] + self.offsets[j]
        return pos

    @property
    def bone_axis(self) -> np.ndarray:
        """[J, 3] unit rest direction of each joint's bone (see module docstring)."""
        return bone_axes(self)

    def index(self, name: str) -> int:
        if name not in JOINT_INDEX:
            raise RomoError(f"unknown joint {name!r} (expected one of the 52 SMPL+H joint names)")
        return JOINT_INDEX[name]


def make_skeleton(height: float = REFERENCE_HEIGHT, scales: Optional[Dict[str, float]] = None) -> Skeleton:
    """Rest skeleton of a subject ``height`` metres tall with per-segment ``scales``.

    ``scales`` maps names in SEGMENTS to factors (default 1). Height is the standing
    height to the head top for unit scales; segment scales change it slightly.
    """
    if not (0.5 <= height <= 2.6):
        raise RomoError(f"subject height {height} m is outside 0.5-2.6 m")
    scales = dict(scales or {})
    bad = set(scales) - set(SEGMENTS)
    if bad:
        raise RomoError(f"unknown segment scale(s) {sorted(bad)}; known: {', '.join(SEGMENTS)}")
    s = {k: float(scales.get(k, 1.0)) for k in SEGMENTS}
    hand_m = height / REFERENCE_HEIGHT * s["hand"]
    offsets = np.zeros((N_JOINTS, 3))
    for name, (off, seg) in _BODY_OFFSETS.items():
        for nm in {name, mirror_name(name)}:
            o = np.array(off) * height * (s[seg] if seg else 1.0)
            if nm.startswith("right_"):
                o[0] = -o[0]
            offsets[JOINT_INDEX[nm]] = o
    # Leg and torso scales move the root's rest height with them.
    offsets[0, 2] = -(offsets[JOINT_INDEX["left_hip"], 2] + offsets[JOINT_INDEX["left_knee"], 2]
                      + offsets[JOINT_INDEX["left_ankle"], 2] + offsets[JOINT_INDEX["left_foot"], 2]) \
        + 0.009 * height
    ends, end_par, end_off = [], [], []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        flip = np.array([sign, 1.0, 1.0])
        for f, rows in _HAND.items():
            for k in range(3):
                offsets[JOINT_INDEX[f"{side}_{f}{k + 1}"]] = np.array(rows[k]) * hand_m * flip
            ends.append(f"{side}_{f}_tip")
            end_par.append(JOINT_INDEX[f"{side}_{f}3"])
            end_off.append(np.array(rows[3]) * hand_m * flip)
        for nm, par, off, seg in _END_SITES_LEFT:
            ends.append(nm.replace("left_", side + "_"))
            end_par.append(JOINT_INDEX[par.replace("left_", side + "_")])
            end_off.append(np.array(off) * height * s[seg] * flip)
    nm, par, off, seg = _HEAD_TOP
    ends.append(nm)
    end_par.append(JOINT_INDEX[par])
    end_off.append(np.array(off) * height * s[seg])
    return Skeleton(offsets=offsets, end_names=ends, end_parents=np.array(end_par),
                    end_offsets=np.array(end_off), height=float(height), scales=s)


_PRIMARY_CHILD = {"pelvis": "spine1", "spine3": "neck", "left_wrist": "left_middle1",
                  "right_wrist": "right_middle1", "left_hip": "left_knee", "right_hip": "right_knee"}


def bone_axes(skel: Skeleton) -> np.ndarray:
    axes = np.zeros((skel.n_joints, 3))
    children: Dict[int, List[int]] = {}
    for j, p in enumerate(skel.parents):
        children.setdefault(int(p), []).append(j)
    for j, name in enumerate(skel.names):
        if name in _PRIMARY_CHILD:
            d = skel.offsets[JOINT_INDEX[_PRIMARY_CHILD[name]]]
        elif children.get(j):
            d = skel.offsets[children[j][0]]
        else:
            e = [k for k, p in enumerate(skel.end_parents) if p == j]
            d = skel.end_offsets[e[0]] if e else np.array([0.0, 0.0, 1.0])
        axes[j] = d / np.linalg.norm(d)
    return axes


# ---------------------------------------------------------------- kinematics


def forward_kinematics(local_rot: np.ndarray, offsets: np.ndarray, root_pos: np.ndarray,
                       parents=PARENTS) -> Tuple[np.ndarray, np.ndarray]:
    """Global rotations and positions from local rotations.

    local_rot [T, J, 3, 3]; offsets [J, 3] or [T, J, 3]; root_pos [T, 3] (root joint
    position in the world). Returns (global_rot [T, J, 3, 3], joint_pos [T, J, 3]) in the
    dtype of ``local_rot`` (float32 in, float32 out). Parents must precede children (true
    for the SMPL+H order).
    """
    local_rot = np.asarray(local_rot)
    dt = np.float32 if local_rot.dtype == np.float32 else np.float64
    T, J = local_rot.shape[:2]
    # joint-major internally: each joint's [T, 3, 3] block is contiguous (3x faster)
    L = np.ascontiguousarray(local_rot.astype(dt, copy=False).transpose(1, 0, 2, 3))
    off = np.asarray(offsets, dtype=dt)
    off = np.ascontiguousarray(np.moveaxis(off, -2, 0)) if off.ndim == 3 else off
    G = np.empty_like(L)
    P = np.empty((J, T, 3), dtype=dt)
    for j, p in enumerate(parents):
        if p < 0:
            G[j] = L[j]
            P[j] = root_pos
            continue
        Gp, o = G[p], off[j]
        np.matmul(Gp, L[j], out=G[j])
        if o.ndim == 2:  # per-frame offsets
            P[j] = P[p] + Gp[:, :, 0] * o[:, 0:1] + Gp[:, :, 1] * o[:, 1:2] + Gp[:, :, 2] * o[:, 2:3]
        else:
            P[j] = P[p] + Gp @ o
    return G.transpose(1, 0, 2, 3), P.transpose(1, 0, 2)


def attach(global_rot: np.ndarray, joint_pos: np.ndarray, joints: np.ndarray,
           local_offsets: np.ndarray) -> np.ndarray:
    """World positions [T, K, 3] of points riding joints [K] at rest offsets [K, 3]
    (or per-frame [T, K, 3])."""
    off = np.asarray(local_offsets, dtype=global_rot.dtype)
    joints = np.asarray(joints)
    Gj = np.moveaxis(global_rot, 1, 0)[joints]  # [K, T, 3, 3], a fast gather on FK output
    if off.ndim == 3:
        moved = np.einsum("ktij,ktj->kti", Gj, np.ascontiguousarray(np.moveaxis(off, 1, 0)))
    else:
        moved = np.einsum("ktij,kj->kti", Gj, off)
    return np.ascontiguousarray((np.moveaxis(joint_pos, 1, 0)[joints] + moved).transpose(1, 0, 2))


def end_site_positions(skel: Skeleton, global_rot, joint_pos) -> np.ndarray:
    return attach(global_rot, joint_pos, skel.end_parents, skel.end_offsets)


def clamp_rotvec(rv: np.ndarray, lo: np.ndarray = LIMIT_LO, hi: np.ndarray = LIMIT_HI) -> np.ndarray:
    """Clamp rotation vectors [..., J, 3] into the per-joint limit boxes."""
    return np.clip(rv, lo, hi)


def clamp_rotations(local_rot: np.ndarray, lo: np.ndarray = LIMIT_LO, hi: np.ndarray = LIMIT_HI) -> np.ndarray:
    """Local rotations [..., J, 3, 3] with their rotation vectors clamped to the limits."""
    return rotvec_to_matrix(clamp_rotvec(matrix_to_rotvec(local_rot), lo, hi))


def within_limits(rv: np.ndarray, lo: np.ndarray = LIMIT_LO, hi: np.ndarray = LIMIT_HI, tol=1e-6) -> np.ndarray:
    return ((rv >= lo - tol) & (rv <= hi + tol)).all(-1)


# ---------------------------------------------------------------- swing / twist


def swing_twist(R: np.ndarray, bone_dir: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Split rotations R [..., 3, 3] into ``R = swing @ twist`` about ``bone_dir`` [..., 3].

    ``swing`` is the minimal (Rodrigues) rotation taking ``bone_dir`` to ``R @ bone_dir``;
    ``twist`` is a rotation about ``bone_dir``. Returns (swing [..., 3, 3], twist angle [...]
    in radians, right-handed about bone_dir, in (-pi, pi]).
    """
    R = np.asarray(R, dtype=np.float64)
    d = np.broadcast_to(np.asarray(bone_dir, dtype=np.float64), R.shape[:-1])
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    swing = rotation_between(d, np.einsum("...ij,...j->...i", R, d))
    twist = np.swapaxes(swing, -1, -2) @ R
    return swing, twist_angle(twist, d)


def twist_angle(twist: np.ndarray, bone_dir: np.ndarray) -> np.ndarray:
    """Signed angle of a rotation about ``bone_dir`` (its component about that axis)."""
    d = np.asarray(bone_dir, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    w = np.stack([twist[..., 2, 1] - twist[..., 1, 2], twist[..., 0, 2] - twist[..., 2, 0],
                  twist[..., 1, 0] - twist[..., 0, 1]], -1)
    sin = 0.5 * np.sum(w * d, -1)
    cos = 0.5 * (np.trace(twist, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin, cos)


def project_joint(R: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The nearest rotation R [..., 3, 3] of a joint that turns only about its ``free``
    rest axes [3] bool: one axis, R's twist about it (a hinge); two, R's swing of the
    third axis (no turn about it); three, R itself."""
    free = np.asarray(free, bool)
    axis = np.eye(3)[np.argmax(free if free.sum() == 1 else ~free)]
    if free.sum() == 1:
        return twist_matrix(swing_twist(R, axis)[1], axis)
    if free.sum() == 2:
        return swing_twist(R, axis)[0]
    return np.asarray(R, dtype=np.float64)


def project_dof(local_rot: np.ndarray, dof: np.ndarray = JOINT_DOF) -> np.ndarray:
    """Local rotations [..., J, 3, 3] with every joint projected onto its degrees of
    freedom (``project_joint``; ``dof`` [J, 3] bool, default the anatomical JOINT_DOF)."""
    out = np.array(local_rot, dtype=np.float64)
    for j in np.flatnonzero(~np.asarray(dof, bool).all(1)):
        out[..., j, :, :] = project_joint(out[..., j, :, :], dof[j])
    return out


def twist_matrix(angle: np.ndarray, bone_dir: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` about ``bone_dir`` (inverse of :func:`twist_angle`)."""
    d = np.asarray(bone_dir, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return rotvec_to_matrix(d * np.asarray(angle)[..., None])


def twist_angles(local_rot: np.ndarray, skel: Skeleton) -> np.ndarray:
    """[..., J] twist of every joint's local rotation about its rest bone axis."""
    return swing_twist(local_rot, skel.bone_axis)[1]
