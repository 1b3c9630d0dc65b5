"""The refinement's Gauss-Newton step as it was before issue 21, for the bench's baseline row:
a dense Jacobian per frame (rows x unknowns, float32 products) and a dense LU solve of the
damped normal equations. Same steps as solving.normal_equations' tree step to 1e-6."""

import numpy as np

from ...body.rotations import skew
from ...solving import baseline
from .swapped import swapped


def dense_step(x, X, W, P, G, rows, lam, factor=None, couplings=None):
    """baseline.gauss_newton_step, the dense way (the code of 7bb5ac0's fit_chunk: every step
    exact, ``factor`` ignored; ``couplings`` as rows of their own, linearised at this pose)."""
    T, M = W.shape
    axes = [np.flatnonzero(f) for f in rows.free_axes]
    col = np.cumsum([0] + [len(a) for a in axes])
    r0 = 0 if rows.fix_root else 3
    n = r0 + int(col[-1])
    r = (x - X) * W[..., None]
    Jac = np.zeros((T, M, 3, n), dtype=np.float32)
    if not rows.fix_root:
        Jac[:, :, :, :3] = np.eye(3) * W[..., None, None]
    for k, j in enumerate(rows.solved):
        ms = np.flatnonzero(rows.below[:, j])
        d = x[:, ms] - P[:, j][:, None]
        blk = (-skew(d) @ G[:, j][:, None])[..., axes[k]]
        Jac[:, ms, :, r0 + col[k]:r0 + col[k + 1]] = blk * W[:, ms, None, None]
    Jf, rf = Jac.reshape(T, M * 3, n), r.reshape(T, -1)
    if couplings is not None:
        lin, tie = couplings
        if lin is None:  # a chord step: this dense step is always exact
            raise ValueError("dense_step takes exact steps only")
        Jc = np.zeros((T, len(lin.child), n), dtype=np.float32)
        pos = {j: k for k, j in enumerate(rows.solved)}
        for i, (c, p) in enumerate(zip(lin.child, lin.parent)):
            for j, a in ((c, lin.a_child), (p, lin.a_parent)):
                k = pos[j]
                Jc[:, i, r0 + col[k]:r0 + col[k + 1]] = a[:, i][:, axes[k]]
        Jf, rf = np.concatenate([Jf, Jc], 1), np.concatenate([rf, tie], 1)
    H = np.swapaxes(Jf, 1, 2) @ Jf
    g = (np.swapaxes(Jf, 1, 2) @ rf[..., None].astype(np.float32))[..., 0]
    H[:, np.arange(n), np.arange(n)] += lam * (1.0 + H[:, np.arange(n), np.arange(n)])
    delta = -np.linalg.solve(H.astype(np.float64), g[..., None].astype(np.float64))[..., 0]
    step = np.zeros((T, len(rows.solved), 3))
    for k, a in enumerate(axes):
        step[:, k, a] = delta[:, r0 + col[k]:r0 + col[k + 1]]
    return step, (np.zeros((T, 3)) if rows.fix_root else delta[:, :3]), None


def dense_refinement():
    """The refinement's steps taken the dense way while inside (baseline.gauss_newton_step)."""
    return swapped(baseline, "gauss_newton_step", dense_step)
