"""Subjects: a skeleton of some size and proportions with the layout's markers placed on it.

The one definition of where markers sit on a person, shared by the generator (random
subjects, ``sample_subject``) and the solver (the reference subject its networks'
normalisation and the baseline's marker offsets start from).
"""

import zlib
from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

from .layouts import Layout
from .skeleton import JOINT_NAMES, SEGMENTS, Skeleton, bone_axes, make_skeleton

_JOINT_SEGMENT = {"pelvis": "torso", "hip": "thigh", "knee": "shank", "ankle": "foot", "foot": "foot",
                  "spine1": "torso", "spine2": "torso", "spine3": "torso", "neck": "neck", "head": "head",
                  "collar": "shoulder_width", "shoulder": "upper_arm", "elbow": "forearm"}


def _segment_of(joint_name: str) -> str:
    base = joint_name.replace("left_", "").replace("right_", "")
    return _JOINT_SEGMENT.get(base, "hand")  # wrists and fingers


@dataclass
class Subject:
    skeleton: Skeleton
    marker_offsets: np.ndarray  # [M, 3] this subject's marker offsets in joint rest frames
    params: Dict[str, float] = field(default_factory=dict)  # height, scales, placement sd...

    @property
    def height(self) -> float:
        return self.skeleton.height


_LIMB_CHILD = {"shoulder": "elbow", "elbow": "wrist", "hip": "knee", "knee": "ankle"}


def _turn(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """v turned about the unit ``axis`` (Rodrigues)."""
    a = np.radians(degrees)
    return v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * (axis @ v) * (1 - np.cos(a))


def _marker_kinds(layout: Layout, skel: Skeleton, out: np.ndarray):
    """Per marker: 'mid' (middle of a limb bone), 'joint' (a knee, ankle or elbow marker, or one
    named in placement.joint_markers), 'wrist' (the wrist bar: the
    forearm's far end), 'start' (the top of a limb bone: a kneecap or back-of-elbow marker),
    'hand' (a body marker on the hand), 'torso', 'foot', 'head' or ''; and each marker's bone
    length (1 where there is no child joint)."""
    axes = bone_axes(skel)
    kinds, lengths = [], []
    named_joint = set(layout.placement.get("joint_markers", ())) if layout.placement else set()
    for i, j in enumerate(layout.joints):
        name = JOINT_NAMES[j]
        base = name.replace("left_", "").replace("right_", "")
        child = _LIMB_CHILD.get(base)
        length = float(np.linalg.norm(skel.offsets[JOINT_NAMES.index(name.replace(base, child))])) if child else 1.0
        along = float(out[i] @ axes[j]) / length if child else 0.0
        lengths.append(length)
        if child and layout.names[i] in named_joint:  # at the joint though its offset says 0.8 of the bone
            kinds.append("wrist" if base == "elbow" else "joint")
        elif child and 0.15 < along < 0.85:
            kinds.append("mid")
        elif child:
            kinds.append("wrist" if base == "elbow" and along >= 0.85 else "joint" if along >= 0.85 else "start")
        elif base == "wrist" and layout.parts[i] == "body":
            kinds.append("hand")
        elif base in ("pelvis", "spine1", "spine2", "spine3"):
            kinds.append("torso")
        elif base in ("ankle", "foot"):
            kinds.append("foot")
        else:
            kinds.append("head" if base == "head" else "")
    return kinds, np.array(lengths), axes


BAR_GAP = 0.1  # share of the forearm a mid-forearm marker keeps above the wrist bar
# Closest two body markers' centres may sit (metres) when another lab places them, before the
# per-subject tangential noise: the three layouts as designed keep their closest body pair 4.9
# (production), 5.8 (cmu41) and 6.1 cm (pig) apart, vicon53's inner elbow marker sits 6-9 cm
# from its elbow marker. The symmetric turns alone put two body markers within 2 cm (19 mm
# markers touch, a camera merges them) in 47 % of other-lab production subjects: a shoulder
# marker on the top-of-shoulder one, the back-of-elbow marker on the elbow marker, two labels
# no network can tell apart.
MARKER_GAP = 0.04
GAP_TRIES = 20


def _crowded(offsets: np.ndarray, rest: np.ndarray, body: np.ndarray, i: int) -> bool:
    """Whether body marker i sits closer than MARKER_GAP to another body marker (rest pose)."""
    world = rest + offsets
    d = np.linalg.norm(world[body] - world[i], axis=-1)
    return bool(np.sum(d < MARKER_GAP) > 1)  # itself at 0


def _spaced(offsets, rest, body, i, redraw, unmoved):
    """Marker i's offset drawn again (``redraw(generator)``) until it keeps MARKER_GAP from the
    other body markers, from a generator of its own seeded by the subject so far: subjects
    spaced at the first draw, and every take's later draws, stay as they were. ``unmoved``
    where no draw fits."""
    draw = np.random.default_rng(zlib.crc32(offsets.tobytes()))
    trial = offsets.copy()
    for _ in range(GAP_TRIES):
        trial[i] = redraw(draw)
        if not _crowded(trial, rest, body, i):
            return trial[i]
    return unmoved


def _slid_and_turned(v, axis, length, kind, pl, turns, draw):
    """One marker's offset slid along and turned about its bone as lab_placement draws it."""
    if kind == "mid" and "segment_span" in pl:
        v = v + (draw.uniform(*pl["segment_span"]) - float(v @ axis) / length) * length * axis
    if kind == "mid" and "segment_around" in pl:
        v = _turn(v, axis, draw.uniform(*pl["segment_around"]))
    if turns.get(kind):
        v = _turn(v, axis, draw.uniform(*turns[kind]))
    if kind in ("torso", "foot") and f"{kind}_shift" in pl:
        v = v + draw.uniform(*pl[f"{kind}_shift"]) * axis
    return v


def turned_markers(layout: Layout, skel: Skeleton) -> np.ndarray:
    """[M] bool: the markers the layout's other-lab placement (lab_placement) turns about their
    bone (limb, joint, hand and wrist-bar markers, as its table says); all False without one."""
    pl = layout.placement or {}
    turning = {"mid": "segment_around" in pl, "joint": "joint_around" in pl, "start": "start_around" in pl,
               "hand": "hand_around" in pl or "joint_around" in pl, "wrist": "wrist_around" in pl}
    kinds, _, _ = _marker_kinds(layout, skel, place_markers(layout, skel))
    return np.array([turning.get(k, False) for k in kinds], bool)


def lab_placement(layout: Layout, skel: Skeleton, out: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Marker offsets [M, 3] moved the way another lab would place the same marker set
    (layout.placement; each range is drawn from uniformly, per marker unless said):

    - ``segment_span``: a limb marker in the middle of its bone (upper arm, forearm, thigh,
      shank) slides anywhere in this span of the bone's length (HDM05 puts UPA and THI 10 cm
      higher than CMU); ``segment_around`` (degrees) turns it about the bone;
    - ``joint_around`` (degrees): knee, ankle and elbow markers and the hand's body markers
      turn about their bone (real takes put the shank and knee markers 30-40 degrees apart);
      ``start_around`` (degrees) the markers at the top of a limb bone (a kneecap or
      back-of-elbow marker: another lab puts them on the inside of the knee and elbow);
      ``hand_around`` (degrees, default ``joint_around``) the hand's body markers (another lab
      puts both on the back of the hand, 4 cm apart);
    - ``wrist_around`` (degrees), ``wrist_shift`` (share of the forearm, + towards the hand)
      and ``wrist_width`` (factor on the distance from the bone): the wrist bar's two markers
      move together, as one bar (HDM05's bar sits 15-25 % of the forearm higher and narrower);
    - ``torso_shift`` / ``foot_shift`` (metres): pelvis and spine markers slide along the
      spine (waist markers higher or lower), foot markers along the foot;
    - ``pelvis_width``: the pelvis markers spread sideways by this factor (the back ones by
      ``pelvis_back_width`` where given: HDM05's front waist markers are 1.4x CMU's apart,
      its back ones 1.9x); ``head_width`` the head markers;
    - a ``mirrored`` marker moves to the other side with ``mirror_probability`` (HDM05's RBAC
      sits on the left shoulder blade)."""
    pl = layout.placement
    out = out.copy()
    kinds, lengths, axes = _marker_kinds(layout, skel, out)
    joints = np.asarray(layout.joints)
    # degrees each kind of marker turns about its bone (hand markers: as joint ones unless said)
    turns = {"joint": pl.get("joint_around"), "start": pl.get("start_around"),
             "hand": pl.get("hand_around", pl.get("joint_around"))}
    rest = skel.rest_positions()[joints]
    body = np.array([p == "body" for p in layout.parts])
    for i, (kind, j) in enumerate(zip(kinds, joints)):
        start = out[i].copy()
        out[i] = _slid_and_turned(start, axes[j], lengths[i], kind, pl, turns, rng)
        if body[i] and _crowded(out, rest, body, i):
            redraw = lambda draw, i=i, j=j, kind=kind, start=start: _slid_and_turned(  # noqa: E731
                start, axes[j], lengths[i], kind, pl, turns, draw)
            out[i] = _spaced(out, rest, body, i, redraw, start)
    kind = np.asarray(kinds)
    for j in np.unique(joints[kind == "wrist"]):  # one draw per bar
        bar = np.flatnonzero((joints == j) & (kind == "wrist"))
        a, length = axes[j], lengths[bar[0]]
        turn = rng.uniform(*pl.get("wrist_around", (0.0, 0.0)))
        shift = rng.uniform(*pl.get("wrist_shift", (0.0, 0.0))) * length
        width = rng.uniform(*pl.get("wrist_width", (1.0, 1.0)))
        for i in bar:
            along = float(out[i] @ a)
            perp = out[i] - along * a
            out[i] = _turn(perp * width, a, turn) + (along + shift) * a
        # a forearm marker stays above the bar, as on every real forearm (a bar slid up and a
        # marker slid down would otherwise cross: FRM below WRA in ~1 % of the subjects)
        top = min(float(out[i] @ a) for i in bar) - BAR_GAP * length
        for i in np.flatnonzero((joints == j) & (kind == "mid")):
            along = float(out[i] @ a)
            if along > top:
                out[i] += (top - along) * a
    if "pelvis_width" in pl:
        pelvis = joints == JOINT_NAMES.index("pelvis")
        # back markers: behind more than beside the pelvis (a mid-waist marker on the side is not)
        behind = out[:, 1] > 0.5 * np.abs(out[:, 0])
        back = pelvis & behind if "pelvis_back_width" in pl else np.zeros_like(pelvis)
        out[pelvis & ~back, 0] *= rng.uniform(*pl["pelvis_width"])
        if back.any():
            out[back, 0] *= rng.uniform(*pl["pelvis_back_width"])
    if "head_width" in pl:
        out[joints == JOINT_NAMES.index("head"), 0] *= rng.uniform(*pl["head_width"])
    for name in pl.get("mirrored", ()):
        if rng.random() < pl["mirror_probability"]:
            out[layout.names.index(name), 0] *= -1
    return out


def place_markers(layout: Layout, skel: Skeleton, rng: Optional[np.random.Generator] = None,
                  tangential_sd: float = 0.0, skin_sd: float = 0.0, hand_factor: float = 0.25,
                  extra_sticks: Optional[np.ndarray] = None) -> np.ndarray:
    """A subject's marker offsets [M, 3]: the layout's offsets scaled to the skeleton
    (along the bone by the segment scale, across it by girth, hands by the hand scale),
    moved outwards by the stick length and, with ``rng``, varied tangentially and along the
    skin normal (hand markers with ``hand_factor`` of the body spread)."""
    ratio = skel.height / layout.reference_height
    axes = bone_axes(skel)[layout.joints]
    off = layout.offsets
    along = np.sum(off * axes, -1, keepdims=True) * axes
    perp = off - along
    seg = [_segment_of(JOINT_NAMES[j]) for j in layout.joints]
    s_len = np.array([skel.scales.get(s, 1.0) for s in seg])[:, None]
    hand = np.array([s == "hand" for s in seg])[:, None]
    girth = np.where(hand, skel.scales.get("hand", 1.0), skel.scales.get("girth", 1.0))
    out = ratio * (s_len * along + girth * perp)
    normal = np.where(np.linalg.norm(perp, axis=-1, keepdims=True) > 1e-4, perp, off)
    normal = normal / np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
    sticks = layout.sticks + (0.0 if extra_sticks is None else extra_sticks)
    out = out + normal * sticks[:, None]
    if rng is not None and layout.placement and rng.random() < layout.placement["probability"]:
        out = lab_placement(layout, skel, out, rng)
    if rng is not None:
        spread = np.where(np.array([p != "body" for p in layout.parts]), hand_factor, 1.0)[:, None]
        tang = rng.normal(0.0, tangential_sd, off.shape) * spread
        tang -= np.sum(tang * normal, -1, keepdims=True) * normal
        out = out + tang + normal * rng.normal(0.0, skin_sd, (len(off), 1)) * spread
    return out


def sample_subject(layout: Layout, rng: np.random.Generator, height: Optional[float] = None,
                   stick_prob: float = 0.05) -> Subject:
    """A random subject: height 1.5-2.0 m, per-segment proportions, girth, marker placement
    varied 1-2 cm tangentially and a few mm in skin depth, occasionally a marker on a stick."""
    h = float(rng.uniform(1.5, 2.0) if height is None else height)
    scales = {k: float(np.clip(rng.normal(1.0, 0.04), 0.88, 1.12)) for k in SEGMENTS}
    scales["girth"] = float(np.clip(rng.normal(1.0, 0.08), 0.8, 1.3))
    skel = make_skeleton(h, scales)
    tang = float(rng.uniform(0.006, 0.012))  # per-axis sd: 1-2 cm typical displacement
    extra = np.zeros(layout.n_markers)
    if rng.random() < stick_prob:
        arm = [i for i, j in enumerate(layout.joints) if _segment_of(JOINT_NAMES[j]) in ("forearm", "hand")
               and layout.parts[i] == "body"] or list(range(layout.n_markers))
        extra[rng.choice(arm)] = rng.choice([0.0095, 0.039])
    offs = place_markers(layout, skel, rng, tangential_sd=tang, skin_sd=0.003, extra_sticks=extra)
    params = {"height": h, **{f"scale_{k}": v for k, v in scales.items()}, "tangential_sd": tang,
              "stick_markers": ",".join(layout.names[i] for i in np.flatnonzero(extra)),
              "stick_lengths": ",".join(f"{extra[i]:.4f}" for i in np.flatnonzero(extra))}
    return Subject(skel, offs, params)


def reference_subject(layout: Layout, height: Optional[float] = None) -> Subject:
    skel = make_skeleton(height or layout.reference_height)
    return Subject(skel, place_markers(layout, skel), {"height": skel.height})


# ---------------------------------------------------------------- noise model
