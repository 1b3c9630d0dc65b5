"""Optimisation-based baseline solver (what classic solvers do), for the evaluation.

Per frame, damped Gauss-Newton (Levenberg-Marquardt) fits the root translation and every
joint's local rotation of a given skeleton to the labelled markers, with the markers at
per-take offsets in their joints' frames. Jacobians are analytic: a local update
``R_j <- R_j exp(d)`` moves a point x below joint j by ``(G_j d) x (x - p_j)``.

Vectorised over the frames of a chunk; chunks run in time order, each warm-started from
the previous chunk's last pose (the first from the rest pose turned onto the pelvis
markers). After a pass the per-take marker offsets are re-calibrated (closed form: mean
of each marker in its joint's frame) and the take is fitted again.
"""

from typing import Optional, Tuple

import numpy as np

from .blas import single_thread_blas
from .hybrid_ik import kabsch
from .layouts import Layout, load_layout
from .rotations import rotvec_to_matrix, skew
from .skeleton import Skeleton, attach, forward_kinematics


def _ancestors(parents, joints):
    """bool [M, J]: joint j is marker m's joint or one of its ancestors."""
    A = np.zeros((len(joints), len(parents)), dtype=bool)
    for m, j in enumerate(joints):
        while j >= 0:
            A[m, j] = True
            j = parents[j]
    return A


def _initial_root(X, vis, layout, skel, mo):
    """Rest pose turned and moved onto the visible pelvis-joint markers (all markers as fallback)."""
    rest = skel.rest_positions()
    rest_m = rest[layout.joints] + mo
    sel = np.asarray(layout.joints) == 0
    for t in range(len(X)):
        w = (vis[t] & sel).astype(float)
        if w.sum() < 3:
            w = vis[t].astype(float)
        if w.sum() >= 3:
            cx = (X[t] * w[:, None]).sum(0) / w.sum()
            cr = (rest_m * w[:, None]).sum(0) / w.sum()
            R = kabsch(rest_m - cr, np.where(w[:, None] > 0, X[t] - cx, 0.0), w)
            return R, cx - R @ cr + R @ rest[0]
    return np.eye(3), rest[0]


def fit_chunk(X, W, skel: Skeleton, joints, mo, root, L, iters=8, lam=1e-2):
    """LM iterations on a chunk: X [T, M, 3] markers, W [T, M] weights (0 = missing),
    root [T, 3], L [T, J, 3, 3] initial pose. Returns (root, L, rms residual)."""
    T, M = X.shape[:2]
    J = skel.n_joints
    A = _ancestors(np.asarray(skel.parents), joints)
    used = A.any(0)  # joints that move at least one marker
    ju = np.flatnonzero(used)
    n = 3 + 3 * len(ju)
    for _ in range(iters):
        G, P = forward_kinematics(L, skel.offsets, root, skel.parents)
        x = attach(G, P, joints, mo)  # [T, M, 3]
        r = (x - X) * W[..., None]
        # Jacobian [T, M, 3, n]: root translation, then each used joint's local rotation
        Jac = np.zeros((T, M, 3, n))
        Jac[:, :, :, :3] = np.eye(3) * W[..., None, None]
        for k, j in enumerate(ju):
            ms = np.flatnonzero(A[:, j])
            d = x[:, ms] - P[:, j][:, None]  # [T, m, 3]
            blk = -skew(d) @ G[:, j][:, None]  # [T, m, 3, 3]
            Jac[:, ms, :, 3 + 3 * k:6 + 3 * k] = blk * W[:, ms, None, None]
        Jf = Jac.reshape(T, M * 3, n)
        H = np.swapaxes(Jf, 1, 2) @ Jf
        g = (np.swapaxes(Jf, 1, 2) @ r.reshape(T, -1, 1))[..., 0]
        H[:, np.arange(n), np.arange(n)] += lam * (1.0 + H[:, np.arange(n), np.arange(n)])
        delta = -np.linalg.solve(H, g[..., None])[..., 0]
        root = root + delta[:, :3]
        dR = rotvec_to_matrix(delta[:, 3:].reshape(T, len(ju), 3))
        L = L.copy()
        L[:, ju] = L[:, ju] @ dR
    G, P = forward_kinematics(L, skel.offsets, root, skel.parents)
    x = attach(G, P, joints, mo)
    res = np.linalg.norm(x - X, axis=-1)
    rms = float(np.sqrt((res ** 2 * (W > 0)).sum() / max((W > 0).sum(), 1)))
    return root, L, rms


def fit_take(markers: np.ndarray, visible: np.ndarray, layout, skel: Skeleton,
             marker_offsets: Optional[np.ndarray] = None, chunk: int = 30, iters: int = 6,
             first_iters: int = 40, passes: int = 2) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Baseline solve of layout-order markers [T, M, 3] with ``visible`` [T, M] on ``skel``.
    ``marker_offsets`` [M, 3] default: the layout's placement scaled to the skeleton.
    Returns (root translation [T, 3], local rotations [T, J, 3, 3], marker offsets [M, 3])."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    X = np.where(np.asarray(visible)[..., None], np.asarray(markers, dtype=np.float64), 0.0)
    W = np.asarray(visible, dtype=np.float64)
    joints = np.asarray(layout.joints)
    if marker_offsets is None:
        from .synth import place_markers
        mo = place_markers(layout, skel)
    else:
        mo = np.asarray(marker_offsets, dtype=np.float64)
    with single_thread_blas():
        return _fit_take(X, W, layout, skel, mo, joints, chunk, iters, first_iters, passes)


def _fit_take(X, W, layout, skel, mo, joints, chunk, iters, first_iters, passes):
    T, J = len(X), skel.n_joints
    root = np.zeros((T, 3))
    L = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    for pss in range(passes):
        prev_root, prev_L = None, None
        for a in range(0, T, chunk):
            b = min(T, a + chunk)
            if pss > 0:  # later passes start from the previous pass
                r0, L0, it = root[a:b], L[a:b], iters
            elif prev_L is None:
                R0, p0 = _initial_root(X[a:b], W[a:b] > 0, layout, skel, mo)
                L0 = np.broadcast_to(np.eye(3), (b - a, J, 3, 3)).copy()
                L0[:, 0] = R0
                r0, it = np.broadcast_to(p0, (b - a, 3)).copy(), first_iters
            else:
                r0 = np.broadcast_to(prev_root, (b - a, 3)).copy()
                L0 = np.broadcast_to(prev_L, (b - a, J, 3, 3)).copy()
                it = iters
            root[a:b], L[a:b], _ = fit_chunk(X[a:b], W[a:b], skel, joints, mo, r0, L0, it)
            prev_root, prev_L = root[b - 1], L[b - 1]
        if pss < passes - 1:  # per-take marker calibration
            G, P = forward_kinematics(L, skel.offsets, root, skel.parents)
            local = np.einsum("tmji,tmj->tmi", G[:, joints], X - P[:, joints])
            n = np.maximum(W.sum(0), 1)
            mo = (local * W[..., None]).sum(0) / n[:, None]
    return root, L, mo
