"""Shape and poses fitted together over many frames (a body's bundle adjustment), numpy only.

Unknowns: per frame the root translation and the local rotations of the free joints (about
their free axes, skeleton.JOINT_DOF style), and, shared by all frames, the lengths of the
free bones (each along its rest direction) and the offsets of the free markers in their
joints' frames. Residuals: the measured markers (weighted, Huber-robust), priors on the
rotation vectors' components (toward 0: the axes a joint barely turns about, and splits
no marker sees), on the bone lengths and marker offsets (toward their starts), and a
barrier on each marker's distance from its bone (a marker cannot sit inside the bone nor
far off the skin).

Damped Gauss-Newton (Levenberg-Marquardt) with the poses eliminated frame by frame (the
Schur complement): the per-frame blocks are solved batched, the shape block once, so an
iteration costs a few batched products over the frames. Jacobians are analytic: a local
turn ``R_k <- R_k exp(d)`` moves a point x below joint k by ``(G_k d) x (x - p_k)``, a bone
length l_k moves everything below joint k along ``G_parent(k) dir_k``, a marker offset moves
its marker by ``G_joint``.
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..blas import single_thread_blas
from ..body.rotations import matrix_to_rotvec, right_jacobian_inv, rotvec_to_matrix, skew
from ..body.skeleton import attach, forward_kinematics, project_joint
from .baseline import _ancestors

HUBER_M = 0.003  # marker residuals above this count linearly (shifts, mislabels: 3 sd of a good marker)


@dataclass
class FitProblem:
    """One block of the fit. Arrays: F frames, M markers, J joints."""

    X: np.ndarray  # [F, M, 3] markers (any value where W is 0)
    W: np.ndarray  # [F, M] weights, 1 / marker sd in metres (0 = missing or not in this block)
    joints: np.ndarray  # [M] joint each marker rides
    parents: np.ndarray  # [J]
    dirs: np.ndarray  # [J, 3] unit rest direction of each bone (root row unused)
    lengths: np.ndarray  # [J] bone lengths (root row unused)
    root_offset: np.ndarray  # [3] the root's rest position (not fitted)
    mo: np.ndarray  # [M, 3] marker offsets
    root: np.ndarray  # [F, 3]
    L: np.ndarray  # [F, J, 3, 3] local rotations
    free_rot: np.ndarray  # [J] bool: joints whose rotation is fitted
    dof: np.ndarray  # [J, 3] bool: each joint's free axes
    free_len: np.ndarray  # [J] bool
    free_mo: np.ndarray  # [M] bool
    fix_root: bool = False
    # [J, 3] weights (1 / sd, radians) pulling rotvec components to 0, or [F, J, 3] frame by frame
    rot_w: Optional[np.ndarray] = None
    # couplings: rows (joint a, joint b, axis, ratio, weight) pulling rotvec_a[axis] toward
    # ratio * rotvec_b[axis] (a finger's end joint follows its middle one)
    couplings: tuple = ()
    len0: Optional[np.ndarray] = None  # [J] prior lengths
    len_w: Optional[np.ndarray] = None  # [J] 1 / sd (m)
    mo0: Optional[np.ndarray] = None  # [M, 3] prior offsets
    mo_w: Optional[np.ndarray] = None  # [M] 1 / sd (m)
    bone_axis: Optional[np.ndarray] = None  # [M, 3] unit bone axis of each marker's joint (barrier)
    d_min: Optional[np.ndarray] = None  # [M] least distance of a marker from its bone axis
    d_max: Optional[np.ndarray] = None  # [M] largest
    # [M] bool: markers whose turn about their bone (bone_axis) the offsets' prior leaves free:
    # it holds their place along the bone and distance from it (another lab turns them)
    turn_free: Optional[np.ndarray] = None
    barrier_w: float = 1.0 / 0.002
    history: list = field(default_factory=list)  # cost after each accepted step

    @property
    def offsets(self) -> np.ndarray:
        off = self.dirs * self.lengths[:, None]
        off[0] = self.root_offset
        return off


def with_joint_targets(pb: FitProblem, targets: np.ndarray, joints, weight: float) -> FitProblem:
    """``pb`` with joint positions pulled toward ``targets`` [F, J, 3] (NaN: none) for
    ``joints``, with ``weight`` (1 / sd, m): each is a marker on its joint at offset 0 whose
    offset is not fitted (the caller's markers stay the first M)."""
    joints = np.asarray(joints)
    T = np.asarray(targets)[:, joints]
    known = np.isfinite(T).all(-1)
    extra = np.zeros((len(joints), 3))
    cat = lambda a, b: np.concatenate([a, b])  # noqa: E731
    return FitProblem(
        X=np.concatenate([pb.X, np.where(known[..., None], T, 0.0)], 1),
        W=np.concatenate([pb.W, known * weight], 1), joints=cat(pb.joints, joints), parents=pb.parents,
        dirs=pb.dirs, lengths=pb.lengths, root_offset=pb.root_offset, mo=cat(pb.mo, extra), root=pb.root, L=pb.L,
        free_rot=pb.free_rot, dof=pb.dof, free_len=pb.free_len, free_mo=cat(pb.free_mo, np.zeros(len(joints), bool)),
        fix_root=pb.fix_root, rot_w=pb.rot_w, couplings=pb.couplings, len0=pb.len0, len_w=pb.len_w,
        mo0=None if pb.mo0 is None else cat(pb.mo0, extra), mo_w=None if pb.mo_w is None else cat(pb.mo_w, np.zeros(len(joints))),
        bone_axis=None if pb.bone_axis is None else cat(pb.bone_axis, np.tile([0.0, 0.0, 1.0], (len(joints), 1))),
        d_min=None if pb.d_min is None else cat(pb.d_min, np.zeros(len(joints))),
        d_max=None if pb.d_max is None else cat(pb.d_max, np.ones(len(joints))), barrier_w=pb.barrier_w,
        turn_free=None if pb.turn_free is None else cat(pb.turn_free, np.zeros(len(joints), bool)))


def _off_bone(m, a):
    """The parts of marker offsets m [K, 3] perpendicular to their unit bone axes a [K, 3]."""
    return m - np.sum(m * a, -1, keepdims=True) * a


def _offset_rows(grads, cols, n_len, n_s):
    """[K, n_s] shape-Jacobian rows: row i holds grads[i] [3] at the columns of the marker
    offset in position cols[i] of the free offsets (after the n_len bone lengths)."""
    J = np.zeros((len(cols), n_s))
    for i, c in enumerate(cols):
        J[i, n_len + 3 * c:n_len + 3 * c + 3] = grads[i]
    return J


def _shape_prior(pb: FitProblem, len_idx, mo_idx):
    """(residuals, Jacobian [R, n_s]) of the shape priors and the barrier."""
    n_len, n_s = len(len_idx), len(len_idx) + 3 * len(mo_idx)
    rows, jac = [], []
    if pb.len_w is not None and n_len:
        w = pb.len_w[len_idx]
        rows.append(w * (pb.lengths[len_idx] - pb.len0[len_idx]))
        jac.append(np.hstack([np.diag(w), np.zeros((n_len, n_s - n_len))]))
    if pb.mo_w is not None and len(mo_idx):
        free = np.zeros(len(mo_idx), bool) if pb.turn_free is None else pb.turn_free[mo_idx]
        fixed = np.repeat(~free, 3)
        w = np.repeat(pb.mo_w[mo_idx], 3)
        rows.append((w * (pb.mo[mo_idx] - pb.mo0[mo_idx]).ravel())[fixed])
        jac.append(np.hstack([np.zeros((len(w), n_len)), np.diag(w)])[fixed])
        if free.any():  # along the bone and the distance from it; the turn about it is free
            k = np.flatnonzero(free)
            a, m, m0, wk = pb.bone_axis[mo_idx[k]], pb.mo[mo_idx[k]], pb.mo0[mo_idx[k]], pb.mo_w[mo_idx[k]]
            u = _off_bone(m, a)
            d = np.maximum(np.linalg.norm(u, axis=-1), 1e-9)
            rows += [wk * np.sum((m - m0) * a, -1), wk * (d - np.linalg.norm(_off_bone(m0, a), axis=-1))]
            jac += [_offset_rows(wk[:, None] * g, k, n_len, n_s) for g in (a, u / d[:, None])]
    if pb.bone_axis is not None and len(mo_idx):
        a = pb.bone_axis[mo_idx]
        u = _off_bone(pb.mo[mo_idx], a)
        d = np.linalg.norm(u, axis=-1)
        viol = d - np.clip(d, pb.d_min[mo_idx], pb.d_max[mo_idx])
        rows.append(pb.barrier_w * viol)
        grad = np.where((viol != 0)[:, None], u / np.maximum(d, 1e-9)[:, None], 0.0) * pb.barrier_w
        jac.append(_offset_rows(grad, np.arange(len(mo_idx)), n_len, n_s))
    if not rows:
        return np.zeros(0), np.zeros((0, n_s))
    return np.concatenate(rows), np.vstack(jac)


def _coupling_residuals(pb, L):
    """[F, K] weighted residuals of the couplings."""
    a, b, ax = (np.array([c[i] for c in pb.couplings]) for i in range(3))
    ratio, w = (np.array([c[i] for c in pb.couplings], dtype=np.float64) for i in (3, 4))
    rv = matrix_to_rotvec(L[:, np.concatenate([a, b])])
    K = len(a)
    return w * (rv[:, np.arange(K), ax] - ratio * rv[:, K + np.arange(K), ax])


def _coupling_jacobian(pb, L, ju, axes, col, r0, n_p):
    """[F, K, n_p] Jacobian of the coupling residuals (through each joint's free axes)."""
    F = len(L)
    out = np.zeros((F, len(pb.couplings), n_p))
    pos = {j: k for k, j in enumerate(ju)}
    for i, (a, b, ax, ratio, w) in enumerate(pb.couplings):
        for j, scale in ((a, w), (b, -w * ratio)):
            if j not in pos:
                continue
            k = pos[j]
            Jinv = right_jacobian_inv(matrix_to_rotvec(L[:, j]))  # [F, 3, 3]
            out[:, i, r0 + col[k]:r0 + col[k + 1]] += scale * Jinv[:, ax][:, axes[k]]
    return out


def _cost(pb, root, L, lengths, mo, W_eff, ju, len_idx, mo_idx, wr=None):
    saved = pb.root, pb.L, pb.lengths, pb.mo
    pb.root, pb.L, pb.lengths, pb.mo = root, L, lengths, mo
    try:
        G, P = forward_kinematics(L, pb.offsets, root, pb.parents)
        x = attach(G, P, pb.joints, mo)
        c = float(np.sum(((x - pb.X) * W_eff[..., None]) ** 2))
        if wr is not None:
            c += float(np.sum((wr * matrix_to_rotvec(L[:, ju])) ** 2))
        if pb.couplings:
            c += float(np.sum(_coupling_residuals(pb, L) ** 2))
        r, _ = _shape_prior(pb, len_idx, mo_idx)
        return c + float(r @ r)
    finally:
        pb.root, pb.L, pb.lengths, pb.mo = saved


def fit(pb: FitProblem, iters: int = 10, lam: float = 1e-3, progress=None) -> FitProblem:
    """``iters`` Levenberg-Marquardt steps on ``pb`` (updated in place and returned)."""
    with single_thread_blas():  # many small solves: BLAS threads cost more than they give
        return _fit(pb, iters, lam, progress)


def _fit(pb, iters, lam, progress):
    parents = np.asarray(pb.parents)
    J = len(parents)
    F, M = pb.W.shape
    A_anc = _ancestors(parents, pb.joints)  # [M, J]: joint k moves marker m
    seen = (pb.W > 0).any(0)
    moved = A_anc[seen].any(0)
    ju = np.flatnonzero(pb.free_rot & moved & pb.dof.any(1))
    axes = [np.flatnonzero(pb.dof[j]) for j in ju]
    col = np.cumsum([0] + [len(a) for a in axes])
    r0 = 0 if pb.fix_root else 3
    n_p = r0 + int(col[-1])
    len_idx = np.flatnonzero(pb.free_len & moved & (np.arange(J) > 0))
    mo_idx = np.flatnonzero(pb.free_mo & seen)
    n_len, n_mo = len(len_idx), len(mo_idx)
    n_s = n_len + 3 * n_mo
    mcols = np.flatnonzero(seen)
    Mu = len(mcols)
    mo_pos = {m: k for k, m in enumerate(mo_idx)}
    constrained = [j for j in ju if not pb.dof[j].all()]
    for it in range(iters):
        offsets = pb.offsets
        G, P = forward_kinematics(pb.L, offsets, pb.root, parents)
        x = attach(G, P, pb.joints[mcols], pb.mo[mcols])  # [F, Mu, 3]
        diff = x - pb.X[:, mcols]
        dist = np.linalg.norm(diff, axis=-1)
        # IRLS Huber: the squared residual weighs min(1, k / |r|), so a far marker counts
        # linearly (the square root goes on the residual)
        W_eff = pb.W[:, mcols] * np.sqrt(np.minimum(1.0, HUBER_M / np.maximum(dist, 1e-12)))
        W_full = np.zeros_like(pb.W)
        W_full[:, mcols] = W_eff
        rm = diff * W_eff[..., None]  # [F, Mu, 3]
        # pose Jacobian of the markers [F, Mu, 3, n_p]
        Am = np.zeros((F, Mu, 3, n_p))
        if r0:
            Am[..., :3] = np.eye(3) * W_eff[..., None, None]
        for k, j in enumerate(ju):
            ms = np.flatnonzero(A_anc[mcols, j])
            if len(ms) == 0:
                continue
            d = x[:, ms] - P[:, j][:, None]
            blk = (-skew(d) @ G[:, j][:, None])[..., axes[k]]
            Am[:, ms, :, r0 + col[k]:r0 + col[k + 1]] = blk * W_eff[:, ms, None, None]
        # rotation priors [F, nju, 3] and their Jacobian [F, nju, 3, n_p]
        rows_A = [Am.reshape(F, 3 * Mu, n_p)]
        rows_r = [rm.reshape(F, 3 * Mu)]
        wr = None
        if pb.rot_w is not None and len(ju):
            rv = matrix_to_rotvec(pb.L[:, ju])
            wr = np.broadcast_to(pb.rot_w[..., ju, :], rv.shape)  # [F, nju, 3]
            Ar = np.zeros((F, len(ju), 3, n_p))
            Jinv = right_jacobian_inv(rv)  # [F, nju, 3, 3]
            for k in range(len(ju)):
                Ar[:, k, :, r0 + col[k]:r0 + col[k + 1]] = Jinv[:, k][..., axes[k]] * wr[:, k, :, None]
            rows_A.append(Ar.reshape(F, -1, n_p))
            rows_r.append((wr * rv).reshape(F, -1))
        if pb.couplings:
            rows_A.append(_coupling_jacobian(pb, pb.L, ju, axes, col, r0, n_p))
            rows_r.append(_coupling_residuals(pb, pb.L))
        A = np.concatenate(rows_A, 1)
        r = np.concatenate(rows_r, 1)
        U = np.swapaxes(A, 1, 2) @ A  # [F, n_p, n_p]
        gp = np.einsum("frp,fr->fp", A, r)
        # shape Jacobian of the markers: bone lengths [F, Mu, 3, n_len], marker offsets (block diagonal)
        Bl = np.zeros((F, Mu, 3, n_len))
        for c, k in enumerate(len_idx):
            ms = np.flatnonzero(A_anc[mcols, k])
            if len(ms):
                Bl[..., c][:, ms] = (G[:, parents[k]] @ pb.dirs[k])[:, None] * W_eff[:, ms, None]
        mo_in = np.array([m in mo_pos for m in mcols])
        Gm = G[:, pb.joints[mcols]] * W_eff[..., None, None]  # [F, Mu, 3, 3]: d marker / d offset
        Am_m = Am[:, mo_in]  # markers with a free offset, in mo_idx order
        order = np.argsort([mo_pos[m] for m in mcols[mo_in]])
        Am_m, Gmo = Am_m[:, order], Gm[:, mo_in][:, order]
        Wt = np.zeros((F, n_p, n_s))
        if n_len:
            Wt[..., :n_len] = np.swapaxes(Am.reshape(F, 3 * Mu, n_p), 1, 2) @ Bl.reshape(F, 3 * Mu, n_len)
        if n_mo:
            Wt[..., n_len:] = np.einsum("fmip,fmij->fpmj", Am_m, Gmo).reshape(F, n_p, 3 * n_mo)
        V = np.zeros((n_s, n_s))
        gs = np.zeros(n_s)
        if n_len:
            Blf = Bl.reshape(F * 3 * Mu, n_len)
            V[:n_len, :n_len] = Blf.T @ Blf
            gs[:n_len] = Blf.T @ rm.reshape(-1)
        if n_mo:
            w2 = (W_eff[:, mo_in][:, order] ** 2).sum(0)  # G^T G = I
            V[n_len:, n_len:] = np.diag(np.repeat(w2, 3))
            gs[n_len:] = np.einsum("fmij,fmi->mj", Gmo, rm[:, mo_in][:, order]).ravel()
            if n_len:
                cross = np.einsum("fmil,fmij->lmj", Bl[:, mo_in][:, order], Gmo).reshape(n_len, 3 * n_mo)
                V[:n_len, n_len:] = cross
                V[n_len:, :n_len] = cross.T
        rs, Js = _shape_prior(pb, len_idx, mo_idx)
        V += Js.T @ Js
        gs += Js.T @ rs
        cost0 = float(np.sum(r ** 2) + rs @ rs)
        for _ in range(6):  # LM: damp until a step lowers the cost
            Ud = U + lam * (np.diagonal(U, axis1=1, axis2=2)[..., None] * np.eye(n_p) + 1e-9 * np.eye(n_p))
            Vd = V + lam * (np.diag(np.diag(V)) + 1e-9 * np.eye(n_s))
            Y = np.linalg.solve(Ud, np.concatenate([Wt, gp[..., None]], 2))
            S = Vd - Wt.reshape(F * n_p, n_s).T @ Y[..., :n_s].reshape(F * n_p, n_s)
            rhs = gs - np.einsum("fps,fp->s", Wt, Y[..., n_s])
            ds = -np.linalg.solve(S, rhs)
            dp = -(Y[..., n_s] + np.einsum("fps,s->fp", Y[..., :n_s], ds))
            root = pb.root if pb.fix_root else pb.root + dp[:, :3]
            L = pb.L.copy()
            step = np.zeros((F, len(ju), 3))
            for k, a in enumerate(axes):
                step[:, k, a] = dp[:, r0 + col[k]:r0 + col[k + 1]]
            L[:, ju] = L[:, ju] @ rotvec_to_matrix(step)
            for j in constrained:  # a step about free axes leaves a second-order turn about the others
                L[:, j] = project_joint(L[:, j], pb.dof[j])
            lengths = pb.lengths.copy()
            lengths[len_idx] += ds[:n_len]
            mo = pb.mo.copy()
            mo[mo_idx] += ds[n_len:].reshape(-1, 3)
            cost = _cost(pb, root, L, lengths, mo, W_full, ju, len_idx, mo_idx, wr)
            if cost < cost0:
                pb.root, pb.L, pb.lengths, pb.mo = root, L, lengths, mo
                pb.history.append(cost)
                lam = max(lam / 3, 1e-7)
                break
            lam *= 5
        else:
            break  # no step lowers the cost: converged
        if progress is not None:
            progress(it + 1, iters)
    return pb


TWIST_STEPS_DEG = (8.0, 2.0, 0.5)  # the parabola steps of the twist search, coarse to fine
TWIST_SPAN_DEG = 40.0  # the furthest it turns a segment


def _twist_rotations(pb: FitProblem, c: int, deltas: np.ndarray) -> np.ndarray:
    """[K, 3, 3] turns by ``deltas`` (radians) about the bone toward child ``c``."""
    axis = pb.dirs[c] / max(np.linalg.norm(pb.dirs[c]), 1e-12)
    return rotvec_to_matrix(deltas[:, None] * axis)


def _twist_costs(pb: FitProblem, s: int, c: int, deltas: np.ndarray) -> np.ndarray:
    """[K] the priors' cost with segment ``s`` turned by each of ``deltas`` (radians) about
    its bone (toward its one child ``c``), the child and the segment's markers turned back:
    every marker, joint and end site stays where it is, only the priors see the turn."""
    R = _twist_rotations(pb, c, deltas)
    cost = np.zeros(len(deltas))
    if pb.rot_w is not None:
        for j, turned in ((s, pb.L[None, :, s] @ R[:, None]), (c, np.swapaxes(R, 1, 2)[:, None] @ pb.L[None, :, c])):
            w = pb.rot_w[..., j, :]  # [3] or [F, 3]
            if w.any():
                cost += np.sum((w * matrix_to_rotvec(turned)) ** 2, axis=(1, 2))
    if pb.mo_w is not None:  # a turn-free marker's prior does not see the turn
        free = np.zeros(len(pb.joints), bool) if pb.turn_free is None else pb.turn_free
        ms = np.flatnonzero((pb.joints == s) & pb.free_mo & (pb.mo_w > 0) & ~free)
        if len(ms):
            back = np.einsum("kji,mj->kmi", R, pb.mo[ms])  # R^T mo
            cost += np.sum((pb.mo_w[ms, None] * (back - pb.mo0[ms])) ** 2, axis=(1, 2))
    return cost


def twist_joints(pb: FitProblem, joints) -> list:
    """(segment, child) pairs of ``joints`` whose turn about the bone only the priors see: a
    free joint with exactly one child, both turning about all three axes, no coupling."""
    parents = np.asarray(pb.parents)
    coupled = {c[i] for c in pb.couplings for i in (0, 1)}
    out = []
    for s in joints:
        kids = np.flatnonzero(parents == s)
        if len(kids) != 1:
            continue
        c = int(kids[0])
        if (pb.free_rot[s] and pb.free_rot[c] and pb.dof[s].all() and pb.dof[c].all()
                and s not in coupled and c not in coupled and np.linalg.norm(pb.dirs[c]) > 0):
            out.append((int(s), c))
    return out


def settle_twists(pb: FitProblem, joints, sweeps: int = 2) -> dict:
    """Turn each segment of ``joints`` about its bone to where the priors want it (the fit
    creeps along these directions, which no marker sees: a ROM fit left an upper arm 8 deg
    twisted after 12 iterations, 5 deg after 30). Exact for the markers: each segment's
    markers and its child turn back, so only the rotation priors and the marker offsets'
    prior decide. ``pb`` is updated in place; returns {segment: total turn in degrees}."""
    turned = {}
    pairs = twist_joints(pb, joints)
    span = np.radians(TWIST_SPAN_DEG)
    for _ in range(sweeps):
        for s, c in pairs:
            d = 0.0
            for step in np.radians(TWIST_STEPS_DEG):  # the priors are near quadratic in the turn
                a, b, e = _twist_costs(pb, s, c, np.array([d - step, d, d + step]))
                den = a - 2 * b + e
                move = 0.5 * (a - e) / den * step if den > 0 else (step if e < a else -step)
                d = float(np.clip(d + np.clip(move, -4 * step, 4 * step), -span, span))
            kept, moved = _twist_costs(pb, s, c, np.array([0.0, d]))
            if moved >= kept:
                continue
            R = _twist_rotations(pb, c, np.array([d]))[0]
            L = pb.L.copy()
            L[:, s] = L[:, s] @ R
            L[:, c] = R.T @ L[:, c]
            pb.L = L
            ms = np.flatnonzero(pb.joints == s)
            mo = pb.mo.copy()
            mo[ms] = mo[ms] @ R  # R^T m, row-wise
            pb.mo = mo
            turned[s] = turned.get(s, 0.0) + float(np.degrees(d))
    return turned
