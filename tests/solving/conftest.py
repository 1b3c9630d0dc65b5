"""Fixtures of the solving tests."""

import functools

import numpy as np
import pytest

from romo_blender.body.rotations import rotvec_to_matrix
from romo_blender.body.skeleton import forward_kinematics
from romo_blender.solving.hybrid_ik import truth_skeleton
from romo_blender.synth.takes import generate_take


@pytest.fixture(scope="session")
def posed_truth():
    """posed_truth(seed) -> (truth, skeleton, local R, global G, joint positions P) of a clean
    240-frame production take, made once per seed."""
    @functools.lru_cache(maxsize=None)
    def make(seed):
        tr = generate_take("production", n_frames=240, seed=seed, noise="clean").truth
        skel = truth_skeleton(tr)
        R = rotvec_to_matrix(tr["local_rotvecs"].astype(np.float64))
        G, P = forward_kinematics(R, skel.offsets, tr["joint_positions"][:, 0].astype(np.float64))
        return tr, skel, R, G, P
    return make
