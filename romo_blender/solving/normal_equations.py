"""One damped Gauss-Newton step of a kinematic tree, solved along the tree in O(joints).

Rows are weighted points y riding the tree (a marker on its joint, a joint target on the
joint's parent) with targets X. Every unknown moves the points below it rigidly: joint k
turning by a world rotation vector u moves y by ``u x (y - p_k)``, the root translation v
by ``v``. So what the points below a joint see of all the unknowns above it is one rigid
twist ``(w, t)``: ``dy = w x y + t``. The rows' Gauss-Newton quadratic in that twist is a
6x6 matrix built from the rows' weight, first and second moments, and a subtree's
unknowns can be eliminated into a 6x6 quadratic of its parent's twist (as the articulated
body inertia is in Featherstone's algorithm). Leaves first up, then the unknowns down:
the exact solution of the damped normal equations, without forming the Jacobian (rows x
unknowns per frame) or factorising the dense system, which were most of the solve's time.
"""

import numpy as np


def cross_matrix(v):
    """[..., 3] -> [..., 3, 3]: ``cross_matrix(v) @ u == v x u``."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def host_quadratics(y, X, W, host, n_hosts):
    """Gauss-Newton quadratic (6x6 ``Phi^T Phi`` [T, n, 6, 6], ``Phi^T r`` [T, n, 6]) of each
    host's rows in the twist the host sees: rows y [T, R, 3], targets X, weights W [T, R]
    (residual ``W (y - X)``), ``host`` [R] in 0..n_hosts-1."""
    T, R = W.shape
    w = W * W
    mom = np.empty((T, R, 19))
    mom[..., 0] = w
    np.multiply(w[..., None], y, out=mom[..., 1:4])
    np.multiply(mom[..., 1:4, None], y[..., None, :], out=mom[..., 4:13].reshape(T, R, 3, 3))
    np.multiply(w[..., None], y - X, out=mom[..., 13:16])
    mom[..., 16:19] = np.cross(y, mom[..., 13:16])
    onehot = np.zeros((n_hosts, R))
    onehot[host, np.arange(R)] = 1.0
    s = np.matmul(onehot, mom)  # [T, n, 19]
    S0, S1, S2 = s[..., 0], s[..., 1:4], s[..., 4:13].reshape(T, n_hosts, 3, 3)
    Lam = np.zeros((T, n_hosts, 6, 6))
    Lam[..., :3, :3] = np.trace(S2, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - S2
    Lam[..., :3, 3:] = cross_matrix(S1)
    Lam[..., 3:, :3] = -Lam[..., :3, 3:]
    Lam[..., 3:, 3:] = S0[..., None, None] * np.eye(3)
    b = np.concatenate([s[..., 16:19], s[..., 13:16]], -1)
    return Lam, b


def _inverse3(M):
    """Inverses of [..., 3, 3] matrices (adjugate over determinant)."""
    a = np.cross(M[..., 1, :], M[..., 2, :])
    b = np.cross(M[..., 2, :], M[..., 0, :])
    c = np.cross(M[..., 0, :], M[..., 1, :])
    det = np.einsum("...i,...i->...", M[..., 0, :], a)
    return np.stack([a, b, c], -1) / det[..., None, None]


def _t(M):
    return np.swapaxes(M, -1, -2)


def tree_step(Lam, b, parents, order, solved, P, G, lam, locked, with_root):
    """The damped step of every solved joint, as local rotation vectors [T, n, 3] for
    ``solved``'s joints, and the root translation's [T, 3] (zeros without ``with_root``).

    Lam, b: host_quadratics over hosts ``order`` (joint ids, parents first, every host's
    ancestors included) plus a last host, the world (rows only the root translation moves).
    ``solved`` [n] joint ids; P, G the pose; the damping is ``lam * (1 + diag)`` of each
    unknown's local axis (Levenberg-Marquardt, on the full ``J^T J``'s diagonal), plus
    ``locked`` [n, 3] on axes a joint may not turn about."""
    T, n = len(Lam), len(order)
    slot = {j: i for i, j in enumerate(order)}
    up = [slot.get(parents[j], n) for j in order]
    unknown = {j: k for k, j in enumerate(solved)}
    elim, eb = Lam.copy(), b.copy()   # each host's subtree, its unknowns eliminated
    raw = Lam.copy()                  # each host's subtree as rows alone (for the damping)
    kept = {}
    S = np.zeros((T, 6, 3))  # the twist a joint's turn u gives its subtree: (u, p x u)
    S[:, :3] = np.eye(3)
    for i in reversed(range(n)):
        j = order[i]
        if j in unknown:
            S = S.copy()
            S[:, 3:] = cross_matrix(P[:, j])
            LS = elim[:, i] @ S
            Gj = G[:, j]
            diag = np.einsum("tji,tjl,tli->ti", Gj, _t(S) @ raw[:, i] @ S, Gj)
            damp = (Gj * (lam * (1.0 + diag) + locked[unknown[j]])[:, None, :]) @ _t(Gj)
            K = _inverse3(_t(S) @ LS + damp)
            Sb = (_t(S) @ eb[:, i, :, None])[..., 0]
            LK = LS @ K
            elim[:, i] -= LK @ _t(LS)
            eb[:, i] -= (LK @ Sb[..., None])[..., 0]
            kept[j] = (S, LS, K, Sb)
        elim[:, up[i]] += elim[:, i]
        eb[:, up[i]] += eb[:, i]
        raw[:, up[i]] += raw[:, i]
    twist = np.zeros((T, n + 1, 6))
    root_step = np.zeros((T, 3))
    if with_root:  # the translation: the last unknown up, the first down
        diag = np.diagonal(raw[:, n, 3:, 3:], 0, 1, 2)
        Hr = elim[:, n, 3:, 3:] + (lam * (1.0 + diag))[..., None] * np.eye(3)
        root_step = -(_inverse3(Hr) @ eb[:, n, 3:, None])[..., 0]
        twist[:, n, 3:] = root_step
    steps = np.zeros((T, len(solved), 3))
    for i, j in enumerate(order):
        twist[:, i] = twist[:, up[i]]
        if j in kept:
            S, LS, K, Sb = kept[j]
            u = -(K @ ((_t(LS) @ twist[:, i, :, None])[..., 0] + Sb)[..., None])[..., 0]
            twist[:, i] += (S @ u[..., None])[..., 0]
            steps[:, unknown[j]] = (_t(G[:, j]) @ u[..., None])[..., 0]
    return steps, root_step
