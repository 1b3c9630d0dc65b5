"""The armature built from a solved skeleton reproduces the motion it was baked from."""

import importlib

import numpy as np
import pytest

from romo_blender.body.rig import pose_channels, rig_from_skeleton
from romo_blender.body.rotations import rotvec_to_matrix
from romo_blender.body.skeleton import forward_kinematics, make_skeleton

pytestmark = pytest.mark.blender


def ground_truth(frames=30):
    from romo_blender.synth.takes import generate_take
    take = generate_take("production", n_frames=frames, seed=3, noise="clean")
    t = take.truth
    skel = make_skeleton(float(t["subject_height"]))
    skel.offsets = np.asarray(t["bone_offsets"], dtype=np.float64)
    local = rotvec_to_matrix(np.asarray(t["local_rotvecs"], dtype=np.float64))
    root = np.asarray(t["joint_positions"], dtype=np.float64)[:, 0]
    return skel, local, root, np.asarray(t["joint_positions"])


def test_rig_rest_frames_are_rotations():
    bones = rig_from_skeleton(make_skeleton())
    for b in bones:
        np.testing.assert_allclose(b.frame.T @ b.frame, np.eye(3), atol=1e-9)
        direction = (b.tail - b.head) / np.linalg.norm(b.tail - b.head)
        np.testing.assert_allclose(b.frame[:, 1], direction, atol=1e-9)


def test_baked_armature_matches_forward_kinematics(scene):
    import bpy
    arm_mod = importlib.import_module("bl_ext.user_default.romo.operators.armature")
    markers = importlib.import_module("bl_ext.user_default.romo.operators.markers")
    skel, local, root, joints = ground_truth()
    bones = rig_from_skeleton(skel)
    coll = markers.ensure_collection("solve")
    obj = arm_mod.build_armature("RoMo", bones, coll)
    for b in bones:  # Blender's rest frames are exactly the rig's
        np.testing.assert_allclose(np.array(arm_mod.bone_rest_matrix(obj, b.name)), b.frame, atol=1e-4)
    loc, quats = pose_channels(bones, root, local)
    frames = np.arange(1, len(root) + 1, dtype=np.float32)
    arm_mod.bake_pose(obj, bones, frames, loc, quats)
    _, fk_pos = forward_kinematics(local, skel.offsets, root)
    np.testing.assert_allclose(fk_pos, joints, atol=1e-4)
    for t in (0, 17, 29):
        scene.frame_set(int(frames[t]))
        heads = arm_mod.bone_world_heads(obj)
        got = np.array([heads[n] for n in skel.names])
        np.testing.assert_allclose(got, fk_pos[t], atol=1e-4)
