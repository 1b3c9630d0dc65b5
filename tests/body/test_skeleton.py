"""Template skeleton: FK against hand-computed poses, limits, swing/twist, rotations."""

import numpy as np
import pytest

from romo_blender.body.rotations import matrix_to_rotvec, rotation_between, rotvec_to_matrix
from romo_blender.body.skeleton import (JOINT_INDEX as J, JOINT_NAMES, LIMIT_HI, LIMIT_LO, N_JOINTS, PARENTS,
                                        clamp_rotations, clamp_rotvec, end_site_positions, forward_kinematics,
                                        make_skeleton, mirror_rotvec, swing_twist, twist_angle, twist_matrix,
                                        within_limits)
from romo_blender.errors import RomoError


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _pose(**rot):
    R = np.broadcast_to(np.eye(3), (1, N_JOINTS, 3, 3)).copy()
    for name, m in rot.items():
        R[0, J[name]] = m
    return R


def test_topology_is_smplh():
    assert N_JOINTS == 52 and len(JOINT_NAMES) == 52
    assert JOINT_NAMES[:4] == ["pelvis", "left_hip", "right_hip", "spine1"]
    assert JOINT_NAMES[22] == "left_index1" and JOINT_NAMES[37] == "right_index1"
    assert all(p < j for j, p in enumerate(PARENTS))
    assert PARENTS[J["head"]] == J["neck"] and PARENTS[J["left_thumb1"]] == J["left_wrist"]


def test_rest_pose_proportions_and_end_sites():
    sk = make_skeleton(1.80)
    G, P = forward_kinematics(_pose(), sk.offsets, sk.offsets[:1])
    assert np.allclose(P[0], sk.rest_positions())
    ends = end_site_positions(sk, G, P)[0]
    head_top = ends[sk.end_names.index("head_top")]
    assert head_top[2] == pytest.approx(1.80, abs=0.01)
    toe = ends[sk.end_names.index("left_toe_tip")]
    assert toe[1] < P[0, J["left_ankle"], 1] and abs(toe[2]) < 0.03  # forward is -Y, on the floor
    assert P[0, J["left_shoulder"], 0] > 0 > P[0, J["right_shoulder"], 0]  # left is +X
    assert np.allclose(make_skeleton(1.5).offsets * 1.8 / 1.5, sk.offsets)


def test_fk_hand_computed_arm_and_knee():
    sk = make_skeleton(1.75)
    rest = sk.rest_positions()
    # lower the left arm by 90 degrees about +Y (shoulder) and bend the elbow 90 degrees (-Z)
    R = _pose(left_shoulder=_ry(np.pi / 2), left_elbow=_rz(-np.pi / 2), left_knee=_rx(np.pi / 2))
    _, P = forward_kinematics(R, sk.offsets, rest[:1])
    sh = rest[J["left_shoulder"]]
    up = sk.offsets[J["left_elbow"]]
    fo = sk.offsets[J["left_wrist"]]
    elbow = sh + _ry(np.pi / 2) @ up
    wrist = elbow + _ry(np.pi / 2) @ _rz(-np.pi / 2) @ fo
    assert np.allclose(P[0, J["left_elbow"]], elbow)
    assert np.allclose(P[0, J["left_wrist"]], wrist)
    assert P[0, J["left_elbow"], 2] < sh[2] - 0.25  # hangs down
    knee = rest[J["left_knee"]]
    ankle = knee + _rx(np.pi / 2) @ sk.offsets[J["left_ankle"]]
    assert np.allclose(P[0, J["left_ankle"]], ankle)
    assert P[0, J["left_ankle"], 1] > knee[1] + 0.3  # knee flexion sends the shank backwards (+Y)


def test_fk_root_rotation_and_per_frame_offsets():
    sk = make_skeleton()
    R = np.concatenate([_pose(), _pose(pelvis=_rz(np.pi / 2))])
    root = np.array([[0, 0, 1.0], [1.0, 2.0, 1.0]])
    off = np.stack([sk.offsets, sk.offsets * 1.1])
    _, P = forward_kinematics(R, off, root)
    rel0 = P[0] - root[0]
    rel1 = P[1] - root[1]
    assert np.allclose(rel1, (rel0 * 1.1) @ _rz(np.pi / 2).T)
    P32 = forward_kinematics(R.astype(np.float32), off, root)[1]
    assert P32.dtype == np.float32 and np.allclose(P32, P, atol=1e-5)


def test_limits_mirror_and_clamp():
    l, r = J["left_shoulder"], J["right_shoulder"]
    lo_m = np.minimum(mirror_rotvec(LIMIT_LO[l]), mirror_rotvec(LIMIT_HI[l]))
    assert np.allclose(LIMIT_LO[r], lo_m)
    rv = np.zeros((2, N_JOINTS, 3))
    rv[0, J["left_knee"]] = [3.0, 0, 0]  # beyond full flexion
    rv[1, J["left_knee"]] = [-0.5, 0, 0]  # hyperextension
    c = clamp_rotvec(rv)
    assert c[0, J["left_knee"], 0] == pytest.approx(LIMIT_HI[J["left_knee"], 0])
    assert c[1, J["left_knee"], 0] == 0.0
    assert within_limits(c).all() and not within_limits(rv).all()
    R = clamp_rotations(rotvec_to_matrix(rv))
    assert np.allclose(matrix_to_rotvec(R), c, atol=1e-9)
    assert np.allclose(clamp_rotations(rotvec_to_matrix(np.zeros((N_JOINTS, 3)))), np.eye(3))


def test_swing_twist_decomposition():
    rng = np.random.default_rng(3)
    d = np.array([1.0, 0.0, 0.0])
    tw = twist_matrix(0.7, d)
    sw, ang = swing_twist(tw, d)
    assert ang == pytest.approx(0.7) and np.allclose(sw, np.eye(3))
    pure_swing = rotvec_to_matrix(np.array([0.0, 0.4, -0.3]))  # axis perpendicular to d
    assert swing_twist(pure_swing, d)[1] == pytest.approx(0.0, abs=1e-9)
    R = rotvec_to_matrix(rng.normal(size=(50, 3)))
    dirs = rng.normal(size=(50, 3))
    sw, ang = swing_twist(R, dirs)
    recon = sw @ twist_matrix(ang, dirs)
    assert np.allclose(recon, R, atol=1e-9)
    dn = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    assert np.allclose(np.einsum("nij,nj->ni", sw, dn), np.einsum("nij,nj->ni", R, dn))
    assert np.allclose(twist_angle(twist_matrix(ang, dirs), dirs), ang)
    sk = make_skeleton()
    assert np.allclose(sk.bone_axis[J["left_elbow"]], [1, 0, 0])
    assert np.allclose(np.linalg.norm(sk.bone_axis, axis=1), 1)


def test_rotation_helpers():
    rng = np.random.default_rng(0)
    rv = rng.normal(size=(100, 3))
    rv *= (np.minimum(np.linalg.norm(rv, axis=1), 3.0) / np.linalg.norm(rv, axis=1))[:, None]
    assert np.allclose(matrix_to_rotvec(rotvec_to_matrix(rv)), rv, atol=1e-8)
    a, b = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    Rab = rotation_between(a, b)
    out = np.einsum("nij,nj->ni", Rab, a)
    assert np.allclose(out / np.linalg.norm(out, axis=1, keepdims=True), b / np.linalg.norm(b, axis=1, keepdims=True))
    assert np.allclose(rotation_between(np.array([0, 0, 1.0]), np.array([0, 0, -1.0])) @ [0, 0, 1], [0, 0, -1])


def test_bad_skeleton_parameters():
    with pytest.raises(RomoError, match="unknown segment"):
        make_skeleton(1.7, {"tail": 1.2})
    with pytest.raises(RomoError, match="height"):
        make_skeleton(5.0)


def test_joint_dof_projection_keeps_anatomical_rotations_and_drops_the_rest():
    from romo_blender.body.skeleton import JOINT_DOF, project_dof, project_joint
    rng = np.random.default_rng(3)
    hinge, knuckle = J["left_index2"], J["right_middle1"]
    assert JOINT_DOF[hinge].tolist() == [False, True, False] and JOINT_DOF[knuckle].tolist() == [False, True, True]
    assert JOINT_DOF[:22].all()  # the body is free
    assert (JOINT_DOF[J["left_index1"]:J["left_thumb3"] + 1] == JOINT_DOF[J["right_index1"]:]).all()
    # rotations inside the degrees of freedom are kept exactly
    rv = rng.normal(0, 0.6, (50, N_JOINTS, 3)) * JOINT_DOF
    R = rotvec_to_matrix(rv)
    assert np.abs(project_dof(R) - R).max() < 1e-9
    # a hinge keeps the angle about its axis, a knuckle loses its turn about X (the bone)
    assert np.allclose(project_joint(_ry(0.7) @ _rx(0.2), [False, True, False]), _ry(0.7), atol=0.03)
    out = project_joint(_rz(0.4) @ _rx(0.3), [False, True, True])
    assert abs(twist_angle(swing_twist(out, [1.0, 0, 0])[0], [1.0, 0, 0])) < 1e-9
    assert np.allclose(out @ [1.0, 0, 0], _rz(0.4) @ [1.0, 0, 0])  # the bone still points the same way
    free = rotvec_to_matrix(rng.normal(0, 0.5, (4, 3)))
    assert np.allclose(project_joint(free, [True, True, True]), free)
