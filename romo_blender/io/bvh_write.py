"""BVH writer for solved motions (the reader lives in bvh.py).

The file uses BVH's usual axes (Y up, subject facing +Z, left +X; bvh.Y_UP_TO_Z_UP maps
them to Blender's) and centimetres by default. Joints are the template's (skeleton.py
names and hierarchy), each with ``Zrotation Xrotation Yrotation`` channels (intrinsic
Z, X, Y: R = Rz @ Rx @ Ry); the root also has ``Xposition Yposition Zposition``, absolute
positions (its OFFSET is the rest position). Leaves get End Sites from the skeleton.
Euler angles are unwrapped over time so there are no 360-degree jumps.
"""

import os
from typing import List, Optional

import numpy as np

from ..body.rotations import Y_UP_TO_Z_UP
from ..body.skeleton import Skeleton
from ..errors import RomoError
from .atomic_files import atomic_open

UNITS = {"m": 1.0, "cm": 100.0, "mm": 1000.0}


def matrix_to_euler_zxy(R: np.ndarray) -> np.ndarray:
    """Intrinsic Z, X, Y angles (radians) [..., 3] with R = Rz(a) @ Rx(b) @ Ry(c)."""
    R = np.asarray(R, dtype=np.float64)
    b = np.arcsin(np.clip(R[..., 2, 1], -1.0, 1.0))
    a = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
    c = np.arctan2(-R[..., 2, 0], R[..., 2, 2])
    # gimbal lock (|b| = 90 deg): put all of the Z/Y freedom into a
    lock = np.abs(R[..., 2, 1]) > 1 - 1e-9
    if lock.any():
        a = np.where(lock, np.arctan2(R[..., 1, 0], R[..., 0, 0]), a)
        c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], -1)


def _hierarchy(skel: Skeleton, C: np.ndarray, scale: float) -> List[str]:
    children = {j: [c for c, p in enumerate(skel.parents) if p == j] for j in range(skel.n_joints)}
    ends = {int(j): skel.end_offsets[e] for e, j in enumerate(skel.end_parents)}
    rest_root = skel.offsets[0]
    lines: List[str] = ["HIERARCHY"]

    def fmt(v):
        return " ".join(f"{x:.6f}" for x in (C.T @ v) * scale)

    def emit(j, depth):
        ind = "\t" * depth
        kind = "ROOT" if skel.parents[j] < 0 else "JOINT"
        lines.append(f"{ind}{kind} {skel.names[j]}")
        lines.append(f"{ind}{{")
        off = rest_root if skel.parents[j] < 0 else skel.offsets[j]
        lines.append(f"{ind}\tOFFSET {fmt(off)}")
        if skel.parents[j] < 0:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{ind}\tCHANNELS 3 Zrotation Xrotation Yrotation")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            e = ends.get(j, skel.offsets[j] * 0.25 if np.any(skel.offsets[j]) else np.array([0, 0, 0.05]))
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {fmt(e)}", f"{ind}\t}}"])
        lines.append(f"{ind}}}")

    roots = [j for j in range(skel.n_joints) if skel.parents[j] < 0]
    if len(roots) != 1:
        raise RomoError(f"a BVH needs exactly one root joint, the skeleton has {len(roots)}")
    emit(roots[0], 0)
    return lines


def write_bvh(path, skel: Skeleton, root_translation: np.ndarray, local_rot: np.ndarray, frame_rate: float,
              units: str = "cm", y_up: bool = True, precision: int = 4) -> None:
    """Write a motion: root translation [T, 3] (metres, Blender axes), local rotations
    [T, J, 3, 3] (skeleton.py convention) on ``skel``. ``y_up=False`` keeps Blender's Z-up
    axes in the file."""
    if units not in UNITS:
        raise RomoError(f"unknown BVH units {units!r} (one of {', '.join(UNITS)})")
    path = os.fspath(path)
    T, J = local_rot.shape[:2]
    if J != skel.n_joints or root_translation.shape != (T, 3):
        raise RomoError(f"motion shape {local_rot.shape} / {root_translation.shape} does not match "
                        f"{skel.n_joints} joints")
    scale = UNITS[units]
    C = Y_UP_TO_Z_UP if y_up else np.eye(3)
    lines = _hierarchy(skel, C, scale)
    # rotations in file axes: R_file = C^T R C (rest frames are the world's, so this is exact)
    Rf = np.einsum("ji,tnjk,kl->tnil", C, local_rot, C)
    order = []
    _collect(skel, order)
    eul = np.degrees(np.unwrap(matrix_to_euler_zxy(Rf[:, order]), axis=0))
    pos = (root_translation @ C) * scale  # (C^T p) for each row
    data = np.concatenate([pos, eul.reshape(T, -1)], 1)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / frame_rate:.8f}"]
    fmt = f"%.{precision}f"
    with atomic_open(path, "w") as f:  # a failed write leaves no half BVH under the name
        f.write("\n".join(lines) + "\n")
        np.savetxt(f, data, fmt=fmt, delimiter=" ")


def _collect(skel: Skeleton, order: List[int], j: Optional[int] = None):
    """Joints in the depth-first order of the HIERARCHY (the channel order of MOTION)."""
    if j is None:
        j = int(np.flatnonzero(np.asarray(skel.parents) < 0)[0])
    order.append(j)
    for c, p in enumerate(skel.parents):
        if p == j:
            _collect(skel, order, c)


def write_result_bvh(path, result, units: str = "cm", y_up: bool = True) -> None:
    """Write a solving.SolveResult."""
    write_bvh(path, result.skeleton, result.root_translation, result.local_rot, result.frame_rate, units, y_up)
