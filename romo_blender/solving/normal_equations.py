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

Couplings (a solved joint's turn tied to its solved parent's, e.g. a finger's end joint
flexing with its middle joint) join a child's unknown to its parent's directly, beside
the twist: eliminating the child leaves the parent a cross term with the twist its
children see and a quadratic of its own turn, folded in when the parent is eliminated.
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


def _by_component(y, W):
    """y as [3, R, T] and the weights' squares as [R, T]: each moment a contiguous [R, T]."""
    return np.ascontiguousarray(np.transpose(y, (2, 1, 0))), np.ascontiguousarray((W * W).T)


def _residual_moments(yc, w, X, e, ye):
    """w (y - X) into e [3, R, T] and y x w (y - X) into ye [3, R, T]."""
    np.multiply(w, yc - np.transpose(X, (2, 1, 0)), out=e)
    for k in range(3):
        a, c = (k + 1) % 3, (k + 2) % 3
        np.subtract(yc[a] * e[c], yc[c] * e[a], out=ye[k])


def _host_sums(mom, host, n_hosts):
    """[C, n, T]: each component [C, R, T] summed over each host's rows (one product each)."""
    onehot = np.zeros((n_hosts, mom.shape[1]))
    onehot[host, np.arange(mom.shape[1])] = 1.0
    return onehot @ mom


def host_gradients(y, X, W, host, n_hosts):
    """``Phi^T r`` [n, T, 6] of each host's rows alone (host_quadratics' b, for chord steps)."""
    yc, w = _by_component(y, W)
    mom = np.empty((6, W.shape[1], W.shape[0]))
    _residual_moments(yc, w, X, mom[3:], mom[:3])
    return np.ascontiguousarray(_host_sums(mom, host, n_hosts).transpose(1, 2, 0))


def host_quadratics(y, X, W, host, n_hosts):
    """Gauss-Newton quadratic (6x6 ``Phi^T Phi`` [n, T, 6, 6], ``Phi^T r`` [n, T, 6]) of each
    host's rows in the twist the host sees, and the rows' weight, first and second moments
    [n, T, 10] (S0, S1, S2's six entries; host-major): rows y [T, R, 3], targets X, weights
    W [T, R] (residual ``W (y - X)``), ``host`` [R] in 0..n_hosts-1."""
    T, R = W.shape
    yc, w = _by_component(y, W)
    mom = np.empty((16, R, T))
    mom[0] = w
    np.multiply(w, yc, out=mom[1:4])
    for k, (a, c) in enumerate(_PAIRS):
        np.multiply(mom[1 + a], yc[c], out=mom[4 + k])
    _residual_moments(yc, w, X, mom[10:13], mom[13:16])
    s = _host_sums(mom, host, n_hosts)  # [16, n, T]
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


class LinearCouplings:
    """Rows ``r_k`` tying solved joint ``child[k]``'s turn to its solved parent's
    ``parent[k]``, linearised: ``dr_k = a_child[:, k] . u_child + a_parent[:, k] . u_parent``
    (u: the joints' local turns; [T, K, 3] each)."""

    def __init__(self, child, parent, a_child, a_parent):
        self.child, self.parent = list(child), list(parent)
        self.a_child, self.a_parent = a_child, a_parent

    def gradients(self, r):
        """{joint: [T, 3, 1]} each joint's share of the rows' gradient ``a^T r`` (r [T, K])."""
        g = {}
        for k, (c, p) in enumerate(zip(self.child, self.parent)):
            for j, a in ((c, self.a_child[:, k]), (p, self.a_parent[:, k])):
                g[j] = g.get(j, 0.0) + (a * r[:, k, None])[..., None]
        return g


def _outer(a, b):
    return a[..., :, None] * b[..., None, :]


class TreeFactor:
    """A chunk's damped Gauss-Newton system eliminated along the tree (tree_factor): what
    turns a gradient into a step (tree_solve), reusable for later gradients (a chord step,
    the Hessian of an earlier pose with the gradient of the current one)."""

    def __init__(self, order, up, unknown, feeds, kept, root_inverse, couplings=None, cross=None):
        self.order, self.up, self.unknown, self.feeds = order, up, unknown, feeds
        self.kept = kept  # solved joint -> (LS, LSt, K): its coupling to its subtree, its inverse
        self.root_inverse = root_inverse  # [T, 3, 3] or None (root translation fixed)
        self.couplings = couplings
        self.cross = cross or {}  # coupled child -> (parent, X [T, 3, 3]: the rows' child x parent block)


def tree_factor(Lam, moments, parents, order, solved, P, G, lam, free_axes, with_root, couplings=None):
    """Eliminate the damped Gauss-Newton system along the tree, leaves first.

    Lam, moments: host_quadratics (consumed) over hosts ``order`` (joint ids, parents first,
    every host's ancestors included) plus a last host, the world (rows only the root
    translation moves). ``solved`` [n] joint ids; P, G the pose; the damping is ``lam * (1 +
    diag)`` of each unknown's local axis (Levenberg-Marquardt, on the full ``J^T J``'s
    diagonal); ``free_axes`` [n, 3] bool: the local axes each solved joint turns about (the
    others are not unknowns: its turn is solved in the free axes' span, exactly).

    Each joint is solved in its local axes, so the damping and the locked axes need no
    turning, and every product with S (the twist of a local turn) is a 3x3 one.
    ``couplings``: a LinearCouplings of solved child / parent pairs (or None)."""
    T, n = Lam.shape[1], len(order)
    slot = {j: i for i, j in enumerate(order)}
    up = [slot.get(parents[j], n) for j in order]
    unknown = {j: k for k, j in enumerate(solved)}
    # summed into each host's subtree in place: its unknowns eliminated, and its rows' moments
    elim, raw = Lam, moments
    # a subtree passes its quadratic up only to unknowns above it (the translation moves all)
    feeds = np.full(n, with_root)
    for i, j in enumerate(order):
        feeds[i] |= up[i] < n and (feeds[up[i]] or order[up[i]] in unknown)
    kept, cross, own, pending = {}, {}, {}, {}
    if couplings is not None:  # each joint's own rows' quadratic, and each child's cross block
        for k, (c, pj) in enumerate(zip(couplings.child, couplings.parent)):
            ac, ap = couplings.a_child[:, k], couplings.a_parent[:, k]
            own[c] = own.get(c, 0.0) + _outer(ac, ac)
            own[pj] = own.get(pj, 0.0) + _outer(ap, ap)
            cross[c] = (pj, _outer(ac, ap))
    for i in reversed(range(n)):
        j = order[i]
        if j not in unknown and not feeds[i]:
            continue
        if j in unknown:
            p, Gj = P[:, j], G[:, j]
            S, St = twist_columns(p, Gj)
            E = elim[i]
            LSt = St @ E  # (Lam S)^T
            H = LSt @ S  # S^T Lam S
            if j in own:
                H += own[j]
            if j in pending:  # coupled children eliminated: C couples this turn to the twist below it
                C, D = pending.pop(j)
                CtS = _t(C) @ S
                H += CtS + _t(CtS) + D
                LSt = LSt + _t(C)
            # the damping reads the rows' own J^T J of this turn (no eliminated subtree in it):
            # sum w [y - p]x^T [y - p]x = tr(M) I - M
            r = raw[i]
            s1 = r[:, 1:4]
            M = (r[:, 4 + _FULL].reshape(T, 3, 3) - s1[:, :, None] * p[:, None, :]
                 - p[:, :, None] * s1[:, None, :] + r[:, 0, None, None] * p[:, :, None] * p[:, None, :])
            # its diagonal on the local axes g: g^T (tr(M) I - M) g = tr(M) - g^T M g
            diag = np.trace(M, axis1=1, axis2=2)[:, None] - (Gj * (M @ Gj)).sum(1)
            if j in own:  # the coupling rows are J^T J's too
                diag = diag + np.diagonal(own[j], axis1=1, axis2=2)
            H.reshape(T, 9)[:, ::4] += lam * (1.0 + diag)
            f = free_axes[unknown[j]]
            if f.all():
                K = _inverse3(H)
            else:  # the inverse on the free axes alone: locked rows and columns held apart
                keep = f[:, None] & f[None, :]
                K = np.where(keep, _inverse3(np.where(keep, H, np.diag(~f).astype(float))), 0.0)
            LS = np.ascontiguousarray(_t(LSt)) if feeds[i] else None
            kept[j] = (LS, LSt, K)
            if j in cross:  # what eliminating this turn leaves its parent's turn
                pj, X = cross[j]
                KX = K @ X
                C0, D0 = pending.get(pj, (0.0, 0.0))
                pending[pj] = (C0 - LS @ KX, D0 - _t(X) @ KX)
            if not feeds[i]:
                continue
            E -= LS @ (K @ LSt)
        elim[up[i]] += elim[i]
        raw[up[i]] += raw[i]
    root_inverse = None
    if with_root:  # the translation: the last unknown up, the first down
        root_inverse = _inverse3(elim[n, :, 3:, 3:] + (lam * (1.0 + raw[n, :, 0]))[:, None, None] * np.eye(3))
    return TreeFactor(order, up, unknown, feeds, kept, root_inverse, couplings, cross)


def twist_columns(p, Gj):
    """S [T, 6, 3] and S^T: the twist (G u, p x G u) a local turn u about p gives (contiguous:
    the products with them are ~3x faster than on transposed views)."""
    S = np.concatenate([Gj, cross_matrix(p) @ Gj], 1)
    return S, np.ascontiguousarray(_t(S))


def tree_solve(factor: TreeFactor, b, P, G, coupling_residuals=None):
    """The step for gradient b [n, T, 6] (host_quadratics' or host_gradients', consumed) at
    pose P, G through ``factor``: local rotation vectors [T, n solved, 3] and the root
    translation's [T, 3]. With the factor of the same pose this is the exact damped step.
    ``coupling_residuals`` [T, K]: the factor's couplings' rows at this pose."""
    T, n = b.shape[1], len(factor.order)
    up, unknown, feeds, kept, cross = factor.up, factor.unknown, factor.feeds, factor.kept, factor.cross
    g = factor.couplings.gradients(coupling_residuals) if factor.couplings is not None else {}
    cols = {}
    for i in reversed(range(n)):
        j = factor.order[i]
        if j not in unknown and not feeds[i]:
            continue
        if j in kept:
            S, St = twist_columns(P[:, j], G[:, j])
            Sb = St @ b[i, :, :, None]  # S^T b [T, 3, 1]
            if j in g:
                Sb = Sb + g[j]
            if j in cross:
                pj, X = cross[j]
                g[pj] = g.get(pj, 0.0) - _t(X) @ (kept[j][2] @ Sb)
            cols[j] = (S, Sb)
            if not feeds[i]:
                continue
            LS, _, K = kept[j]
            b[i] -= (LS @ (K @ Sb))[..., 0]
        b[up[i]] += b[i]
    twist = np.zeros((n + 1, T, 6))
    root_step = np.zeros((T, 3))
    if factor.root_inverse is not None:
        root_step = -(factor.root_inverse @ b[n, :, 3:, None])[..., 0]
        twist[n, :, 3:] = root_step
    steps = np.zeros((T, len(unknown), 3))
    for i, j in enumerate(factor.order):
        t = twist[i]
        t[:] = twist[up[i]]
        if j in kept:
            (S, Sb), (_, LSt, K) = cols[j], kept[j]
            rhs = LSt @ t[..., None] + Sb
            if j in cross:  # the parent's turn, solved already (parents first)
                pj, X = cross[j]
                rhs = rhs + X @ steps[:, unknown[pj], :, None]
            u = -(K @ rhs)  # [T, 3, 1], local
            t += (S @ u)[..., 0]
            steps[:, unknown[j]] = u[..., 0]
    return steps, root_step
