"""Hybrid IK: exact recovery from true joints and twists, FK correction, quaternions."""

import numpy as np
import pytest

from romo_blender.body.rotations import (continuous_quaternions, kabsch, matrix_to_quaternion, quaternion_to_matrix,
                                         rotation_error_deg, rotvec_to_matrix)
from romo_blender.body.skeleton import LEFT_HAND, end_site_positions
from romo_blender.solving.hybrid_ik import skeleton_from_offsets, solve_ik


@pytest.fixture
def take(posed_truth):
    tr, skel, R, G, P = posed_truth(5)
    return skel, R, G, P, tr["twist_angles"].astype(np.float64)


def test_recovers_rotations_from_true_joints_and_twist(take):
    skel, R, G, P, tw = take
    E = end_site_positions(skel, G, P)
    for fk in (True, False):
        res = solve_ik(P, skel, tw, E, fk_correction=fk)
        assert rotation_error_deg(res.local_rot, R).max() < 1e-3
        assert np.abs(res.joint_pos - P).max() < 1e-6
        assert np.abs(res.root_pos - P[:, 0]).max() < 1e-9


def test_leaves_without_end_sites_keep_twist_only(take):
    skel, R, G, P, tw = take
    res = solve_ik(P, skel, tw)
    err = rotation_error_deg(res.local_rot, R).mean(0)
    non_leaf = [j for j in range(52) if j in set(skel.parents.tolist())]
    assert err[non_leaf].max() < 1e-3  # every joint with a child is still exact
    assert np.abs(res.joint_pos - P).max() < 1e-6  # leaves do not move joints


def test_fk_correction_reduces_error_accumulation(take):
    skel, R, G, P, tw = take
    rng = np.random.default_rng(0)
    noisy = P + rng.uniform(-0.01, 0.01, P.shape)
    E = end_site_positions(skel, G, P)
    err = {}
    for fk in (True, False):
        res = solve_ik(noisy, skel, tw, E, fk_correction=fk)
        err[fk] = np.linalg.norm(res.joint_pos - P, axis=-1).mean()
    assert err[True] < err[False]
    # corrected FK positions stay within the jitter of their targets
    assert err[True] < 0.012


def test_kabsch_and_quaternions():
    rng = np.random.default_rng(1)
    Rt = rotvec_to_matrix(rng.normal(0, 1.5, (50, 3)))
    src = rng.normal(size=(4, 3))
    dst = np.einsum("tij,kj->tki", Rt, src)
    assert np.abs(kabsch(src, dst) - Rt).max() < 1e-9
    q = matrix_to_quaternion(Rt)
    assert (q[:, 0] >= 0).all() and np.allclose(np.linalg.norm(q, axis=-1), 1)
    assert np.abs(quaternion_to_matrix(q) - Rt).max() < 1e-9
    qc = continuous_quaternions(q)
    assert (np.sum(qc[1:] * qc[:-1], -1) >= 0).all()
    assert np.abs(quaternion_to_matrix(qc) - Rt).max() < 1e-9


def test_skeleton_from_per_frame_offsets(take):
    skel = take[0]
    per_frame = skel.offsets[None] + np.random.default_rng(2).normal(0, 1e-3, (100, 52, 3))
    est = skeleton_from_offsets(per_frame)
    assert np.abs(est.offsets - skel.offsets).max() < 1e-3
    assert abs(est.height - skel.height) < 0.1
    assert est.end_offsets.shape == skel.end_offsets.shape
    assert len(LEFT_HAND) == 15
