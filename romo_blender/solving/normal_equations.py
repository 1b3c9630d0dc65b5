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


def cross_matrix(v, out=None):
    """[..., 3] -> [..., 3, 3]: ``cross_matrix(v) @ u == v x u`` (into ``out`` if given)."""
    m = np.zeros(v.shape + (3,)) if out is None else out
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    m[..., 0, 1], m[..., 0, 2], m[..., 1, 2] = -z, y, -x
    m[..., 1, 0], m[..., 2, 0], m[..., 2, 1] = z, -y, x
    return m


# S2's six distinct entries (xx, xy, xz, yy, yz, zz), and where each of the nine sits
_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_FULL = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])


def host_quadratics(y, X, W, host, n_hosts):
    """Gauss-Newton quadratic (6x6 ``Phi^T Phi`` [n, T, 6, 6], ``Phi^T r`` [n, T, 6]) of each
    host's rows in the twist the host sees, and the rows' weight, first and second moments
    [n, T, 10] (S0, S1, S2's six entries; host-major): rows y [T, R, 3], targets X, weights
    W [T, R] (residual ``W (y - X)``), ``host`` [R] in 0..n_hosts-1."""
    T, R = W.shape
    # per component, [R, T] each: one matrix product per component sums them per host
    yc = np.ascontiguousarray(np.transpose(y, (2, 1, 0)))
    w = np.ascontiguousarray((W * W).T)
    mom = np.empty((16, R, T))
    mom[0] = w
    np.multiply(w, yc, out=mom[1:4])
    for k, (a, c) in enumerate(_PAIRS):
        np.multiply(mom[1 + a], yc[c], out=mom[4 + k])
    e = mom[10:13]
    np.multiply(w, yc - np.transpose(X, (2, 1, 0)), out=e)
    for k in range(3):  # (y x e)_k
        a, c = (k + 1) % 3, (k + 2) % 3
        np.subtract(yc[a] * e[c], yc[c] * e[a], out=mom[13 + k])
    onehot = np.zeros((n_hosts, R))
    onehot[host, np.arange(R)] = 1.0
    s = onehot @ mom  # [16, n, T]
    S0, (x, y_, z) = s[0], s[1:4]
    xx, xy, xz, yy, yz, zz = s[4:10]
    Lam = np.zeros((n_hosts, T, 6, 6))
    # [[sum w [y]x^T [y]x, [S1]x], [-[S1]x, S0 I]]: [y]x^T [y]x = |y|^2 I - y y^T
    Lam[..., 0, 0], Lam[..., 1, 1], Lam[..., 2, 2] = yy + zz, xx + zz, xx + yy
    Lam[..., 0, 1] = Lam[..., 1, 0] = -xy
    Lam[..., 0, 2] = Lam[..., 2, 0] = -xz
    Lam[..., 1, 2] = Lam[..., 2, 1] = -yz
    Lam[..., 0, 4] = Lam[..., 4, 0] = -z
    Lam[..., 0, 5] = Lam[..., 5, 0] = y_
    Lam[..., 1, 5] = Lam[..., 5, 1] = -x
    Lam[..., 1, 3] = Lam[..., 3, 1] = z
    Lam[..., 2, 3] = Lam[..., 3, 2] = -y_
    Lam[..., 2, 4] = Lam[..., 4, 2] = x
    Lam[..., 3, 3] = Lam[..., 4, 4] = Lam[..., 5, 5] = S0
    b = np.ascontiguousarray(np.concatenate([s[13:16], s[10:13]]).transpose(1, 2, 0))
    moments = np.ascontiguousarray(s[:10].transpose(1, 2, 0))
    return Lam, b, moments


def _inverse3(M):
    """Inverses of symmetric [..., 3, 3] matrices (adjugate over determinant)."""
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    d, e, f = M[..., 1, 1], M[..., 1, 2], M[..., 2, 2]
    out = np.empty(M.shape)
    out[..., 0, 0] = d * f - e * e
    out[..., 0, 1] = out[..., 1, 0] = c * e - b * f
    out[..., 0, 2] = out[..., 2, 0] = b * e - c * d
    out[..., 1, 1] = a * f - c * c
    out[..., 1, 2] = out[..., 2, 1] = b * c - a * e
    out[..., 2, 2] = a * d - b * b
    det = a * out[..., 0, 0] + b * out[..., 0, 1] + c * out[..., 0, 2]
    out /= det[..., None, None]
    return out


def _t(M):
    return np.swapaxes(M, -1, -2)


def tree_step(Lam, b, moments, parents, order, solved, P, G, lam, free_axes, with_root):
    """The damped step of every solved joint, as local rotation vectors [T, n, 3] for
    ``solved``'s joints, and the root translation's [T, 3] (zeros without ``with_root``).

    Lam, b, moments: host_quadratics (consumed) over hosts ``order`` (joint ids, parents first, every
    host's ancestors included) plus a last host, the world (rows only the root translation
    moves). ``solved`` [n] joint ids; P, G the pose; the damping is ``lam * (1 + diag)`` of
    each unknown's local axis (Levenberg-Marquardt, on the full ``J^T J``'s diagonal);
    ``free_axes`` [n, 3] bool: the local axes each solved joint turns about (the others are
    not unknowns: its turn is solved in the free axes' span, exactly).

    Each joint is solved in its local axes, so the damping and the locked axes need no
    turning, and every product with S is a 3x3 one."""
    T, n = Lam.shape[1], len(order)
    slot = {j: i for i, j in enumerate(order)}
    up = [slot.get(parents[j], n) for j in order]
    unknown = {j: k for k, j in enumerate(solved)}
    # summed into each host's subtree in place: its unknowns eliminated, and its rows' moments
    elim, eb, raw = Lam, b, moments
    # a subtree passes its quadratic up only to unknowns above it (the translation moves all)
    feeds = np.full(n, with_root)
    for i, j in enumerate(order):
        feeds[i] |= up[i] < n and (feeds[up[i]] or order[up[i]] in unknown)
    kept = {}
    for i in reversed(range(n)):
        j = order[i]
        if j not in unknown and not feeds[i]:
            continue
        if j in unknown:
            p, Gj = P[:, j], G[:, j]
            # the twist a local turn u gives: (G u, p x G u) = S u, S = [G; [p]x G]
            pxG = cross_matrix(p) @ Gj
            E = elim[i]
            S = np.concatenate([Gj, pxG], 1)  # [T, 6, 3]; contiguous products are ~3x faster
            St = np.ascontiguousarray(_t(S))
            LSt = St @ E  # (Lam S)^T
            H = LSt @ S  # S^T Lam S
            # the damping reads the rows' own J^T J of this turn (no eliminated subtree in it):
            # sum w [y - p]x^T [y - p]x = tr(M) I - M
            r = raw[i]
            s1 = r[:, 1:4]
            M = (r[:, 4 + _FULL].reshape(T, 3, 3) - s1[:, :, None] * p[:, None, :]
                 - p[:, :, None] * s1[:, None, :] + r[:, 0, None, None] * p[:, :, None] * p[:, None, :])
            # its diagonal on the local axes g: g^T (tr(M) I - M) g = tr(M) - g^T M g
            diag = np.trace(M, axis1=1, axis2=2)[:, None] - (Gj * (M @ Gj)).sum(1)
            H.reshape(T, 9)[:, ::4] += lam * (1.0 + diag)
            f = free_axes[unknown[j]]
            if f.all():
                K = _inverse3(H)
            else:  # the inverse on the free axes alone: locked rows and columns held apart
                keep = f[:, None] & f[None, :]
                K = np.where(keep, _inverse3(np.where(keep, H, np.diag(~f).astype(float))), 0.0)
            Sb = St @ eb[i, :, :, None]  # S^T b [T, 3, 1]
            kept[j] = (S, LSt, K, Sb)
            if not feeds[i]:
                continue
            LS = np.ascontiguousarray(_t(LSt))
            E -= LS @ (K @ LSt)
            eb[i] -= (LS @ (K @ Sb))[..., 0]
        elim[up[i]] += elim[i]
        eb[up[i]] += eb[i]
        raw[up[i]] += raw[i]
    twist = np.zeros((n + 1, T, 6))
    root_step = np.zeros((T, 3))
    if with_root:  # the translation: the last unknown up, the first down
        Hr = elim[n, :, 3:, 3:] + (lam * (1.0 + raw[n, :, 0]))[:, None, None] * np.eye(3)
        root_step = -(_inverse3(Hr) @ eb[n, :, 3:, None])[..., 0]
        twist[n, :, 3:] = root_step
    steps = np.zeros((T, len(solved), 3))
    for i, j in enumerate(order):
        t = twist[i]
        t[:] = twist[up[i]]
        if j in kept:
            S, LSt, K, Sb = kept[j]
            u = -(K @ (LSt @ t[..., None] + Sb))  # [T, 3, 1], local
            t += (S @ u)[..., 0]
            steps[:, unknown[j]] = u[..., 0]
    return steps, root_step
