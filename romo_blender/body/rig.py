"""Armature rest frames and pose channels for a solved skeleton, without bpy.

The template's rest frames are world-aligned (skeleton.py); a Blender bone's
rest frame B has its Y axis along the bone and a roll. With ``G_j`` the joint's
global rotation in the template convention, Blender's posed bone frame is
``G_j @ B_j``, which gives the pose-bone rotation ``P_j = B_j^T R_j B_j`` (the
same formula for the root, whose R is global) and the root location
``B_root^T (root_pos - head_root)`` in the bone's rest frame.

Rolls are consistent: each bone's Z axis is the world axis most perpendicular
to it among up (+Z) and forward (-Y), so left and right limbs mirror.
"""

from dataclasses import dataclass
from typing import List

import numpy as np

from .rotations import continuous_quaternions, matrix_to_quaternion
from .skeleton import Skeleton, bone_axes

MIN_BONE = 0.02  # metres: shorter bones are hard to select in the viewport


@dataclass
class RigBone:
    name: str
    parent: int  # index into the rig's bones, -1 for the root
    head: np.ndarray  # [3] rest position, armature space (metres)
    tail: np.ndarray  # [3]
    frame: np.ndarray  # [3, 3] rest frame B (columns X, Y = bone direction, Z)


def _bone_length(skel: Skeleton, j: int, axis: np.ndarray) -> float:
    """Distance to the child or end site the bone points at."""
    cands = [skel.offsets[c] for c, p in enumerate(skel.parents) if p == j]
    cands += [skel.end_offsets[e] for e, p in enumerate(skel.end_parents) if p == j]
    lengths = [float(v @ axis) for v in cands if np.linalg.norm(v) > 0]
    best = max(lengths) if lengths else 0.0
    return max(best, MIN_BONE)


def rest_frame(axis: np.ndarray) -> np.ndarray:
    y = axis / np.linalg.norm(axis)
    refs = (np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0]))
    ref = min(refs, key=lambda r: abs(r @ y))
    z = ref - (ref @ y) * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def rig_from_skeleton(skel: Skeleton) -> List[RigBone]:
    rest = skel.rest_positions()
    axes = bone_axes(skel)
    bones = []
    for j, name in enumerate(skel.names):
        length = _bone_length(skel, j, axes[j])
        bones.append(RigBone(name, int(skel.parents[j]), rest[j].copy(),
                             rest[j] + axes[j] * length, rest_frame(axes[j])))
    return bones


def pose_channels(bones: List[RigBone], root_pos: np.ndarray, local_rot: np.ndarray):
    """(root location [T, 3], pose quaternions [T, J, 4] (w, x, y, z), continuous in time)."""
    B = np.stack([b.frame for b in bones])  # [J, 3, 3]
    P = np.einsum("jki,tjkl,jlm->tjim", B, np.asarray(local_rot, dtype=np.float64), B)
    quats = continuous_quaternions(matrix_to_quaternion(P))
    loc = (np.asarray(root_pos, dtype=np.float64) - bones[0].head) @ bones[0].frame
    return loc.astype(np.float32), quats.astype(np.float32)
