"""The refinement's tree-structured Gauss-Newton step against a dense one built from a
finite-difference Jacobian (no bpy, no models)."""

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.body.rotations import matrix_to_rotvec, rotvec_to_matrix
from romo_blender.body.skeleton import JOINT_DOF, attach, forward_kinematics, make_skeleton, project_dof
from romo_blender.solving.baseline import fit_chunk

LAM = 1e-2


def _problem(seed, T=2):
    rng = np.random.default_rng(seed)
    layout = load_layout("production")
    skel = make_skeleton()
    J = skel.n_joints
    L = rotvec_to_matrix(rng.normal(0, 0.3, (T, J, 3)))
    root = rng.normal(0, 1.0, (T, 3))
    joints = np.asarray(layout.joints)
    mo = rng.normal(0, 0.03, (len(joints), 3))
    G, P = forward_kinematics(L, skel.offsets, root, skel.parents)
    X = attach(G, P, joints, mo) + rng.normal(0, 0.01, (T, len(joints), 3))
    W = rng.choice([0.0, 0.5, 1.0], (T, len(joints)), p=[0.2, 0.3, 0.5])
    targets = P + rng.normal(0, 0.02, P.shape)
    return skel, joints, mo, root, L, X, W, targets


def _dense_step(skel, joints, mo, root, L, X, W, targets, jw, dof, with_root=True, couplings=()):
    """One LM step from a central-difference Jacobian over the root translation and every
    joint's free local axes (the joint targets move with their strict ancestors only;
    ``couplings`` fit_chunk's, as rows on the local rotation vectors)."""
    T, J = L.shape[:2]
    cols = [("root", k) for k in range(3) if with_root] + [(j, k) for j in range(J) for k in range(3) if dof[j, k]]

    def residuals(t, delta):
        r0, Lt = root[t].copy(), L[t].copy()
        for (c, k), d in zip(cols, delta):
            if c == "root":
                r0[k] += d
            else:
                v = np.zeros(3)
                v[k] = d
                Lt[c] = Lt[c] @ rotvec_to_matrix(v)
        G, P = forward_kinematics(Lt[None], skel.offsets, r0[None], skel.parents)
        x = attach(G, P, joints, mo)[0]
        prior = ((P[0] - targets[t]) * jw).ravel() if targets is not None else []
        rv = matrix_to_rotvec(Lt)
        ties = [w * (rv[c, ax] - ratio * rv[p, ax]) for c, p, ax, ratio, w in couplings]
        return np.concatenate([((x - X[t]) * W[t][:, None]).ravel(), prior, ties])

    steps = []
    for t in range(T):
        r = residuals(t, np.zeros(len(cols)))
        eps = 1e-6
        Jac = np.stack([(residuals(t, e * eps) - residuals(t, -e * eps)) / (2 * eps) for e in np.eye(len(cols))], 1)
        H = Jac.T @ Jac
        H[np.diag_indices_from(H)] += LAM * (1.0 + np.diag(H))
        steps.append(-np.linalg.solve(H, Jac.T @ r))
    Lnew = L.copy()
    rnew = root.copy()
    for t, delta in enumerate(steps):
        v = np.zeros((J, 3))
        for (c, k), d in zip(cols, delta):
            if c == "root":
                rnew[t, k] += d
            else:
                v[c, k] = d
        Lnew[t] = L[t] @ rotvec_to_matrix(v)
    return rnew, Lnew


@pytest.mark.parametrize("hinged", [False, True])
def test_tree_step_is_the_dense_gauss_newton_step(hinged):
    skel, joints, mo, root, L, X, W, targets = _problem(3 if hinged else 4)
    dof = JOINT_DOF if hinged else np.ones((skel.n_joints, 3), bool)
    jw = 0.5
    r_ref, L_ref = _dense_step(skel, joints, mo, root, L, X, W, targets, jw, dof)
    r, Lout, _ = fit_chunk(X, W, skel, joints, mo, root.copy(), L.copy(), iters=1, lam=LAM, joint_targets=targets,
                           joint_weight=jw, dof=dof if hinged else None)
    if hinged:
        L_ref = project_dof(L_ref, dof)
    assert np.abs(Lout - L).max() > 1e-3  # the step moved the pose
    assert np.abs(r - r_ref).max() < 1e-6
    assert np.abs(Lout - L_ref).max() < 1e-5


def test_tree_step_with_the_root_fixed_and_some_joints_free():
    skel, joints, mo, root, L, X, W, _ = _problem(5)
    free = np.zeros(skel.n_joints, bool)
    free[[16, 18, 20]] = True  # the left arm: shoulder, elbow, wrist (the hand's markers below)
    dof = np.zeros((skel.n_joints, 3), bool)
    dof[free] = True
    r_ref, L_ref = _dense_step(skel, joints, mo, root, L, X, W, None, 0.0, dof, with_root=False)
    r, Lout, _ = fit_chunk(X, W, skel, joints, mo, root.copy(), L.copy(), iters=1, lam=LAM, free=free, fix_root=True)
    assert np.array_equal(r, root) and np.array_equal(Lout[:, ~free], L[:, ~free])
    assert np.abs(Lout[:, free] - L[:, free]).max() > 1e-3
    assert np.abs(Lout - L_ref).max() < 1e-5


def _finger_couplings(weight):
    from romo_blender.body.skeleton import JOINT_NAMES
    return tuple((JOINT_NAMES.index(f"{s}_{f}3"), JOINT_NAMES.index(f"{s}_{f}2"), 1, 2.0 / 3.0, weight)
                 for s in ("left", "right") for f in ("index", "middle", "ring", "pinky"))


@pytest.mark.parametrize("hinged", [False, True])
def test_coupled_joints_take_the_dense_step(hinged):
    # a finger's end joint tied to its middle joint: the tree's step with the couplings is the
    # dense Gauss-Newton step with them as rows of their own, and the tie changes the step
    skel, joints, mo, root, L, X, W, targets = _problem(8)
    dof = JOINT_DOF if hinged else np.ones((skel.n_joints, 3), bool)
    ties = _finger_couplings(0.05)
    kw = dict(iters=1, lam=LAM, joint_targets=targets, joint_weight=0.5, dof=dof if hinged else None)
    r_ref, L_ref = _dense_step(skel, joints, mo, root, L, X, W, targets, 0.5, dof, couplings=ties)
    r, Lout, _ = fit_chunk(X, W, skel, joints, mo, root.copy(), L.copy(), couplings=ties, **kw)
    _, Lfree, _ = fit_chunk(X, W, skel, joints, mo, root.copy(), L.copy(), **kw)
    if hinged:
        L_ref = project_dof(L_ref, dof)
    assert np.abs(Lout - Lfree).max() > 1e-3
    assert np.abs(r - r_ref).max() < 1e-6
    assert np.abs(Lout - L_ref).max() < 1e-5


def test_coupled_fit_pulls_the_end_joint_toward_the_ratio():
    # every marker seen without noise but the fingertips' (all but gone): the tie decides the
    # end joints, each at the ratio of its middle joint's flexion
    from romo_blender.body.skeleton import JOINT_NAMES
    skel, joints, mo, root, L, _, _, _ = _problem(9, T=3)
    L = project_dof(L, JOINT_DOF)
    G, P = forward_kinematics(L, skel.offsets, root, skel.parents)
    X = attach(G, P, joints, mo)
    ties = _finger_couplings(0.05)
    W = np.where(np.isin(joints, [c for c, *_ in ties]), 1e-4, 1.0)[None].repeat(3, 0)
    _, Lt, _ = fit_chunk(X, W, skel, joints, mo, root.copy(), L.copy(), iters=200, lam=1e-3, dof=JOINT_DOF,
                         couplings=ties)
    rv, rv0 = matrix_to_rotvec(Lt), matrix_to_rotvec(L)
    for c, p, ax, ratio, _ in ties:
        assert np.abs(rv0[:, c, ax] - ratio * rv0[:, p, ax]).max() > 0.05, JOINT_NAMES[c]  # not there at the start
        assert np.abs(rv[:, c, ax] - ratio * rv[:, p, ax]).max() < 1e-3, JOINT_NAMES[c]


def test_the_bench_baseline_takes_the_same_steps():
    from romo_blender.dev.benchmarks.dense_refinement import dense_refinement
    skel, joints, mo, root, L, X, W, targets = _problem(6, T=3)
    args = (X, W, skel, joints, mo, root.copy(), L.copy())
    kw = dict(iters=2, lam=LAM, joint_targets=targets, joint_weight=0.5, dof=JOINT_DOF,
              couplings=_finger_couplings(0.05))
    r, Lt, _ = fit_chunk(*args, **kw)
    with dense_refinement():
        rd, Ld, _ = fit_chunk(*args, **kw)
    assert np.abs(Lt - L).max() > 1e-3
    assert np.abs(Lt - Ld).max() < 1e-5 and np.abs(r - rd).max() < 1e-6


def test_chord_steps_reach_the_same_minimum():
    # chord steps reuse an earlier pose's system with the current gradient: slower steps, the
    # same minimum (a stale gradient would stop elsewhere); compared on the fitted markers,
    # since a marker turning about itself leaves the pose free along that turn
    from romo_blender.body.skeleton import N_BODY
    skel, joints, mo, root, L, X, W, targets = _problem(7, T=3)
    W = np.broadcast_to(joints < N_BODY, W.shape).astype(float)  # the body, every marker seen
    targets[:, N_BODY:] = np.nan
    args = (X, W, skel, joints, mo, root.copy(), L.copy())

    def markers(r, Lr):
        G, P = forward_kinematics(Lr, skel.offsets, r, skel.parents)
        return attach(G, P, joints, mo)

    kw = dict(iters=100, lam=LAM, joint_targets=targets, joint_weight=0.5, free=np.arange(skel.n_joints) < N_BODY)
    exact = markers(*fit_chunk(*args, refresh=1, **kw)[:2])
    chord = markers(*fit_chunk(*args, refresh=4, **kw)[:2])
    short = markers(*fit_chunk(*args, refresh=4, **dict(kw, iters=2))[:2])
    assert np.abs(short - exact).max() > 1e-3  # two steps are not there yet
    assert np.abs(chord - exact).max() < 1e-4


def test_a_chord_step_that_overshoots_is_taken_back():
    # far from the minimum with little damping, a stale system overshoots: the frame goes
    # back and steps exactly, so the fit stays finite and no worse than where it started
    skel, joints, mo, root, L, X, W, targets = _problem(7, T=3)
    start = fit_chunk(X, W, skel, joints, mo, root.copy(), L.copy(), iters=0)[2]
    r, Lc, rms = fit_chunk(X, W, skel, joints, mo, root.copy(), L.copy(), iters=60, lam=1e-3, refresh=4,
                           joint_targets=targets, joint_weight=0.5)
    assert np.isfinite(Lc).all() and np.isfinite(r).all() and rms < start
