"""Rotation helpers, vectorised over any leading shape ``[..., 3]`` / ``[..., 3, 3]``.

Rotation matrices act on column vectors (``v' = R @ v``). A rotation vector
(axis-angle) is the unit axis times the angle in radians, right-handed.
"""

import numpy as np

_EPS = 1e-9


def skew(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    return np.stack([
        np.stack([z, -v[..., 2], v[..., 1]], -1),
        np.stack([v[..., 2], z, -v[..., 0]], -1),
        np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    """Rodrigues: [..., 3] rotation vectors -> [..., 3, 3] matrices (float32 stays float32)."""
    rv = np.asarray(rv)
    if rv.dtype != np.float32:
        rv = rv.astype(np.float64)
    theta = np.sqrt(np.sum(rv * rv, axis=-1))
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    x, y, z = (rv[..., i] / safe for i in range(3))
    s = np.sin(theta)
    c = np.cos(theta)
    c1 = 1.0 - c
    # second-order series near zero keeps it exact to rounding for tiny angles
    c1 = np.where(small, 0.5 * theta * theta, c1)
    s = np.where(small, theta, s)
    R = np.empty(rv.shape[:-1] + (3, 3), dtype=rv.dtype)
    R[..., 0, 0] = c + x * x * c1
    R[..., 0, 1] = x * y * c1 - z * s
    R[..., 0, 2] = x * z * c1 + y * s
    R[..., 1, 0] = y * x * c1 + z * s
    R[..., 1, 1] = c + y * y * c1
    R[..., 1, 2] = y * z * c1 - x * s
    R[..., 2, 0] = z * x * c1 - y * s
    R[..., 2, 1] = z * y * c1 + x * s
    R[..., 2, 2] = c + z * z * c1
    return R


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotvec_to_matrix`; angles in [0, pi]."""
    R = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], -1)
    sin = np.sin(theta)
    out = w * np.where(sin > 1e-6, theta / (2.0 * np.where(sin > 1e-6, sin, 1.0)), 0.5)[..., None]
    near_pi = theta > np.pi - 1e-3
    if near_pi.any():  # axis from the symmetric part: R + I = 2 k k^T (up to sign)
        B = (R[near_pi] + np.eye(3)) / 2.0
        col = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), -1)
        k = B[np.arange(len(col)), :, col]
        k /= np.linalg.norm(k, axis=-1, keepdims=True)
        sign = np.sign(np.sum(k * w[near_pi], -1))
        k *= np.where(sign == 0, 1.0, sign)[..., None]
        out[near_pi] = k * theta[near_pi][..., None]
    return out


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` [...] about unit ``axis`` [..., 3]."""
    return rotvec_to_matrix(np.asarray(axis, dtype=np.float64) * np.asarray(angle)[..., None])


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking direction ``a`` onto direction ``b`` (both [..., 3])."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), _EPS)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), _EPS)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis, axis=-1)
    cos = np.sum(a * b, -1)
    angle = np.arctan2(sin, cos)
    # Opposite directions: any axis perpendicular to a.
    perp = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0, 0], [0, 1.0, 0]))
    axis = np.where((sin < 1e-9)[..., None], perp, axis)
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    return axis_angle_matrix(axis, angle)


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (radians) [..., 3] in ``order`` (e.g. "ZYX", BVH channel
    order) -> matrices R = R_order[0] @ R_order[1] @ R_order[2]."""
    angles = np.asarray(angles, dtype=np.float64)
    R = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for i, ax in enumerate(order.upper()):
        axis = np.zeros(3)
        axis["XYZ".index(ax)] = 1.0
        R = R @ axis_angle_matrix(axis, angles[..., i])
    return R


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """Rotation about +Z (Blender's vertical) by ``yaw`` radians."""
    return axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.asarray(yaw, dtype=np.float64))
