"""Hybrid inverse kinematics (RoMo, "Hybrid Inverse Kinematics-based Solving"), numpy only.

From estimated global joint positions ``J`` [T, J, 3] (plus, optionally, end-site
positions), per-joint twist angles and the take's bone offsets, solve the root
translation and every joint's local rotation on the template skeleton, one joint at a
time along the kinematic tree, each step vectorised over frames:

* root: orientation by Kabsch (SVD) of the template vectors pelvis -> (hips, spine1) onto
  the estimated ones, translation = estimated pelvis;
* a joint with one child: swing = Rodrigues rotation of the rest bone axis onto the
  estimated bone direction, in the parent's frame, then ``R = swing @ twist`` (twist about
  the rest bone axis, from the input angles; the convention of skeleton.swing_twist);
* a joint with several children (spine3, wrists) or a leaf with an end site estimate
  (feet, head, finger tips): Kabsch over all child directions (a single end site: swing
  plus twist as above); a leaf without one keeps only its twist.

FK correction (the paper's point): the bone direction is ``J_child - J'_joint`` where
``J'`` comes from forward kinematics of the template with the rotations solved so far, so
a parent's error is corrected by its children instead of accumulating down the chain.
``fk_correction=False`` uses ``J_child - J_joint`` (the ablation "w/o global joint
position").

Conventions are skeleton.py's: rest frames equal the world frame (Z up, subject faces -Y),
``G_j = G_parent @ R_j``, ``p_j = p_parent + G_parent @ offsets[j]``. Quaternions are
(w, x, y, z), w >= 0, as Blender's ``rotation_quaternion``.
"""

from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np

from ..body.rotations import kabsch, rotation_between, rotvec_to_matrix
from ..body.skeleton import (PARENTS, Skeleton, bone_axes, clamp_rotations, forward_kinematics, make_skeleton,
                             project_joint, twist_matrix)
from ..errors import RomoError


@dataclass
class IKResult:
    root_pos: np.ndarray  # [T, 3] root (pelvis) translation, metres
    local_rot: np.ndarray  # [T, J, 3, 3] local rotations (root: global)
    global_rot: np.ndarray  # [T, J, 3, 3]
    joint_pos: np.ndarray  # [T, J, 3] FK of the solved rotations on the skeleton


def children_of(parents=PARENTS) -> List[List[int]]:
    ch: List[List[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            ch[p].append(j)
    return ch


def solve_ik(joints: np.ndarray, skel: Skeleton, twist: Optional[np.ndarray] = None,
             end_positions: Optional[np.ndarray] = None, fk_correction: bool = True,
             active: Optional[np.ndarray] = None, active_ends: Optional[np.ndarray] = None,
             rebase: Sequence[int] = (), limits: bool = False,
             dof: Optional[np.ndarray] = None) -> IKResult:
    """Hybrid IK (see the module docstring).

    joints [T, J, 3] estimated global joint positions; skel: the take's skeleton (its
    ``offsets`` are the constant bone offsets; end offsets give leaf directions);
    twist [T, J] radians about each rest bone axis (None = 0); end_positions [T, E, 3]
    estimated end sites in ``skel.end_names`` order (None: leaves keep only their twist).
    active [J] / active_ends [E] bool: which estimates exist (default all); a joint whose
    children have no estimate keeps only its twist (e.g. fingers without hand markers).
    rebase: joints (e.g. the wrists) whose subtree's estimates are moved by the joint's FK
    discrepancy J' - J once it is solved: the FK correction then works within the subtree
    (a hand estimated in its own frame) without the chain's offset bending short bones.
    limits: clamp each joint into the skeleton's limit boxes as it is solved, so its
    children are FK-corrected against the clamped pose (stops flips on bad estimates).
    dof: [J, 3] bool, the axes each joint turns about (e.g. skeleton.JOINT_DOF): a joint
    with fewer than three is projected onto them as it is solved (finger hinges), so its
    children are FK-corrected against the projected pose.
    """
    P = np.array(joints, dtype=np.float64)  # a copy: rebasing moves estimates
    if P.ndim != 3 or P.shape[1:] != (skel.n_joints, 3):
        raise RomoError(f"joints must be [T, {skel.n_joints}, 3], got {P.shape}")
    T, J = P.shape[:2]
    tw = np.zeros((T, J)) if twist is None else np.asarray(twist, dtype=np.float64)
    off = np.asarray(skel.offsets, dtype=np.float64)
    parents = np.asarray(skel.parents)
    axes = bone_axes(skel)
    ch = children_of(parents)
    # targets per joint: (template vector in the joint's rest frame, estimated world point)
    act = np.ones(J, bool) if active is None else np.asarray(active, bool)
    ends = {}
    E = None
    if end_positions is not None:
        E = np.array(end_positions, dtype=np.float64)
        act_e = np.ones(E.shape[1], bool) if active_ends is None else np.asarray(active_ends, bool)
        for e, j in enumerate(skel.end_parents):
            if act_e[e]:
                ends.setdefault(int(j), []).append((skel.end_offsets[e], E[:, e]))
    L = np.empty((T, J, 3, 3))
    G = np.empty((T, J, 3, 3))
    Pf = np.empty((T, J, 3))
    for j in range(J):
        p = parents[j]
        targets = [(off[c], P[:, c]) for c in ch[j] if act[c]] + ([] if ch[j] else ends.get(j, []))
        if p < 0:
            Gp = np.broadcast_to(np.eye(3), (T, 3, 3))
            Pf[:, j] = P[:, j]
        else:
            Gp = G[:, p]
            Pf[:, j] = Pf[:, p] + np.einsum("tik,k->ti", Gp, off[j])
        if j in rebase and p >= 0:
            below = _descendants(parents, j)
            delta = (Pf[:, j] - P[:, j])[:, None]
            P[:, below] += delta  # the ends' arrays are views into E, moved below
            if E is not None:
                E[:, np.isin(skel.end_parents, below)] += delta
        base = Pf[:, j] if fk_correction else P[:, j]
        # estimated child vectors in the parent's frame (the joint's rest frame at R = I)
        d = [np.einsum("tki,tk->ti", Gp, pt - base) for _, pt in targets]
        if len(targets) >= 2:
            L[:, j] = kabsch(np.stack([t for t, _ in targets]), np.stack(d, 1))
        else:
            R_tw = twist_matrix(tw[:, j], axes[j])
            if targets:  # the one target lies on the bone axis (primary child or end site)
                L[:, j] = rotation_between(np.broadcast_to(axes[j], d[0].shape), d[0]) @ R_tw
            else:
                L[:, j] = R_tw
        if limits and p >= 0:
            L[:, j] = clamp_rotations(L[:, j], skel.limit_lo[j], skel.limit_hi[j])
        if dof is not None and not dof[j].all():
            if dof[j].sum() == 1 and len(targets) == 1:  # a hinge aims its bone in its own plane
                L[:, j] = hinge_towards(axes[j], d[0], np.eye(3)[np.argmax(dof[j])])
            else:
                L[:, j] = project_joint(L[:, j], dof[j])
        G[:, j] = L[:, j] if p < 0 else Gp @ L[:, j]
    return IKResult(root_pos=P[:, 0].copy(), local_rot=L, global_rot=G, joint_pos=Pf)


def hinge_towards(axis: np.ndarray, target: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    """Rotations [T, 3, 3] about ``hinge`` [3] turning the rest bone ``axis`` [3] towards
    ``target`` [T, 3] as far as the hinge allows: both projected onto the plane the hinge
    turns in, the angle between them (a target off that plane no longer tilts the twist)."""
    h = hinge / np.linalg.norm(hinge)
    a = axis - (axis @ h) * h
    t = target - (target @ h)[:, None] * h
    ang = np.arctan2(np.cross(a, t) @ h, t @ a)
    return rotvec_to_matrix(ang[:, None] * h)


def _descendants(parents, j) -> np.ndarray:
    out, stack = [], [j]
    while stack:
        k = stack.pop()
        out.append(k)
        stack += [c for c, p in enumerate(parents) if p == k]
    return np.array(out)


def skeleton_from_offsets(offsets: np.ndarray, height: Optional[float] = None) -> Skeleton:
    """The take's skeleton from estimated bone offsets [J, 3] (or per-frame [T, J, 3],
    averaged so bone lengths are constant). End sites are the template's, scaled by the
    ratio of the estimated to the template leg+torso length."""
    off = np.asarray(offsets, dtype=np.float64)
    if off.ndim == 3:
        off = off.mean(0)
    ref = make_skeleton()
    # height proxy: root rest height + spine/neck/head chain
    chain = [3, 6, 9, 12, 15]
    est = off[0, 2] + sum(np.linalg.norm(off[c]) for c in chain)
    tmpl = ref.offsets[0, 2] + sum(np.linalg.norm(ref.offsets[c]) for c in chain)
    ratio = est / tmpl
    h = height if height is not None else float(np.clip(ref.height * ratio, 0.5, 2.6))
    skel = make_skeleton(h)
    skel.offsets = off.copy()
    return skel


def fk(result_local: np.ndarray, skel: Skeleton, root_pos: np.ndarray):
    """Forward kinematics convenience: (global_rot, joint_pos)."""
    return forward_kinematics(result_local, skel.offsets, root_pos, skel.parents)


def truth_skeleton(truth: dict) -> Skeleton:
    """The subject's skeleton (end sites included) from a synthetic take's truth dict."""
    from ..body.skeleton import SEGMENTS
    scales = {k: float(truth[f"subject_scale_{k}"]) for k in SEGMENTS if f"subject_scale_{k}" in truth}
    skel = make_skeleton(float(truth["subject_height"]), scales)
    skel.offsets = np.asarray(truth["bone_offsets"], dtype=np.float64).copy()
    return skel
