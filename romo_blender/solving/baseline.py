"""Optimisation-based baseline solver (what classic solvers do), for the evaluation.

Per frame, damped Gauss-Newton (Levenberg-Marquardt) fits the root translation and every
joint's local rotation of a given skeleton to the labelled markers, with the markers at
per-take offsets in their joints' frames. Jacobians are analytic: a local update
``R_j <- R_j exp(d)`` moves a point x below joint j by ``(G_j d) x (x - p_j)``; each step
is solved along the tree from the rows' moments (normal_equations), never as a dense system.

Vectorised over the frames of a chunk; chunks run in time order, each warm-started from
the previous chunk's last pose (the first from the rest pose turned onto the pelvis
markers). After a pass the per-take marker offsets are re-calibrated (closed form: mean
of each marker in its joint's frame) and the take is fitted again.
"""

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..blas import single_thread_blas
from ..body.layouts import Layout, load_layout
from ..body.rotations import kabsch, matrix_to_rotvec, right_jacobian_inv, rotvec_to_matrix
from ..body.skeleton import N_BODY, Skeleton, attach, clamp_rotations, forward_kinematics, project_joint
from .normal_equations import LinearCouplings, host_gradients, host_quadratics, tree_factor, tree_solve


# Threads for the refinement's chunks: numpy releases the GIL in the batched products and
# solves, so two chunks run side by side (each with single-threaded BLAS).
REFINE_THREADS = 2
REFINE_CHUNK = 2000  # frames per chunk at most: 2,400 frames in 1.55 s as 2 x 1,200, 1.80 s as 4 x 600
REFINE_MIN_SPAN = 200  # frames a thread needs to pay for itself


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


@dataclass
class Rows:
    """How a chunk's residual rows ride the skeleton, for its Gauss-Newton steps."""

    below: np.ndarray  # bool [R, J]: the joints each row moves with
    slot: np.ndarray  # [R] each row's host in ``order`` (len(order): the world, the root translation only)
    order: np.ndarray  # the joints the rows ride and those between them and the unknowns, parents first
    parents: np.ndarray
    solved: np.ndarray  # the joints solved for
    free_axes: np.ndarray  # bool [len(solved), 3]
    fix_root: bool


def gauss_newton_step(x, X, W, P, G, rows: Rows, lam, factor=None, couplings=None):
    """One damped step: (local rotation vectors [T, len(solved), 3], root translation [T, 3],
    the system's factor). ``factor``: an earlier pose's, to take a chord step with (the
    gradient of this pose, that pose's curvature); None: this pose's, the exact step.
    ``couplings``: (LinearCouplings at this pose, their rows [T, K]) or None."""
    lin, r = couplings if couplings is not None else (None, None)
    if factor is None:
        Lam, b, moments = host_quadratics(x, X, W, rows.slot, len(rows.order) + 1)
        factor = tree_factor(Lam, moments, rows.parents, rows.order, rows.solved, P, G, lam, rows.free_axes,
                             not rows.fix_root, lin)
    else:
        b = host_gradients(x, X, W, rows.slot, len(rows.order) + 1)
    return tree_solve(factor, b, P, G, r) + (factor,)


class JointCouplings:
    """Rows ``w (rv_child[axis] - ratio rv_parent[axis])`` on local rotation vectors (a
    finger's end joint flexing with its middle joint), for fit_chunk's steps and cost."""

    def __init__(self, couplings):
        child, parent, axis, ratio, weight = zip(*couplings)
        self.child, self.parent, self.axis = np.array(child), np.array(parent), np.array(axis)
        self.ratio, self.weight = np.array(ratio, dtype=np.float64), np.array(weight, dtype=np.float64)

    def at(self, L):
        """(rows [T, K], the two joints' rotation vectors [T, K, 3] each) at local rotations L
        [T, J, 3, 3]: the vectors are what ``linearised`` reads at the same pose."""
        k = np.arange(len(self.child))
        rv = matrix_to_rotvec(L[:, self.child]), matrix_to_rotvec(L[:, self.parent])
        return self.weight * (rv[0][:, k, self.axis] - self.ratio * rv[1][:, k, self.axis]), rv

    def linearised(self, rv):
        """normal_equations.LinearCouplings at the pose whose rotation vectors ``at`` gave:
        each row's gradient in the two joints' local turns."""
        k = np.arange(len(self.child))
        jc = right_jacobian_inv(rv[0])[:, k, self.axis]  # [T, K, 3]
        jp = right_jacobian_inv(rv[1])[:, k, self.axis]
        w = self.weight[:, None]
        return LinearCouplings(self.child, self.parent, w * jc, -(w * self.ratio[:, None]) * jp)


def fit_chunk(X, W, skel: Skeleton, joints, mo, root, L, iters=8, lam=1e-2, joint_targets=None,
              joint_weight=0.0, free=None, fix_root=False, dof=None, refresh=1, limited=None, couplings=()):
    """LM iterations on a chunk: X [T, M, 3] markers, W [T, M] weights (0 = missing),
    root [T, 3], L [T, J, 3, 3] initial pose. ``joint_targets`` [T, J, 3] adds residuals
    ``joint_weight * (p_j - target_j)`` (a prior that keeps the joints where an estimate
    put them). ``free`` [J] bool: the joints that may turn (default all); ``fix_root``
    keeps the root translation; ``dof`` [J, 3] bool: the local axes each joint turns
    about (default all; joints with fewer are kept on them, e.g. finger hinges). ``refresh``:
    the system is rebuilt every ``refresh`` iterations, the steps between are chord steps
    (this pose's gradient through the last rebuilt system; 1: every step exact). A frame a
    chord step made worse takes it back and an exact step instead: far from the minimum a
    stale system can overshoot (acrobatic takes did, to NaN, without this). ``limited`` [J]
    bool: joints kept in their limit boxes (``skel.limit_lo`` / ``limit_hi``), at the start
    and after every step: two markers on a finger cannot tell a finger bent backwards and
    sideways from one bent as fingers bend, and from a bad start the fit found the former.
    ``couplings``: rows (child joint, its parent, local axis, ratio, weight) pulling the
    child's rotation vector's axis component toward ratio x the parent's (those of joints
    solved here; the others are dropped). Returns (root, L, rms marker residual)."""
    J = skel.n_joints
    parents = np.asarray(skel.parents)
    anc = _ancestors(parents, np.arange(J))  # [J, J]: joint k is joint j or an ancestor of it
    A = anc[joints]
    if joint_targets is not None:  # a joint's position moves with its strict ancestors
        Aj = anc & ~np.eye(J, dtype=bool)
        A = np.concatenate([A, Aj])
        known = np.isfinite(joint_targets).all(-1)  # NaN: no estimate for that joint
        X = np.concatenate([X, np.where(known[..., None], joint_targets, 0.0)], 1)
        W = np.concatenate([W, known * joint_weight], 1)
    rows = (W > 0).any(0)  # residuals that count somewhere in the chunk
    A, X, W = A[rows], X[:, rows], W[:, rows]
    sel = np.flatnonzero(rows)
    n_mark = int((sel < len(joints)).sum())
    joints, mo = joints[sel[:n_mark]], np.asarray(mo)[sel[:n_mark]]
    jsel = sel[n_mark:] - len(rows) + J if joint_targets is not None else None
    used = A.any(0) & (True if free is None else np.asarray(free, bool))  # joints that move a residual
    ju = np.flatnonzero(used)
    dof = np.ones((J, 3), bool) if dof is None else np.asarray(dof, bool)
    constrained = [j for j in ju if not dof[j].all()]
    # each row rides a host: a marker its joint, a joint target the joint's parent (-1: the world)
    host_joint = np.concatenate([joints, parents[jsel] if joint_targets is not None else []]).astype(int)
    # the steps read only rows that move an unknown, on the hosts between them and the unknowns
    moves = A[:, ju].any(1) | (not fix_root)
    hosts = A[moves].any(0)
    if fix_root:  # nothing above the top solved joints moves: their quadratics go nowhere
        hosts &= anc[:, ju].any(1)
    order = np.flatnonzero(hosts)
    host = host_joint[moves]
    slot = np.where(host >= 0, np.searchsorted(order, host), len(order))
    rows = Rows(A[moves], slot, order, parents, ju, dof[ju], fix_root)
    solved = set(ju.tolist())
    coupled = [c for c in couplings if c[0] in solved and c[1] in solved and parents[c[0]] == c[1]]
    tied = JointCouplings(coupled) if coupled else None

    def pose(L, root):
        G, P = forward_kinematics(L, skel.offsets, root, skel.parents)
        x = attach(G, P, joints, mo)  # [T, M, 3]
        if joint_targets is not None:
            x = np.concatenate([x, P[:, jsel]], 1)
        cost = (((x - X) * W[..., None]) ** 2).sum((1, 2))
        tie = None if tied is None else tied.at(L)  # (rows, rotation vectors)
        return G, P, x, cost if tie is None else cost + (tie[0] ** 2).sum(1), tie

    boxed = [] if limited is None else [j for j in ju if limited[j]]

    def keep_in_boxes(L):
        if boxed:
            L[:, boxed] = clamp_rotations(L[:, boxed], skel.limit_lo[boxed], skel.limit_hi[boxed])
        return L
    if boxed:
        L = keep_in_boxes(np.array(L, dtype=np.float64))
    factor, chord, last = None, False, None
    G, P, x, cost, tie = pose(L, root)
    for it in range(iters + 1):
        if chord:  # a frame whose cost a chord step raised takes it back, and an exact step next
            worse = cost > last[2] * (1 + 1e-12) + 1e-18
            if worse.any():
                L, root = np.where(worse[:, None, None, None], last[0], L), np.where(worse[:, None], last[1], root)
                G, P, x, cost, tie = pose(L, root)
                factor = None
        if it == iters:
            break
        chord = factor is not None and it % refresh != 0
        last = (L, root, cost)
        ties = None if tied is None else (None if chord else tied.linearised(tie[1]), tie[0])
        step, root_step, factor = gauss_newton_step(x[:, moves], X[:, moves], W[:, moves], P, G, rows, lam,
                                                    factor if chord else None, ties)
        if not fix_root:
            root = root + root_step
        L = L.copy()
        L[:, ju] = L[:, ju] @ rotvec_to_matrix(step)
        for j in constrained:  # a step about free axes leaves a second-order turn about the others
            L[:, j] = project_joint(L[:, j], dof[j])
        L = keep_in_boxes(L)
        G, P, x, cost, tie = pose(L, root)
    m0 = len(joints)
    res = np.linalg.norm(x[:, :m0] - X[:, :m0], axis=-1)
    w = W[:, :m0] > 0
    rms = float(np.sqrt((res ** 2 * w).sum() / max(w.sum(), 1)))
    return root, L, rms


def refine(markers, measured, layout, skel: Skeleton, root, local_rot, marker_offsets, joint_targets=None,
           joint_weight=0.3, iters=4, chunk=REFINE_CHUNK, finger_iters=None, dof=None, refresh=(1, 1),
           limited=None, couplings=()):
    """A few LM iterations from a given solve (e.g. the hybrid IK's) on the measured
    markers at calibrated offsets, optionally held near ``joint_targets`` [T, J, 3]
    (``finger_iters`` for the fingers' pass; default ``iters``; ``dof``, ``limited`` and
    ``couplings`` as fit_chunk's; ``refresh``: the body's pass's and the fingers' fit_chunk refresh)."""
    layout = load_layout(layout) if not isinstance(layout, Layout) else layout
    meas = np.asarray(measured, bool)
    X = np.where(meas[..., None], np.asarray(markers, dtype=np.float64), 0.0)
    W = meas.astype(np.float64)
    joints = np.asarray(layout.joints)
    root, L = np.array(root, dtype=np.float64), np.array(local_rot, dtype=np.float64)
    # body first (hand markers and finger priors left out), then the hands with the rest of
    # the body fixed: two small block problems instead of one large one (5x less work with
    # hands). The wrists turn in both: the finger markers see the hand's roll best, and
    # hinged fingers (dof), which cannot turn about their bones, must not absorb a wrist error.
    fingers = np.zeros(skel.n_joints, bool)
    fingers[N_BODY:] = True
    hands = fingers.copy()
    hands[np.asarray(skel.parents)[N_BODY:]] = True
    hand_m = np.array([p != "body" for p in layout.parts])
    hand_pass_m = hand_m | hands[joints]
    passes = [(~fingers, ~hand_m, False, iters, refresh[0])] + \
        ([(hands, hand_pass_m, True, iters if finger_iters is None else finger_iters, refresh[1])]
         if hand_m.any() else [])
    # as many equal spans of <= chunk frames as keep every thread busy to the end; a short
    # take on one thread (61 frames: 0.10 s on one, 0.25 s on two fighting over the GIL)
    threads = max(1, min(REFINE_THREADS, len(X) // REFINE_MIN_SPAN))
    n_spans = threads * -(-len(X) // (threads * chunk))
    edges = np.linspace(0, len(X), n_spans + 1).round().astype(int)
    spans = [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    with single_thread_blas(), ThreadPoolExecutor(max(1, min(threads, len(spans)))) as pool:
        for free, mk, fix, n_iter, every in passes:
            Wp = W * mk
            jt = None
            if joint_targets is not None:
                jt = np.where(free[None, :, None], joint_targets, np.nan)

            def fit(span, Wp=Wp, jt=jt, free=free, fix=fix, n_iter=n_iter, every=every):
                a, b = span
                return fit_chunk(X[a:b], Wp[a:b], skel, joints, marker_offsets, root[a:b], L[a:b], n_iter,
                                 joint_targets=None if jt is None else jt[a:b], joint_weight=joint_weight,
                                 free=free, fix_root=fix, dof=dof, refresh=every, limited=limited,
                                 couplings=couplings)

            # chunks are independent (no warm start across them): same result on any thread count
            for (a, b), (r, l, _) in zip(spans, list(pool.map(fit, spans))):
                root[a:b], L[a:b] = r, l
    return root, L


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
        from ..body.subject import place_markers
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
