"""Subject calibration: measure a performer once, from a labelled range-of-motion (ROM) take,
and keep the result as a subject file (io.subject_file) every take of the session solves on.

Steps of :func:`calibrate`:

1. up to ``MAX_FRAMES`` frames spread over the ROM (those with enough body markers) are
   solved as a take of their own (networks, hybrid IK, refinement, mislabels over the
   outlier distance out): the start's poses, skeleton and marker offsets; samples the start
   places further than ``CLEAN_M`` from their marker are left out (swaps of close markers);
2. functional joint centres (solving.functional: SCoRE between two marker clusters, sphere
   fits of one segment's markers about its neighbour's cluster) replace the start's bone
   lengths where the clusters show them (hips, knees, shoulders, elbows);
3. bone lengths (each along its rest direction), marker offsets in their joints' frames and
   every frame's pose are fitted together (solving.joint_fit): the body first, then each arm
   with its hand (parts_to_fit). Priors: the marker offsets toward the layout's on a person
   of this height (``OFFSET_SD``; for a ROM the placement probe gives to another lab's
   placement, the limb and hand markers' turn about their bones is left free, as that lab
   turns them), no marker inside its bone or far off the skin, bone lengths toward the start
   (``LENGTH_SD``), the networks' joints (``JOINT_SD``), a
   finger's end joint following its middle one (``DIP_PIP_RATIO``), and functional axes:
   joints that turn about one or two axes are held near their rest axes (``AXIS_SD_DEG``),
   which decides each segment's turn about its bone, with each upper arm's turn about its
   bone held at 0 where the ROM's opening and closing T-pose shows the arm held out
   (tpose_weights: the elbow's axes leave an arm turned both ways about its bones free), and
   that hand's fingers and thumb held straight there (a finger segment's rest turn trades
   with its one marker's offset), and rotations no marker separates (spine1 from spine2, the
   neck from the head) are shared out evenly; after each block's fit, each segment's turn
   about its bone, which no marker sees, is set where those priors want it
   (joint_fit.settle_twists: the fit creeps along those directions);
4. what the ROM lacks: a joint that never moved through ``MIN_RANGE_DEG`` is named with the
   range it covered, a marker never seen keeps the layout's offset, and one seen in under
   ``MIN_SEEN_SHARE`` of the frames is named (``warnings``).

Missing markers are left out of the fit frame by frame (nothing is filled); a marker far
from where the fit puts it weighs less the further it is (Huber).
"""

import time
import warnings
from typing import Optional

import numpy as np

from ..body.layouts import Layout, load_layout
from ..body.rotations import matrix_to_rotvec
from ..body.skeleton import (JOINT_DOF, JOINT_NAMES, LEFT_HAND, N_BODY, RIGHT_HAND, attach, bone_axes,
                             distal_couplings, forward_kinematics, make_skeleton, mirror_name)
from ..body.subject import place_markers, turned_markers
from ..errors import RomoError
from ..io.capture import Capture
from ..io.subject_file import SubjectFile
from .functional import bone_lengths, functional_centres
from .gap_fill import capture_markers
from .joint_fit import FitProblem, fit, settle_twists, with_joint_targets
from .params import MAX_FILL_GAP, SolveParams
from .solve import MIN_BODY_MARKERS, SolverModel, calibrate_marker_offsets, marker_residuals, solve_capture
from .solver_choice import choice_name, solver_folders, solver_for

MAX_FRAMES = 400  # frames of the ROM fitted: 30 s at 120 Hz is every 9th (13 Hz)
MIN_SECONDS = 2.0
MIN_FRAMES = 60
MARKER_SD = 0.001  # m: a measured marker's weight (0.4 mm noise, skin, shifts)
OFFSET_SD = {"body": 0.015, "hand": 0.004}  # m: marker placement varies by 1-2 cm (hands: mm)
LENGTH_SD = {"body": 0.03, "hand": 0.002}  # m: pull toward the start (decides what markers cannot; the
# networks' finger lengths start within 1-2 mm, and one marker per phalanx shows little more)
# a finger's end joint (DIP) follows its middle one (PIP) at about 2/3 of its flexion
# (skeleton.DIP_PIP_RATIO): without it the fit's four free finger axes absorbed the two
# markers and moved each knuckle 9 mm along the finger
DIP_PIP_SD_DEG = 8.0
# the networks' joints, a weak pull (sd): each segment's frame stays where the networks put it
# on average where markers leave it free (a few mislabelled hand samples from the labeller
# turned a hand's frame by 20 deg without it)
JOINT_SD = 0.02
# a sample the start's skeleton places further than this from its marker is left out: a swap
# with a neighbour (the labeller held RIHAND and RTHM3, 1.9 cm apart, swapped for 2.5 s of a
# 10 s ROM: hand markers 6.9 mm off with 2 cm here, 2.0 mm with 1.2 cm, 1.9 mm from true labels)
CLEAN_M = 0.012
BODY_ITERS = 12
HAND_ITERS = 16
# sd (deg) per rest axis (X, Y, Z) pulling a left joint's rotation-vector components to 0
# (mirrored for the right); None or absent: free. Functional axes: a knee flexes about X, an
# elbow flexes (Z) and turns the forearm (X) but does not bend sideways (Y), a wrist and a
# collar do not roll about their bones (X); these decide each limb segment's turn about its
# bone; a collar's lift and push (Y, Z) stay small (one marker: its shoulder's centre alone
# left it 1-2 deg off, 0.1-0.5 with 4 deg here). Shared out evenly: what no marker separates
# (spine1 from spine2 and spine3, the neck from the head). The ankle weakly: one toe marker
# leaves the foot's turn about the vertical to the frames where the foot is at rest.
# A toe (one marker, a hinge in the fit) flexes little in a ROM: without a pull toward its rest
# its flexion and its marker's offset traded freely, and validation subjects 8100-8101 came out
# with a toe 12 deg off in every take (5, 10, 20 deg on 8100-8103: body MPJRE 1.94 (two subjects),
# 1.95, 1.93). A prior on every axis of every joint (30 deg) biased the rest: a wrist held
# 5 deg flexed on average pitched the hand's frame by 4 deg and twisted the forearm's by 2.
AXIS_SD_DEG = {"left_knee": (None, 1.5, 5), "left_elbow": (None, 1.5, None), "left_wrist": (2, None, None),
               "left_collar": (2, 4, 4), "left_ankle": (30, 30, 30), "left_foot": (20, None, None),
               "spine1": (15, 15, 15), "spine2": (15, 15, 15), "spine3": (15, 15, 15),
               "neck": (15, 15, 15), "head": (15, 15, 15)}
# The T-pose a ROM starts and ends in holds each upper arm untwisted (palms down: the segment
# frames' zero, as studio calibrations define it). Nothing else decides an arm's turn about its
# bones: the elbow's prior (no sideways bend, the forearm's turn free) keeps a rotation vector
# with no Y component so when the upper arm turns one way about its bone and the forearm and
# hand the other, each segment's markers turned back, and the markers' placement prior is
# weak against it. Diagnosis subjects 8844-8850 came out with an arm turned 3-7 deg each way
# (body MPJRE of their takes: elbow 5.4 deg against 0.8 from the true calibration). In the
# first and last TPOSE_S of the ROM, frames where the start shows that arm held out straight
# (shoulder and elbow within TPOSE_MAX_DEG of the rest pose) pull the shoulder's turn about
# its bone toward 0; a ROM that starts otherwise (an A-pose, a performance) gets no such pull.
# The same T-pose holds the hand flat (fingers and thumb straight, as the rest pose has them):
# it decides each finger segment's rest turn, which its one marker (none on the knuckle's
# segment, two markers on the thumb's three) trades with that marker's offset.
TPOSE_S = 1.0
TPOSE_MAX_DEG = 30.0
TPOSE_TWIST_SD_DEG = 2.0
TPOSE_FINGER_SD_DEG = 3.0
MIN_TPOSE_FRAMES = 3
# a marker labelled in fewer of the ROM's frames is named: its offset rests on few samples, and
# a label missing that often is more likely wrong where it is there (validation subject 8853:
# the labeller left the true ROHAND, on a 1 cm stick, unlabelled in every frame and gave its label
# to other points in 11 % of them; generated ROMs show every marker in >= 83 %)
MIN_SEEN_SHARE = 0.25
# least range (deg, the widest rotation-vector axis, 0.5th-99.5th percentile) a ROM should
# move each joint through; less is named in the warnings
MIN_RANGE_DEG = {"left_hip": 40, "left_knee": 60, "left_ankle": 20, "left_foot": 15, "spine1": 10,
                 "spine2": 10, "spine3": 10, "neck": 20, "head": 20, "left_collar": 8, "left_shoulder": 60,
                 "left_elbow": 60, "left_wrist": 40, "finger1": 40, "finger2": 40, "finger3": 25,
                 "left_thumb1": 20, "left_thumb2": 20, "left_thumb3": 25}


def fit_dof() -> np.ndarray:
    """[J, 3] the axes each joint turns about in the fit: skeleton.JOINT_DOF, and the toes as
    hinges (one marker on a toe cannot hold three axes: they absorbed its noise and turned
    the foot's markers by centimetres)."""
    dof = JOINT_DOF.copy()
    for side in ("left", "right"):
        dof[JOINT_NAMES.index(f"{side}_foot")] = (True, False, False)
    return dof


def hand_couplings(part: str) -> tuple:
    """joint_fit couplings of one hand's fingers: DIP flexion (Y) ~ DIP_PIP_RATIO x PIP's."""
    return distal_couplings((part.split("_")[0],), 1.0 / np.radians(DIP_PIP_SD_DEG))


def _left_key(name: str) -> str:
    left = name.replace("right_", "left_")
    if left[5:-1] in ("index", "middle", "ring", "pinky"):
        return f"finger{left[-1]}"
    return left


def axis_weights() -> np.ndarray:
    """[J, 3] weights (1 / sd in radians, 0 = none) of the rotation priors (AXIS_SD_DEG)."""
    w = np.zeros((len(JOINT_NAMES), 3))
    for j, name in enumerate(JOINT_NAMES):
        sd = AXIS_SD_DEG.get(name) or AXIS_SD_DEG.get(mirror_name(name)) or (None, None, None)
        w[j] = [0.0 if s is None else 1.0 / np.radians(s) for s in sd]
    return w


def tpose_weights(L: np.ndarray, times: np.ndarray, duration: float) -> tuple:
    """([F, J, 3] rotation-prior weights: axis_weights() on every frame, plus the T-pose's pull on
    each shoulder's turn about its bone and on that hand's fingers (TPOSE_*) on the frames that
    show it; [sides found]).
    ``L`` [F, J, 3, 3]: the start's local rotations; ``times`` [F] s from the ROM's start."""
    w = np.repeat(axis_weights()[None], len(L), axis=0)
    ends = (times < TPOSE_S) | (times > duration - TPOSE_S)
    cos_limit = np.cos(np.radians(TPOSE_MAX_DEG))
    axes = bone_axes(make_skeleton())
    found = []
    for side in ("left", "right"):
        s, e = JOINT_NAMES.index(f"{side}_shoulder"), JOINT_NAMES.index(f"{side}_elbow")
        # the swing of each bone away from its rest direction (its turn about itself, which the
        # start gets worst, does not count): the upper arm out to the side, the elbow straight
        held = ends & ((L[:, s] @ axes[s]) @ axes[s] > cos_limit) & ((L[:, e] @ axes[e]) @ axes[e] > cos_limit)
        if held.sum() >= MIN_TPOSE_FRAMES:
            w[held, s, 0] = 1.0 / np.radians(TPOSE_TWIST_SD_DEG)
            fingers = np.asarray(LEFT_HAND if side == "left" else RIGHT_HAND)
            w[np.ix_(held, fingers)] = np.maximum(w[np.ix_(held, fingers)], 1.0 / np.radians(TPOSE_FINGER_SD_DEG))
            found.append(side)
    return w, found


def rom_ranges(L: np.ndarray) -> np.ndarray:
    """[J] range (deg) each joint's local rotation covered: the widest rotation-vector axis
    between its 0.5th and 99.5th percentile (a phase of a few seconds in a long ROM counts)."""
    rv = np.degrees(matrix_to_rotvec(L))
    return (np.percentile(rv, 99.5, axis=0) - np.percentile(rv, 0.5, axis=0)).max(-1)


def _frames(measured, layout, rate):
    T = len(measured)
    if T < MIN_SECONDS * rate:
        raise RomoError(f"the ROM take lasts {T / rate:.1f} s; a calibration needs at least {MIN_SECONDS:g} s "
                        "(a ROM runs 20-40 s)")
    body = layout.part_markers("body")
    ok = np.flatnonzero(measured[:, body].sum(1) >= MIN_BODY_MARKERS)
    if len(ok) < MIN_FRAMES:
        raise RomoError(f"only {len(ok)} frames of the ROM show {MIN_BODY_MARKERS} or more body markers "
                        f"(a calibration needs {MIN_FRAMES}): is it labelled with layout {layout.name!r}?")
    return ok[np.unique(np.linspace(0, len(ok) - 1, min(MAX_FRAMES, len(ok))).round().astype(int))]


def _placement_prior(layout, height):
    """The layout's marker offsets on a person of ``height`` (the placement prior)."""
    return place_markers(layout, make_skeleton(float(np.clip(height, 0.5, 2.6))))


def parts_to_fit(layout) -> list:
    """The fit's blocks in order: "body", then per hand an arm (its shoulder, elbow and wrist
    turns and markers with the hand's: the fingers' directions decide the hand's frame, the
    wrist's and elbow's axes then the forearm's and upper arm's turns about their bones)."""
    return ["body"] + [p for p in ("left_hand", "right_hand") if len(layout.part_markers(p))]


def _problem(X, meas, layout, parents, dirs, lengths, root_offset, mo, root, L, part, mo_prior, len_prior,
             turn_free=None, rot_w=None):
    """The joint fit of one block (parts_to_fit); ``turn_free`` [M]: markers whose turn about
    their bone the offsets' prior leaves free (joint_fit.FitProblem.turn_free); ``rot_w`` the
    rotation priors' weights (default axis_weights())."""
    joints = np.asarray(layout.joints)
    bones = np.zeros(len(parents), bool)  # the block's lengths: the body's, or a hand's fingers
    if part == "body":
        bones[:N_BODY] = True
        turning = bones
        sel = np.array([p == "body" for p in layout.parts])
    else:
        side = part.split("_")[0]
        bones[LEFT_HAND if side == "left" else RIGHT_HAND] = True
        turning = bones.copy()
        turning[[JOINT_NAMES.index(f"{side}_{n}") for n in ("shoulder", "elbow", "wrist")]] = True
        sel = np.array([p == part for p in layout.parts]) | (turning[joints] & ~bones[joints])
    axes = bone_axes(make_skeleton())[joints]
    perp = np.linalg.norm(mo_prior - np.sum(mo_prior * axes, -1, keepdims=True) * axes, axis=-1)
    hand = np.array([p != "body" for p in layout.parts])
    return FitProblem(
        X=np.where(meas[..., None], X, 0.0), W=(meas & sel[None]) / MARKER_SD, joints=joints,
        parents=parents, dirs=dirs, lengths=lengths.copy(), root_offset=root_offset, mo=mo.copy(), root=root.copy(),
        L=L.copy(), free_rot=turning, dof=fit_dof(), free_len=bones, free_mo=sel, fix_root=part != "body",
        rot_w=axis_weights() if rot_w is None else rot_w, len0=len_prior,
        len_w=np.where(np.arange(len(parents)) < N_BODY, 1 / LENGTH_SD["body"], 1 / LENGTH_SD["hand"]),
        mo0=mo_prior, mo_w=np.where(hand, 1 / OFFSET_SD["hand"], 1 / OFFSET_SD["body"]), bone_axis=axes,
        couplings=hand_couplings(part) if part != "body" else (),
        d_min=0.5 * perp, d_max=1.5 * perp + 0.05 + layout.sticks, turn_free=turn_free)


def calibrate(capture: Capture, layout, name: str = "", model: Optional[SolverModel] = None,
              model_dir: Optional[str] = None, source: str = "", progress=None,
              placement: str = "auto") -> SubjectFile:
    """A SubjectFile from a labelled ROM capture (labels = the layout's marker names); its start
    is a solve of the ROM with the solver ``placement`` names (solve_capture).
    ``progress(done, total)`` is called between the steps (a cancel can stop there)."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    progress = progress or (lambda done, total: None)
    t0 = time.perf_counter()
    X0, F0 = capture_markers(capture, layout)
    measured = np.isfinite(X0).all(-1) & ~F0
    rate = capture.frame_rate
    idx = _frames(measured, layout, rate)
    progress(1, 5)
    # the chosen frames solved as a take of their own (gaps filled, mislabels further than the
    # outlier distance from the solve left out, as the solve does)
    chosen = Capture(positions=np.where(measured[idx, :, None], X0[idx], np.nan).astype(np.float32),
                     labels=list(layout.names), frame_rate=rate * len(idx) / len(measured))
    # no finger coupling in the start: the fit below couples the fingers itself, and a coupled
    # start cost the subject's body rotations (docs/rules/2026-12-24_calibration_start_coupling.txt)
    # the solver the ROM's placement gets (solver_choice; ``placement`` forces one)
    if model is None:
        model, placed = solver_for(chosen.positions, layout, model_dir, placement)
    else:  # a given solver: the probe still says whose placement the ROM's markers fit
        placed = choice_name(solver_folders(chosen.positions, layout, model_dir, placement)[1])
    start = solve_capture(chosen, layout, SolveParams(max_fill_gap=MAX_FILL_GAP, finger_coupling=False), model=model)
    X, meas = np.where(start.measured[..., None], X0[idx], 0.0), start.measured
    mo = calibrate_marker_offsets(start, layout, X, meas, robust=True)
    meas = meas & ~(np.nan_to_num(marker_residuals(start, layout, mo, markers=X, measured=meas), nan=0.0) > CLEAN_M)
    progress(2, 5)
    parents = np.asarray(start.skeleton.parents)
    tmpl = make_skeleton().offsets
    dirs = tmpl / np.maximum(np.linalg.norm(tmpl, axis=1, keepdims=True), 1e-12)
    lengths = np.linalg.norm(start.skeleton.offsets, axis=1)
    functional = bone_lengths(functional_centres(X, meas, layout.joints, mo, parents, lengths), parents, dirs)
    for k, v in functional.items():
        lengths[k] = v
    mo_prior = _placement_prior(layout, start.skeleton.height)
    # another lab's placement turns limb and hand markers about their bones: the prior holds
    # only their place along the bone and distance from it (FitProblem.turn_free)
    turn_free = turned_markers(layout, make_skeleton(start.skeleton.height)) if placed != "shipped" else None
    root, L = start.root_translation, start.local_rot
    rot_w, tposed = tpose_weights(L, idx / rate, len(measured) / rate)
    for part in parts_to_fit(layout):
        pb = _problem(X, meas, layout, parents, dirs, lengths, start.skeleton.offsets[0], mo, root, L, part,
                      mo_prior, lengths.copy(), turn_free, rot_w)
        pb = with_joint_targets(pb, start.estimated_joints, np.flatnonzero(pb.free_rot | pb.free_len), 1 / JOINT_SD)
        fit(pb, BODY_ITERS if part == "body" else HAND_ITERS)
        # each limb and spine segment turned about its bone to the priors' minimum: validation
        # subjects 8100-8101 body MPJRE 1.94 -> 1.84 deg (toe prior at 5 deg), the upper arms
        # most (right shoulder 4.90 -> 3.99 deg)
        settle_twists(pb, range(N_BODY))
        lengths, mo, root, L = pb.lengths, pb.mo[:layout.n_markers], pb.root, pb.L
        progress(3 if part == "body" else 4, 5)
    offsets = dirs * lengths[:, None]
    offsets[0] = start.skeleton.offsets[0]
    G, P = forward_kinematics(L, offsets, root, parents)
    resid = np.linalg.norm(attach(G, P, layout.joints, mo) - X, axis=-1)
    resid = np.where(meas, resid, np.nan)
    notes = _rom_warnings(L, layout, measured, mo_prior, mo, tposed)
    skel = make_skeleton(start.skeleton.height)
    skel.offsets = offsets
    ranges = rom_ranges(L)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker never seen: NaN
        per_marker = np.nanmean(resid, 0) * 1000
    out = SubjectFile(
        name=name, layout=layout.name, skeleton=skel, marker_offsets=mo, marker_names=list(layout.names),
        marker_joints=[JOINT_NAMES[j] for j in layout.joints],
        source={"rom": source, "frames": int(len(measured)), "frame_rate": float(rate), "frames_fitted": int(len(idx)),
                "functional_bones": sorted(JOINT_NAMES[k] for k in functional), "placement": placed,
                "tpose_arms": tposed, "seconds": 0.0},
        residual_mm={"mean": round(float(np.nanmean(resid) * 1000), 3),
                     "p95": round(float(np.nanpercentile(resid, 95) * 1000), 3)},
        marker_residual_mm={n: float(per_marker[i]) for i, n in enumerate(layout.names) if np.isfinite(per_marker[i])},
        rom_ranges_deg={JOINT_NAMES[j]: round(float(ranges[j]), 1) for j in _checked_joints(layout)},
        warnings=notes)
    out.source["seconds"] = round(time.perf_counter() - t0, 2)
    progress(5, 5)
    return out


def _checked_joints(layout) -> list:
    """Joints whose range the ROM must cover: those a marker of the layout rides or sits below."""
    parents = make_skeleton().parents
    out = set()
    for j in set(int(j) for j in layout.joints):
        while j > 0:
            out.add(j)
            j = parents[j]
    return sorted(k for k in out if _left_key(JOINT_NAMES[k]) in MIN_RANGE_DEG)


def _rom_warnings(L, layout, measured, mo_prior, mo, tposed) -> list:
    """What the ROM lacks (step 4 of the module text); ``tposed``: the arms tpose_weights found."""
    ranges = rom_ranges(L)
    out = []
    for j in _checked_joints(layout):
        need = MIN_RANGE_DEG[_left_key(JOINT_NAMES[j])]
        if ranges[j] < need:
            out.append(f"the ROM barely moved {JOINT_NAMES[j]}: {ranges[j]:.0f} deg (a calibration wants at least "
                       f"{need} deg); its bones and markers lean on the layout")
    for i in np.flatnonzero(~measured.any(0)):
        mo[i] = mo_prior[i]
        out.append(f"marker {layout.names[i]} was never seen in the ROM: its offset is the layout's")
    share = measured.mean(0)
    for i in np.flatnonzero(measured.any(0) & (share < MIN_SEEN_SHARE)):
        out.append(f"marker {layout.names[i]} was seen in only {100 * share[i]:.0f} % of the ROM's frames: "
                   "check its labels there, its offset rests on them")
    out += [f"the ROM does not open or close with the {side} arm held out in a T-pose: that arm's turn about "
            "its bones and its fingers' rest lean on the layout's marker placement"
            for side in ("left", "right") if side not in tposed]
    return out
