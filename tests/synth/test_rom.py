"""The ROM take: length, every joint through its range, the session's subject, the fingers'
DIP-PIP coupling, and synth --rom."""

import numpy as np
import pytest

from romo_blender.body.rotations import rotvec_to_matrix
from romo_blender.body.skeleton import JOINT_INDEX, JOINT_NAMES
from romo_blender.cli import main
from romo_blender.errors import RomoError
from romo_blender.io.c3d_io import read_c3d
from romo_blender.solving.calibration import MIN_RANGE_DEG, _checked_joints, _left_key, rom_ranges
from romo_blender.body.layouts import load_layout
from romo_blender.synth.motion import DIP_PIP_RATIO, procedural_motion
from romo_blender.synth.rom import rom_motion, rom_take
from romo_blender.synth.takes import generate_take, seed_subject

LAYOUT = load_layout("production")


@pytest.fixture(scope="module")
def rom():
    return rom_take(LAYOUT, seed=4, seconds=24.0)


def test_rom_moves_every_joint_through_its_range(rom):
    assert rom.capture.n_frames == 24 * 120
    ranges = rom_ranges(rotvec_to_matrix(rom.truth["local_rotvecs"].astype(np.float64)))
    short = {JOINT_NAMES[j]: ranges[j] for j in _checked_joints(LAYOUT)
             if ranges[j] < MIN_RANGE_DEG[_left_key(JOINT_NAMES[j])]}
    assert not short  # the calibration's own check finds nothing missing
    rv = np.degrees(rom.truth["local_rotvecs"][:120, 1:])  # the first second: the T-pose
    assert np.abs(rv).max() < 12


def test_rom_is_the_subject_of_its_seed(rom):
    take = generate_take(LAYOUT, 120, seed=4)
    assert np.array_equal(rom.truth["bone_offsets"], take.truth["bone_offsets"])
    assert np.array_equal(rom.truth["marker_offsets"], seed_subject(LAYOUT, 4).marker_offsets)
    other = generate_take(LAYOUT, 120, seed=99, subject=seed_subject(LAYOUT, 4))
    assert np.array_equal(other.truth["marker_offsets"], rom.truth["marker_offsets"])
    assert not np.allclose(other.truth["local_rotvecs"], rom.truth["local_rotvecs"][:120])


def test_distal_joints_follow_the_middle_ones():
    m = procedural_motion(1200, np.random.default_rng(8))
    for side in ("left", "right"):
        for f in ("index", "middle", "ring", "pinky"):
            pip, dip = m.rotvec[:, JOINT_INDEX[f"{side}_{f}2"], 1], m.rotvec[:, JOINT_INDEX[f"{side}_{f}3"], 1]
            bent = np.abs(pip) > np.radians(10)
            ratio = dip[bent] / pip[bent]
            assert np.ptp(ratio) < 1e-9  # one ratio per finger and take, no sway of its own
            assert 0.5 <= ratio[0] <= 0.85 and abs(ratio[0] - DIP_PIP_RATIO) < 0.25


def test_rom_too_short_is_refused():
    with pytest.raises(RomoError, match="at least 2 s"):
        rom_motion(np.random.default_rng(0), seconds=1.0)


def test_synth_rom_cli(tmp_path, capsys):
    out = tmp_path / "rom.c3d"
    assert main(["synth", "--rom", "--frames", "600", "--seed", "5", "-o", str(out)]) == 0
    cap = read_c3d(out)
    assert cap.n_frames == 600
    take = tmp_path / "t.c3d"
    assert main(["synth", "--frames", "120", "--seed", "6", "--subject-seed", "5", "-o", str(take)]) == 0
    a, b = np.load(tmp_path / "rom.truth.npz"), np.load(tmp_path / "t.truth.npz")
    assert np.array_equal(a["marker_offsets"], b["marker_offsets"])  # one performer: a session
    assert main(["synth", "--rom", "--bvh", "x.bvh", "-o", str(tmp_path / "x.c3d")]) == 2
    assert "exclude each other" in capsys.readouterr().err


def test_a_training_pool_holds_rom_poses_at_its_share():
    """train label --rom-share: that share of a MotionPool's poses are ROMs (20-40 s, a pose
    every `spacing` s), drawn from the pool's own stream before its procedural clips."""
    from romo_blender.body.skeleton import make_skeleton
    from romo_blender.synth.takes import MotionPool
    pool = MotionPool(np.random.default_rng(3), size=600, rom_share=0.5)
    pool.draw(1)
    rng = np.random.default_rng(3)
    rom = rom_motion(rng, float(rng.uniform(20.0, 40.0)), 10.0, make_skeleton())
    n = len(rom.rotvec)  # the first ROM's poses (a second one fills the share)
    assert 200 <= n <= 400
    np.testing.assert_allclose(pool.rot[:n], rotvec_to_matrix(rom.rotvec.astype(np.float32)), atol=1e-6)
    plain = MotionPool(np.random.default_rng(3), size=600)
    plain.draw(1)
    assert plain.rot.shape == pool.rot.shape and not np.allclose(plain.rot[:300], pool.rot[:300])
    for bad in (-0.1, 1.0):
        with pytest.raises(RomoError, match="ROM share must be in 0..1"):
            MotionPool(np.random.default_rng(3), rom_share=bad)
