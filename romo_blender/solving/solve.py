"""Solving labelled markers into a skeleton and its motion (RoMo hybrid solving).

Pipeline of :func:`solve_capture`: gap filling (gap_fill.py) -> per-part normalisation
(body: root-relative, yaw-aligned by the pelvis markers; each hand: in its wrist frame
from the wrist markers) -> solver networks (ONNX, onnxruntime) estimating global joint
and end-site positions, twist angles as [cos, sin] and per-frame bone offsets -> bone
offsets averaged over the take -> hybrid IK (hybrid_ik.py).

Parts (``part_specs``): ``body`` (all body-part markers; 22 body joints, both middle1
joints and the toe tips / head top end sites), ``left_hand`` / ``right_hand`` (the hand's
markers plus the body markers on its wrist; wrist, 15 finger joints and 5 finger tips),
only for layouts with hand markers. Without hand models the fingers stay at rest and the
wrist follows the body network's middle1 estimate.

The normalisation functions here are the single definition used by training too.
"""

import copy
import json
import os
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from ..blas import single_thread_blas
from ..body.layouts import Layout, load_layout
from ..body.rotations import angle_deg, continuous_quaternions, kabsch, matrix_to_quaternion, quaternion_to_matrix
from ..body.skeleton import (BODY_JOINTS, FINGER_JOINTS, JOINT_DOF, JOINT_INDEX, JOINT_NAMES, LEFT_HAND, N_BODY, N_JOINTS, RIGHT_HAND,
                             Skeleton, distal_couplings, forward_kinematics, make_skeleton)
from ..body.subject import reference_subject
from ..constants import MODEL_DIR, REFERENCE_RATE
from ..errors import RomoError
from ..io.capture import Capture
from ..onnx_sessions import run as run_network, session as open_session
from .flip_repair import find_spikes, limit_turns, repair_spikes, unobserved_joints
from .gap_fill import FillReport, capture_markers, fill_markers, runs_of_missing
from .hybrid_ik import skeleton_from_offsets, solve_ik
from .params import SolveParams

END_NAMES = make_skeleton().end_names  # skeleton end-site order
MIN_BODY_MARKERS = 6  # fewer visible body markers: the frame holds its nearest solvable neighbour
# Marker refinement after the hybrid IK (0: the paper's solve alone): iterations of the body
# pass, then of the fingers' pass. eval solve (2 x 480 frames): body 4 -> 12 iterations took
# MPJRE 3.27 -> 2.76 deg and MPJPE 0.477 -> 0.458 cm (16: 2.71, 24: 2.69); the fingers are
# best at 4 (8 cost 0.03 cm).
REFINE_ITERS = 12
REFINE_FINGER_ITERS = 4
REFINE_REFRESH = (3, 2)  # their systems rebuilt every this many iterations, chord steps between (chosen on
# validation seeds 810000-810009 + 6 acrobatic: body MPJRE 2.5430 -> 2.5436 deg, flip frames 16 -> 17)
REFINE_JOINT_WEIGHT = 0.5  # weight of the network joints against the markers while refining
MARKER_MM = 0.001  # a marker row's residual of 1 mm (the refinement's rows are in metres, weight 1)
# A finger's end joint this many degrees off DIP_PIP_RATIO of its middle joint's flexion weighs
# as 1 mm of marker residual in the refinement (docs/rules/2026-12-24_distal_coupling.txt:
# validation hand MPJRE 3.697 -> 3.480 deg; the refinement's damping makes weaker pulls inert).
DISTAL_SD_DEG = 0.5
WRIST_FROM_HAND = 1.0  # weight of the hand network's wrist estimate against the body network's
# A hand network frames its cloud on its wrist markers, and a layout with two of them there
# needs a finger marker for the third: a take whose hand shows fewer than HAND_MIN_MARKERS of
# its own markers in all but HAND_MIN_SHARE of its frames (a body-only capture of a layout
# with hands) gets its hand from the body network instead (the wrist's twist and knuckle, the
# fingers at rest). Generated production takes without their finger markers: wrist 57-94 deg
# off and 230-335 flip frames in 480 through the hand network.
HAND_MIN_MARKERS = 3
HAND_MIN_SHARE = 0.05
OUTLIER_PASSES = 2
# Solving with a subject (io.subject_file, from solving.calibration): bone lengths and marker
# offsets known, so the refinement fits the poses to them harder, the network joints a start
# and a weaker prior. Seeds 2000-2001 (eval solve --calibrate, the true calibration): 12 / 4
# iterations at 0.5 -> 30 / 12 at 0.2: body MPJRE 1.28 -> 0.99 deg, 0.3: 1.01, 0.5: 1.11; CMU
# 85_02 calibrated from itself: 0.2 made 2 flip frames (the right hip at the landing), 0.3 one,
# 0.4 none (residual 0.48 cm against 0.62 per take); with the final calibration 0.4 turned the
# right wrist (one marker on the hand) over at frame 588 and the right hip 26 deg in a frame
# at 582: spikes of the refinement are repaired as those of the IK are (repair_refined), and
# 0.5 keeps the hip (residual 0.52 cm, no flip frames).
# exact steps (refresh 1): chord steps made HDM05 mm's subject solve 3 flip frames against 2
SUBJECT_REFINEMENT = dict(refine_iters=30, finger_iters=12, joint_weight=0.5, repair_refined=True, refresh=(1, 1))
OUTLIER_MARGIN_S = 0.25  # frames re-solved around an outlier, each side (the flip repair's window)
NORMALISATION = {
    "body": "markers minus t, rotated by Ryaw^T, where (Ryaw, t) is the weighted 2-D Procrustes (yaw "
            "about +Z) plus 3-D translation of the visible pelvis markers onto the reference "
            "subject's rest pose (other body markers weigh 1e-3 as a fallback); missing markers 0",
    "body_rigid": "as hand, with the pelvis markers (body_frame rigid)",
    "hand": "markers in the wrist frame: (R, t) Kabsch of the visible markers on the wrist joint "
            "onto the reference rest pose (other hand markers weigh 1e-3); x' = R^T (x - t)",
}


def model_path(layout_name: str, model_dir=None):
    """(onnx, card) of the layout's solver: ``model_dir`` a folder, or folders searched in order
    (a placement variant's first, solver_choice), the last one's path where none holds it."""
    dirs = [model_dir or MODEL_DIR] if model_dir is None or isinstance(model_dir, str) else list(model_dir)
    bases = [os.path.join(d, f"solve_{layout_name}") for d in dirs]
    base = next((b for b in bases if os.path.isfile(b + ".onnx")), bases[-1])
    return base + ".onnx", base + ".json"


# ---------------------------------------------------------------- parts


@dataclass
class PartSpec:
    name: str
    markers: np.ndarray  # layout indices of the input markers
    frame_markers: np.ndarray  # positions in ``markers`` that define the frame
    points: List[str]  # output points: joint or end-site names
    twist_joints: np.ndarray  # joint indices with a predicted twist
    offset_joints: np.ndarray  # joint indices with predicted bone offsets
    rest: np.ndarray  # [len(markers), 3] rest positions on the reference subject
    frame: str = "rigid"  # "yaw" (heading only, about +Z) or "rigid" (full Kabsch rotation)

    @property
    def n_in(self):
        return len(self.markers)


def _rest_markers(layout: Layout) -> np.ndarray:
    sub = reference_subject(layout)
    return sub.skeleton.rest_positions()[layout.joints] + sub.marker_offsets


BODY_FRAMES = ("yaw", "rigid")


def part_specs(layout, body_frame: str = "yaw") -> Dict[str, PartSpec]:
    """The parts a layout's solver has. ``body_frame``: "yaw" turns the body by its heading
    only; "rigid" into the pelvis markers' full frame (invariant to lying, flips, handstands)."""
    if body_frame not in BODY_FRAMES:
        raise RomoError(f"unknown body frame {body_frame!r} (one of {', '.join(BODY_FRAMES)})")
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    rest = _rest_markers(layout)
    joints = np.asarray(layout.joints)
    body = layout.part_markers("body")
    pelvis = np.flatnonzero(joints[body] == 0)
    specs = {"body": PartSpec(
        "body", body, pelvis,
        BODY_JOINTS + ["left_middle1", "right_middle1", "left_toe_tip", "right_toe_tip", "head_top"],
        # no twist for the root (its heading is normalised away) nor spine3 (Kabsch of 3 children)
        np.array([j for j in range(N_BODY) if j not in (0, 9)]), np.arange(N_JOINTS), rest[body], body_frame)}
    for side, hand in (("left", LEFT_HAND), ("right", RIGHT_HAND)):
        own = layout.part_markers(f"{side}_hand")
        if len(own) == 0:
            continue
        wrist = JOINT_INDEX[f"{side}_wrist"]
        on_wrist = [int(m) for m in body if joints[m] == wrist]
        idx = np.array(on_wrist + list(own))
        fm = np.flatnonzero(joints[idx] == wrist)
        if len(fm) < 3:  # fewer than 3 wrist markers: the knuckle-most markers help
            fm = np.arange(min(3, len(idx)))
        tips = [f"{side}_{f}_tip" for f in ("index", "middle", "pinky", "ring", "thumb")]
        specs[f"{side}_hand"] = PartSpec(
            f"{side}_hand", idx, fm, [f"{side}_wrist"] + [JOINT_NAMES[j] for j in hand] + tips,
            np.array(hand), np.array(hand), rest[idx])
    return specs


def _centroids(x, vis, spec):
    """Frame weights (frame markers 1, other visible ones 1e-3 as a fallback), markers with
    the missing zeroed, and the weighted centroids of the observed and rest markers."""
    w = vis.astype(np.float64) * 1e-3
    w[:, spec.frame_markers] = vis[:, spec.frame_markers] * 1.0
    sw = np.maximum(w.sum(1, keepdims=True), 1e-12)
    xs = np.where(vis[..., None], x, 0.0)
    return w, xs, (w[..., None] * xs).sum(1) / sw, (w[..., None] * spec.rest[None]).sum(1) / sw


def body_frame(x: np.ndarray, vis: np.ndarray, spec: PartSpec):
    """(R [N, 3, 3] yaw about +Z, t [N, 3]) with x ~ R @ rest + t on the weighted markers."""
    w, xs, cx, cr = _centroids(x, vis, spec)
    a = spec.rest[None] - cr[:, None]
    b = xs - cx[:, None]
    # yaw maximising sum w (R a) . b over the horizontal components
    s = (w * (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])).sum(1)
    c = (w * (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1])).sum(1)
    yaw = np.arctan2(s, c)
    R = np.zeros((len(x), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw), 1
    t = cx - np.einsum("nij,nj->ni", R, cr)
    return R, t


def hand_frame(x: np.ndarray, vis: np.ndarray, spec: PartSpec):
    """(R [N, 3, 3], t [N, 3]) rigid Kabsch of the frame markers (a hand's wrist markers, or
    the pelvis markers of a "rigid" body frame) onto the rest pose."""
    w, xs, cx, cr = _centroids(x, vis, spec)
    R = kabsch(spec.rest[None] - cr[:, None], xs - cx[:, None], w)
    return R, cx - np.einsum("nij,nj->ni", R, cr)


def part_frame(x, vis, spec):
    return body_frame(x, vis, spec) if spec.frame == "yaw" else hand_frame(x, vis, spec)


def normalise(markers: np.ndarray, visible: np.ndarray, spec: PartSpec):
    """Network input of a part from layout-order markers [N, M, 3] and visibility [N, M]:
    (x float32 [N, K, 3] in the part frame, 0 where missing; vis float32 [N, K]; R; t)."""
    x = np.asarray(markers, dtype=np.float64)[:, spec.markers]
    vis = np.asarray(visible, bool)[:, spec.markers] & np.isfinite(x).all(-1)
    R, t = part_frame(x, vis, spec)
    xl = np.einsum("nji,nkj->nki", R, np.where(vis[..., None], x, 0.0) - t[:, None])
    xl = np.where(vis[..., None], xl, 0.0)
    return xl.astype(np.float32), vis.astype(np.float32), R, t


def to_world(points_local: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nkj->nki", R, points_local) + t[:, None]


def to_local(points_world: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.einsum("nji,nkj->nki", R, points_world - t[:, None])


# ---------------------------------------------------------------- inference


@dataclass
class SolveResult:
    """A solved take. Quaternions are (w, x, y, z), sign-continuous over time; rotations are
    local to the parent (root: global) in rest frames equal to the world frame (Z up)."""

    root_translation: np.ndarray  # [T, 3] metres, world position of the pelvis joint
    rotations: np.ndarray  # [T, J, 4] local quaternions (w, x, y, z)
    skeleton: Skeleton  # the take's skeleton: constant offsets [J, 3], names, parents, end sites
    joint_positions: np.ndarray  # [T, J, 3] FK of the solve
    frame_rate: float
    local_rot: np.ndarray = None  # [T, J, 3, 3] the same rotations as matrices
    global_rot: np.ndarray = None  # [T, J, 3, 3]
    estimated_joints: np.ndarray = None  # [T, J, 3] network joint estimates (world), NaN: none
    markers: np.ndarray = None  # [T, M, 3] filled input markers (layout order)
    filled: np.ndarray = None  # [T, M] bool
    measured: np.ndarray = None  # [T, M] bool
    outliers: np.ndarray = None  # [T, M] bool: labelled samples the solve left out (outlier_distance)
    marker_offsets: np.ndarray = None  # [M, 3] the subject's marker offsets it fitted (None: per take)
    metrics: dict = field(default_factory=dict)  # numbers, and "hands_from_body" (part names)

    @property
    def offsets(self) -> np.ndarray:
        return self.skeleton.offsets

    @property
    def n_frames(self) -> int:
        return self.rotations.shape[0]


class SolverModel:
    """The ONNX solver of one layout (inputs/outputs named by part, see the model card)."""

    def __init__(self, layout, model_dir: Optional[str] = None):
        self.layout = load_layout(layout) if not isinstance(layout, Layout) else layout
        onnx_path, card_path = model_path(self.layout.name, model_dir)
        if not os.path.isfile(onnx_path):
            raise RomoError(f"no solver model for layout {self.layout.name!r} ({onnx_path}); "
                            f"train one: python -m romo_blender train solve --layout {self.layout.name}")
        self.path = onnx_path
        self.session = open_session(onnx_path)  # run as onnx_sessions.current() says
        self.card = json.load(open(card_path)) if os.path.isfile(card_path) else {}
        self.specs = part_specs(self.layout, self.card.get("body_frame", "yaw"))
        names = {i.name for i in self.session.get_inputs()}
        self.parts = [p for p in self.specs if f"{p}_x" in names]

    def predict(self, markers, visible, chunk: int = 4096):
        """Per part: dict(points world [T, K, 3], twist [T, Jt] radians, offsets [T, Jo, 3])."""
        T = len(markers)
        out = {p: {"points": [], "twist": [], "offsets": []} for p in self.parts}
        for a in range(0, T, chunk):
            feeds, frames = {}, {}
            for p in self.parts:
                x, v, R, t = normalise(markers[a:a + chunk], visible[a:a + chunk], self.specs[p])
                feeds[f"{p}_x"], feeds[f"{p}_vis"] = x, v
                frames[p] = (R, t)
            names = [o.name for o in self.session.get_outputs()]
            res = dict(zip(names, run_network(self.path, feeds)))
            for p in self.parts:
                R, t = frames[p]
                out[p]["points"].append(to_world(res[f"{p}_points"].astype(np.float64), R, t))
                cs = res[f"{p}_twist"].astype(np.float64)
                out[p]["twist"].append(np.arctan2(cs[..., 1], cs[..., 0]))
                out[p]["offsets"].append(res[f"{p}_offsets"].astype(np.float64))
        return {p: {k: np.concatenate(v) for k, v in d.items()} for p, d in out.items()}


def markerless_hands(visible: np.ndarray, layout: Layout, parts) -> List[str]:
    """The hand parts whose own markers (the fingers', not the body's wrist markers) a take
    barely shows: fewer than HAND_MIN_MARKERS in all but HAND_MIN_SHARE of its frames."""
    vis = np.asarray(visible, bool)
    return [p for p in parts if p != "body" and len(vis) and
            np.mean(vis[:, layout.part_markers(p)].sum(1) >= HAND_MIN_MARKERS) < HAND_MIN_SHARE]


def hands_note(res: "SolveResult") -> str:
    """The report line for hands solved without their finger markers (markerless_hands), or ""."""
    sides = [p.split("_")[0] for p in (res.metrics or {}).get("hands_from_body", [])]
    return (f"no finger markers on the {' and '.join(sides)} hand{'s' if len(sides) > 1 else ''}: the wrist "
            f"follows the body's markers, the fingers stay at rest") if sides else ""


def combine_parts(pred: Dict[str, dict], specs: Dict[str, PartSpec], T: int):
    """Network outputs of all parts -> (joints [T, J, 3], end sites [T, E, 3], twist [T, J],
    per-frame offsets [T, J, 3], active [J] joints with an estimate)."""
    ref = make_skeleton()
    J = np.zeros((T, N_JOINTS, 3))
    E = np.full((T, len(END_NAMES), 3), np.nan)
    tw = np.zeros((T, N_JOINTS))
    off = np.broadcast_to(ref.offsets, (T, N_JOINTS, 3)).copy()
    active = np.zeros(N_JOINTS, dtype=bool)
    for p in ["body"] + [q for q in pred if q != "body"]:  # hands override the body's hand estimates
        if p not in pred:
            continue
        s, d = specs[p], pred[p]
        for k, name in enumerate(s.points):
            if name in JOINT_INDEX:
                j = JOINT_INDEX[name]
                if p != "body" and name.endswith("_wrist"):
                    # the hand network sees the wrist markers in its own frame: more precise
                    J[:, j] = (1 - WRIST_FROM_HAND) * J[:, j] + WRIST_FROM_HAND * d["points"][:, k]
                    continue
                J[:, j] = d["points"][:, k]
                active[j] = True
            else:
                E[:, END_NAMES.index(name)] = d["points"][:, k]
        tw[:, s.twist_joints] = d["twist"]
        off[:, s.offset_joints] = d["offsets"]
    return J, E, tw, off, active


def nearest_true(ok: np.ndarray) -> np.ndarray:
    """For each index of a 1-D bool array, the nearest index where it is True (ties: earlier)."""
    good = np.flatnonzero(ok)
    t = np.arange(len(ok))
    k = np.clip(np.searchsorted(good, t), 1, max(len(good) - 1, 1))
    left, right = good[np.minimum(k - 1, len(good) - 1)], good[np.minimum(k, len(good) - 1)]
    return np.where(np.abs(t - left) <= np.abs(right - t), left, right)


def smooth_time(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 (frames), edges reflected; sigma in frames (0 = off)."""
    if sigma <= 0 or len(x) < 2:
        return x
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([x[r:0:-1], x, x[-2:-r - 2:-1]]) if len(x) > r + 1 else np.pad(
        x, [(r, r)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    out = np.zeros_like(x, dtype=np.float64)
    for i, w in enumerate(k):
        out += w * pad[i:i + len(x)]
    return out


def solve_markers(markers: np.ndarray, visible: np.ndarray, layout, model: Optional[SolverModel] = None,
                  fk_correction: bool = True, model_dir: Optional[str] = None, frame_rate: float = REFERENCE_RATE,
                  offsets: Optional[np.ndarray] = None, smooth: float = 0.0,
                  rebase_hands: bool = True, refine_iters: int = REFINE_ITERS, limits: bool = False,
                  measured: Optional[np.ndarray] = None, progress=None,
                  repair_flips: bool = True, marker_offsets: Optional[np.ndarray] = None,
                  finger_hinges: bool = False, joint_weight: float = REFINE_JOINT_WEIGHT,
                  finger_iters: Optional[int] = None, repair_refined: bool = False,
                  refresh=REFINE_REFRESH, finger_limits: bool = True,
                  distal_sd_deg: Optional[float] = DISTAL_SD_DEG) -> SolveResult:
    """Solve layout-order markers [T, M, 3] (filled; ``visible`` [T, M] what the networks may
    use). ``offsets`` [J, 3] replaces the estimated skeleton (e.g. a calibrated subject).
    ``smooth``: Gaussian sigma in frames at 120 Hz (scaled with the rate) applied to the
    per-frame network estimates over time before IK (0 = per-frame, as the paper).
    ``refine_iters``: Gauss-Newton iterations after the hybrid IK on the ``measured``
    markers (default ``visible``) at per-take calibrated offsets, with the network joints
    as a prior (0 = the paper's hybrid solve alone). ``repair_flips``: short rotation
    spikes of the per-frame solve are replaced by slerps of their sound neighbours before
    the refinement (flip_repair; the count is ``metrics["repaired_frames"]``), and joints
    with no marker on or below them turn no faster than joints do (``limit_turns``).
    ``marker_offsets`` [M, 3]: calibrated marker offsets for the refinement (default:
    calibrated on these frames). ``finger_hinges``: joints turn only about their anatomical
    axes (skeleton.JOINT_DOF: finger hinges, knuckles without a turn about the bone) in
    the IK and the refinement (off by default: on takes through the labeller the hinges
    jump more in noisy hand sections, see the README's solving section). ``refresh`` (body,
    fingers): the refinement rebuilds its systems every this many iterations, chord steps
    between (baseline.fit_chunk; (1, 1): every step exact, as the subject refinement takes them).
    ``finger_limits``: the refinement keeps the four fingers' joints in the skeleton's limit
    boxes (skeleton.FINGER_JOINTS): no finger bent backwards or sideways.
    ``distal_sd_deg``: the refinement pulls each finger's end joint toward DIP_PIP_RATIO of
    its middle joint's flexion, this many degrees off weighing as 1 mm of marker residual
    (None: no pull).
    ``progress(done, total)`` is called between the stages (networks, IK, refinement),
    where a cancel can stop the solve."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    progress = progress or (lambda done, total: None)
    model = model or SolverModel(layout, model_dir)
    t0 = time.perf_counter()
    T = len(markers)
    pred = model.predict(markers, visible)
    from_body = markerless_hands(visible, layout, list(pred))
    for p in from_body:
        del pred[p]
    t_net = time.perf_counter() - t0
    progress(2, 4)
    Jest, E, tw, off_t, active = combine_parts(pred, model.specs, T)
    # frames with almost no body markers hold the nearest solvable frame's estimates
    ok = np.asarray(visible, bool)[:, model.specs["body"].markers].sum(1) >= MIN_BODY_MARKERS
    if ok.any() and not ok.all():
        near = nearest_true(ok)
        Jest, E, tw = Jest[near], E[near], tw[near]
        off_t = off_t[ok]  # only solvable frames vote for the skeleton
    if smooth > 0:  # per-frame estimates are independent: their noise averages out over time
        sig = smooth * frame_rate / REFERENCE_RATE
        Jest, E = smooth_time(Jest, sig), smooth_time(E, sig)
        tw = np.arctan2(smooth_time(np.sin(tw), sig), smooth_time(np.cos(tw), sig))
    skel = skeleton_from_offsets(off_t if offsets is None else offsets)
    dof = JOINT_DOF if finger_hinges else None
    missing_end = ~np.isfinite(E).all(-1).all(0)
    E = np.where(np.isfinite(E), E, 0.0)
    with single_thread_blas():
        # hands are estimated in their wrist frames: FK-correct within the hand only
        rebase = [JOINT_INDEX[f"{p.split('_')[0]}_wrist"] for p in pred if p.endswith("_hand")] if rebase_hands else []
        ik = solve_ik(Jest, skel, tw, E, fk_correction=fk_correction, active=active, active_ends=~missing_end,
                      rebase=rebase, limits=limits, dof=dof)
    Jest = np.where(active[None, :, None], Jest, np.nan)  # joints without an estimate
    root, L, G, Pj = ik.root_pos, ik.local_rot, ik.global_rot, ik.joint_pos
    spikes = np.zeros((T, 1), bool)
    if repair_flips:
        q_ik = matrix_to_quaternion(L)
        spikes = find_spikes(q_ik, frame_rate)
        if spikes.any():
            L = quaternion_to_matrix(repair_spikes(q_ik, spikes))
            G, Pj = forward_kinematics(L, skel.offsets, root, skel.parents)
    progress(3, 4)
    t_ref = time.perf_counter()
    if refine_iters > 0:
        from .baseline import refine
        X = np.asarray(markers, dtype=np.float64)
        meas = np.asarray(visible if measured is None else measured, bool) & np.isfinite(X).all(-1)
        draft = SolveResult(root, None, skel, Pj, frame_rate, L, G)
        mo = calibrate_marker_offsets(draft, layout, X, meas) if marker_offsets is None else marker_offsets
        root, L = refine(X, meas, layout, skel, root, L, mo, Jest, joint_weight, refine_iters,
                         finger_iters=min(refine_iters, REFINE_FINGER_ITERS) if finger_iters is None else finger_iters,
                         dof=dof, refresh=refresh, limited=FINGER_JOINTS if finger_limits else None,
                         couplings=distal_couplings(weight=MARKER_MM / np.radians(distal_sd_deg)) if distal_sd_deg else ())
        G, Pj = forward_kinematics(L, skel.offsets, root, skel.parents)
    q = continuous_quaternions(matrix_to_quaternion(L))
    if repair_flips and repair_refined and refine_iters > 0:
        late = find_spikes(q, frame_rate)
        if late.any():
            q = continuous_quaternions(repair_spikes(q, late))
            L = quaternion_to_matrix(q)
            G, Pj = forward_kinematics(L, skel.offsets, root, skel.parents)
            spikes = spikes | late.any(1, keepdims=True)
    unseen = unobserved_joints(skel.parents, layout.joints)
    if repair_flips and unseen.any():  # guesses no marker checks: no faster than joints turn
        q_lim = limit_turns(q, unseen, frame_rate)
        if not np.allclose(q_lim, q):
            q = continuous_quaternions(q_lim)
            L = quaternion_to_matrix(q)
            G, Pj = forward_kinematics(L, skel.offsets, root, skel.parents)
    progress(4, 4)
    now = time.perf_counter()
    metrics = {"frames": T, "held_frames": int((~ok).sum()), "repaired_frames": int(spikes.any(1).sum()),
               "network_s": t_net, "refine_s": now - t_ref, "hands_from_body": from_body,
               "total_s": now - t0, "frames_per_s": T / max(now - t0, 1e-9)}
    return SolveResult(root, q, skel, Pj, frame_rate, L, G, Jest, metrics=metrics)


def subject_options(subject, layout) -> dict:
    """solve_markers options of a solve with a calibrated subject (io.subject_file.SubjectFile):
    its skeleton and marker offsets, and the subject refinement."""
    if subject.layout != layout.name or len(subject.marker_offsets) != layout.n_markers:
        raise RomoError(f"subject {subject.name or subject.path!r} was calibrated with layout {subject.layout!r}, "
                        f"this take is solved with {layout.name!r}", subject.path or None)
    return dict(offsets=subject.offsets, marker_offsets=subject.marker_offsets, **SUBJECT_REFINEMENT)


def solve_capture(capture: Capture, layout, params: Optional[SolveParams] = None,
                  model: Optional[SolverModel] = None, model_dir: Optional[str] = None,
                  smooth: float = 0.0, refine_iters: int = REFINE_ITERS, progress=None,
                  outlier_passes: int = OUTLIER_PASSES, subject=None, placement: str = "auto") -> SolveResult:
    """Solve a labelled capture (labels = the layout's marker names; other columns ignored,
    missing markers are gaps) with ``params`` (default SolveParams()). Gap-filled samples
    feed the networks like measured ones but stay flagged in ``SolveResult.filled``.
    Measured markers more than ``params.outlier_distance`` from the solve's re-created ones
    (mislabels) are dropped, filled like gaps, and their frames solved again, up to
    ``outlier_passes`` times (distance 0: never); ``SolveResult.outliers`` flags them.
    ``progress(done, total)``: see solve_markers. ``subject``: a calibrated performer
    (io.subject_file.SubjectFile): its bone lengths and marker offsets replace the take's
    estimates, the poses are fitted to them (subject_options), and outliers are judged against
    its offsets. Without a ``model``, the solver is the one ``placement`` names (solver_choice:
    "auto" lets the labelling's probe choose between the shipped solver and a placement
    variant's; ``metrics["solver"]`` says which solved)."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    params = params or SolveParams()
    known = subject_options(subject, layout) if subject is not None else {}
    outlier_m = params.outlier_distance
    if not (outlier_m >= 0 and outlier_passes >= 0):
        raise RomoError(f"the outlier distance must be >= 0 metres (0 = off), got {outlier_m}")
    t0 = time.perf_counter()
    X0, F0 = capture_markers(capture, layout)
    measured = np.isfinite(X0).all(-1) & ~F0

    def filled(measured):
        if not params.fill:
            return X0, F0, FillReport()
        X, method, report = fill_markers(np.where(measured[..., None] | F0[..., None], X0, np.nan), layout,
                                         measured=measured, max_fill_gap=params.max_fill_gap)
        return X, F0 | (method > 0), report

    X, F, report = filled(measured)
    if progress is not None:
        progress(1, 4)
    solver = "given"
    if model is None:
        from .solver_choice import solver_for
        model, solver = solver_for(X0, layout, model_dir, placement)
    opts = dict(model=model, fk_correction=params.fk_correction,
                frame_rate=capture.frame_rate, smooth=smooth, refine_iters=refine_iters,
                repair_flips=params.repair_flips, finger_hinges=params.finger_hinges,
                finger_limits=params.finger_limits, distal_sd_deg=DISTAL_SD_DEG if params.finger_coupling else None)
    opts.update({k: v for k, v in known.items() if k not in ("offsets", "marker_offsets")})
    fixed = {k: known[k] for k in ("offsets", "marker_offsets") if k in known}
    res = solve_markers(X, np.isfinite(X).all(-1), layout, measured=measured, progress=progress, **fixed, **opts)
    outliers = np.zeros_like(measured)
    margin = max(1, int(round(OUTLIER_MARGIN_S * capture.frame_rate)))
    for _ in range(outlier_passes if outlier_m > 0 else 0):
        robust = known.get("marker_offsets")
        if robust is None:
            robust = calibrate_marker_offsets(res, layout, X, measured, robust=True)
        resid = marker_residuals(res, layout, robust, markers=X, measured=measured)
        # a mislabel drags the solve and its neighbours' residuals with it: they go too and
        # are filled from the sound ones (dropping only each frame's worst markers per pass
        # left CMU 85_02 with 66 flip frames instead of 27)
        new = np.nan_to_num(resid, nan=0.0) > outlier_m
        if not new.any():
            break
        mo = robust if subject is not None else calibrate_marker_offsets(res, layout, X, measured & ~new)
        outliers |= new
        measured = measured & ~new
        X, F, report = filled(measured)
        around = np.convolve(new.any(1), np.ones(2 * margin + 1), mode="same") > 0
        for a, b in runs_of_missing(around):
            if progress is not None:  # a cancel may stop the passes between re-solves
                progress(4, 4)
            sub = solve_markers(X[a:b], np.isfinite(X[a:b]).all(-1), layout, measured=measured[a:b],
                                offsets=res.skeleton.offsets, marker_offsets=mo, **opts)
            _splice(res, sub, a, b)
            res.metrics["resolved_frames"] = res.metrics.get("resolved_frames", 0) + (b - a)
    res.rotations = continuous_quaternions(res.rotations)
    res.markers, res.filled, res.measured, res.outliers = X, F, measured, outliers
    res.marker_offsets = known.get("marker_offsets")
    res.metrics.update({f"fill_{k}": v for k, v in report.as_dict().items()})
    res.metrics["outlier_samples"] = int(outliers.sum())
    total = time.perf_counter() - t0  # fill and outlier passes included
    res.metrics.update(total_s=total, frames_per_s=res.n_frames / max(total, 1e-9), solver=solver)
    return res


POSE_ARRAYS = ("root_translation", "rotations", "joint_positions", "local_rot", "global_rot", "estimated_joints")


def _splice(res: SolveResult, sub: SolveResult, a: int, b: int, names=POSE_ARRAYS) -> None:
    """Frames a:b of ``res`` replaced by ``sub`` (a solve of just those frames)."""
    for name in names:
        getattr(res, name)[a:b] = getattr(sub, name)


def resolve_frames(res: SolveResult, capture: Capture, layout, frames: np.ndarray, subject,
                   params: Optional[SolveParams] = None, model: Optional[SolverModel] = None,
                   progress=None) -> SolveResult:
    """``res``, a solve on ``subject`` of the take with other labels, with the frames around
    ``frames`` [T] bool (OUTLIER_MARGIN_S each side, as the outlier passes re-solve) solved
    again from ``capture``, stretch by stretch, each as a take of its own on the same subject
    (solve_capture: fill, outlier passes), and spliced in; the rest is kept (the subject's
    skeleton is every stretch's, so the pieces fit). A copy; ``res`` is not changed."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    out = copy.deepcopy(res)
    margin = max(1, int(round(OUTLIER_MARGIN_S * capture.frame_rate)))
    around = np.convolve(np.asarray(frames, bool), np.ones(2 * margin + 1), mode="same") > 0
    runs = runs_of_missing(around)
    model = model or SolverModel(layout)
    for k, (a, b) in enumerate(runs):
        if progress is not None:
            progress(k, len(runs))
        sub = solve_capture(capture.select_frames(a, b), layout, params, model=model, subject=subject)
        _splice(out, sub, a, b, POSE_ARRAYS + ("markers", "filled", "measured", "outliers"))
    out.rotations = continuous_quaternions(out.rotations)
    out.metrics["resolved_frames"] = out.metrics.get("resolved_frames", 0) + int(around.sum())
    return out


# ---------------------------------------------------------------- quality without ground truth


def calibrate_marker_offsets(res: SolveResult, layout, markers=None, measured=None, robust=False) -> np.ndarray:
    """Per-marker offsets [M, 3] in its joint's frame: the mean over measured frames of
    G_j^T (x_m - p_j) (classic solvers' marker calibration); ``robust``: the median, which
    stretches of mislabelled samples do not drag along."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    X = res.markers if markers is None else markers
    meas = res.measured if measured is None else measured
    j = np.asarray(layout.joints)
    G = res.global_rot[:, j]
    local = np.einsum("tmji,tmj->tmi", G, np.where(meas[..., None], X, 0.0) - res.joint_positions[:, j])
    if robust:
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # never-measured markers: NaN -> 0
            return np.nan_to_num(np.nanmedian(np.where(meas[..., None], local, np.nan), axis=0))
    n = np.maximum(meas.sum(0), 1)
    return (local * meas[..., None]).sum(0) / n[:, None]


def marker_residuals(res: SolveResult, layout, offsets=None, markers=None, measured=None) -> np.ndarray:
    """[T, M] distance (m) between each measured marker and the one re-created from the solve
    with ``offsets`` (default: the subject's it solved with, else calibrated on this take);
    NaN where not measured."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    X = res.markers if markers is None else markers
    meas = res.measured if measured is None else measured
    offsets = res.marker_offsets if offsets is None else offsets
    mo = calibrate_marker_offsets(res, layout, X, meas) if offsets is None else offsets
    d = np.linalg.norm(recreated_markers(res, layout, mo) - X, axis=-1)
    return np.where(meas, d, np.nan)


def recreated_markers(res: SolveResult, layout: Layout, marker_offsets: np.ndarray) -> np.ndarray:
    """[T, M, 3] where the solve puts each marker: its joint's position and rotation carrying
    ``marker_offsets`` [M, 3] (in the joints' rest frames)."""
    j = np.asarray(layout.joints)
    return res.joint_positions[:, j] + np.einsum("tmij,mj->tmi", res.global_rot[:, j], marker_offsets)


def flip_frames(res: SolveResult, max_speed: float = 25.0, max_turn_deg: float = 25.0, joints=slice(None)) -> int:
    """Frames where a joint (of ``joints``) moves faster than ``max_speed`` m/s or a local
    rotation turns by more than ``max_turn_deg`` from the previous frame at 120 Hz (scaled by the rate)."""
    if res.n_frames < 2:
        return 0
    dt = 1.0 / res.frame_rate
    v = np.linalg.norm(np.diff(res.joint_positions[:, joints], axis=0), axis=-1) / dt
    q = res.rotations[:, joints]
    turn = angle_deg(q[1:], q[:-1]) * (res.frame_rate / REFERENCE_RATE)
    bad = (v > max_speed).any(1) | (turn > max_turn_deg).any(1)
    return int(bad.sum())
