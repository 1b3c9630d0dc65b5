"""Synthetic generator: determinism, ground-truth consistency, noise rates, CLI, BVH."""

import os

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.cli import main
from romo_blender.constants import SHARED_DATA
from romo_blender.errors import RomoError
from romo_blender.io.c3d_io import read_c3d
from romo_blender.synth.takes import MotionPool, generate_take, noise_config, occlusion_mask, sample_frames, true_runs

needs_shared = pytest.mark.skipif(not os.path.isdir(SHARED_DATA), reason="needs ../shared/data (real BVH/C3D)")
PROD = load_layout("production")


@pytest.fixture(scope="module")
def take():
    return generate_take("production", 600, seed=11, noise="production")


def test_take_is_deterministic_by_seed(take):
    again = generate_take("production", 600, seed=11, noise="production")
    assert np.array_equal(take.capture.positions, again.capture.positions, equal_nan=True)
    assert np.array_equal(take.truth["point_marker"], again.truth["point_marker"])
    other = generate_take("production", 600, seed=12, noise="production")
    assert not np.allclose(other.truth["markers"], take.truth["markers"])


def test_ground_truth_consistency(take):
    cap, tr = take.capture, take.truth
    pm = tr["point_marker"]
    vis = ~np.isnan(cap.positions[..., 0])
    assert np.array_equal(vis, pm != -2)  # every sample has a truth entry, empty ones none
    assert all(lab.startswith("*") for lab in cap.labels)
    t, c = np.nonzero(pm >= 0)
    dev = np.linalg.norm(cap.positions[t, c] - tr["markers"][t, pm[t, c]], axis=1)
    cfg = noise_config("production")
    assert dev.max() < np.sqrt(3) * max(cfg.shift_beta.values()) + 6 * cfg.measurement_sd
    assert np.median(dev) < 0.002
    # a marker is in at most one column per frame, and never while occluded
    for tt in range(0, 600, 37):
        labs = pm[tt][pm[tt] >= 0]
        assert len(labs) == len(set(labs))
        assert not tr["occluded"][tt, labs].any() or tr["swaps"].size
    assert (pm == -1).any()  # ghosts present and labelled null
    assert tr["joint_positions"].shape == (600, 52, 3) and tr["twist_angles"].shape == (600, 52)


def test_clean_take_points_are_exact_markers():
    tk = generate_take("cmu41", 240, seed=3, noise="clean")
    pm = tk.truth["point_marker"]
    assert ((pm == -2) | (pm >= 0)).all()
    t, c = np.nonzero(pm >= 0)
    assert np.allclose(tk.capture.positions[t, c], tk.truth["markers"][t, pm[t, c]], atol=1e-6)
    assert len(t) == 240 * 41  # nothing missing, no ghosts
    # trajectories are continuous: a column's label is constant without swaps
    assert tk.capture.n_points == 41


def test_truth_joint_positions_match_markers(take):
    from romo_blender.body.rotations import rotvec_to_matrix
    from romo_blender.body.skeleton import attach, forward_kinematics
    tr = take.truth
    R = rotvec_to_matrix(tr["local_rotvecs"].astype(np.float64))
    G, P = forward_kinematics(R, tr["bone_offsets"], tr["joint_positions"][:, 0])
    assert np.allclose(P, tr["joint_positions"], atol=1e-4)
    m = attach(G, P, tr["marker_joints"], tr["marker_offsets"])
    assert np.allclose(m, tr["markers"], atol=1e-4)


@pytest.mark.parametrize("preset,body,hand", [("production", 0.005, 0.06), ("grab", 0.10, 0.29)])
def test_occlusion_rates_and_gap_lengths(preset, body, hand):
    occ = occlusion_mask(PROD, 12000, noise_config(preset), np.random.default_rng(5))
    b = occ[:, PROD.part_markers("body")]
    h = occ[:, np.r_[PROD.part_markers("left_hand"), PROD.part_markers("right_hand")]]
    assert b.mean() == pytest.approx(body, rel=0.3)
    assert h.mean() == pytest.approx(hand, rel=0.15)
    gaps_b = np.array([e - s for m in range(b.shape[1]) for s, e in true_runs(b[:, m])])
    gaps_h = np.array([e - s for m in range(h.shape[1]) for s, e in true_runs(h[:, m])])
    assert gaps_b.max() <= 200 and gaps_h.max() <= 200
    assert (gaps_b <= 10).mean() == pytest.approx(0.6, abs=0.12)
    assert (gaps_h <= 10).mean() == pytest.approx(0.8, abs=0.06)
    assert gaps_h.max() > 50  # heavy tail
    if preset == "grab":
        assert occ.mean() == pytest.approx(0.15, abs=0.02)


@pytest.mark.parametrize("cm", ["0.2", "0.5", "1.0"])
def test_jitter_sweep(cm):
    tk = generate_take("cmu41", 200, seed=1, noise=f"jitter-{cm}")
    pm = tk.truth["point_marker"]
    t, c = np.nonzero(pm >= 0)
    d = tk.capture.positions[t, c] - tk.truth["markers"][t, pm[t, c]]
    a = float(cm) / 100
    assert np.abs(d).max() <= a + 1e-5
    assert d.std() == pytest.approx(a / np.sqrt(3), rel=0.05)
    assert (pm == -1).sum() == 0 and len(t) == 200 * 41


def test_sample_frames_batches():
    rng = np.random.default_rng(0)
    pool = MotionPool(np.random.default_rng(1), size=1200, clip_frames=300)
    b = sample_frames("production", 3000, rng, noise="production", pool=pool)
    n, P = b.labels.shape
    assert n == 3000 and P >= 77 and b.points.dtype == np.float32
    assert np.array_equal(b.mask, b.labels != -2)
    body, hands = PROD.part_markers("body"), np.r_[PROD.part_markers("left_hand"), PROD.part_markers("right_hand")]
    assert 1 - b.visible[:, body].mean() == pytest.approx(0.005, abs=0.002)
    assert 1 - b.visible[:, hands].mean() == pytest.approx(0.06, abs=0.01)
    r, c = np.nonzero(b.labels >= 0)
    dev = np.linalg.norm(b.points[r, c] - b.markers[r, b.labels[r, c]], axis=1)
    assert dev.max() < 0.04
    ghosts = (b.labels == -1).sum(1)
    assert ghosts.max() <= 9 and 0.1 < ghosts.mean() < 1.5  # 0-3 per part per frame
    assert (b.markers[..., 2].min(1) > 0).all()
    clean = sample_frames("cmu41", 500, np.random.default_rng(2), noise="clean", pool=pool)
    r, c = np.nonzero(clean.labels >= 0)
    assert np.allclose(clean.points[r, c], clean.markers[r, clean.labels[r, c]])
    assert clean.mask.sum() == 500 * 41
    # deterministic for a given generator state and pool
    p1 = MotionPool(np.random.default_rng(4), size=600, clip_frames=300)
    p2 = MotionPool(np.random.default_rng(4), size=600, clip_frames=300)
    x = sample_frames("cmu41", 200, np.random.default_rng(9), pool=p1)
    y = sample_frames("cmu41", 200, np.random.default_rng(9), pool=p2)
    assert np.array_equal(x.points, y.points) and np.array_equal(x.labels, y.labels)


def test_synth_cli_writes_c3d_and_truth(tmp_path, capsys):
    out = tmp_path / "take.c3d"
    assert main(["synth", "--layout", "production", "--noise", "production", "--frames", "240",
                 "--seed", "7", "-o", str(out)]) == 0
    cap = read_c3d(str(out))
    tr = np.load(tmp_path / "take.truth.npz")
    assert cap.n_frames == 240 and cap.frame_rate == 120
    assert tr["point_marker"].shape == (240, cap.n_points)
    assert all(lab.startswith("*") for lab in cap.labels)
    t, c = np.nonzero(tr["point_marker"] >= 0)
    assert np.abs(cap.positions[t, c] - tr["markers"][t, tr["point_marker"][t, c]]).max() < 0.04
    assert np.array_equal(np.isnan(cap.positions[..., 0]), tr["point_marker"] == -2)
    assert float(tr["subject_height"]) >= 1.5
    with pytest.raises(SystemExit):
        main(["synth", "--noise", "nope", "-o", str(out)])
    assert main(["synth", "--layout", "nope", "-o", str(out)]) == 2
    assert "unknown layout" in capsys.readouterr().err


def test_bvh_parse_and_retarget_tiny(tmp_path):
    from romo_blender.synth.bvh_motion import bvh_global, load_bvh
    p = tmp_path / "tiny.bvh"
    p.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
                 "Zrotation Yrotation Xrotation\n JOINT Knee\n {\n  OFFSET 0 -10 0\n  CHANNELS 3 Zrotation "
                 "Yrotation Xrotation\n  End Site\n  {\n   OFFSET 0 -10 0\n  }\n }\n}\nMOTION\nFrames: 2\n"
                 "Frame Time: 0.0083333\n1 2 3 0 0 0 0 0 0\n1 2 3 90 0 0 0 0 0\n")
    b = load_bvh(str(p))
    assert b.names == ["Hips", "Knee"] and b.frames.shape == (2, 9) and b.rate == pytest.approx(120, rel=1e-3)
    G, P = bvh_global(b)
    assert np.allclose(P[0, 1], [1, -8, 3])
    assert np.allclose(P[1, 1], [11, 2, 3])  # 90 degrees about Z turns -Y into +X
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0\n")
    with pytest.raises(RomoError):
        load_bvh(str(bad))


@pytest.mark.shared
@needs_shared
def test_cmu_bvh_drives_the_generator():
    from romo_blender.synth.bvh_motion import load_bvh, retarget
    from romo_blender.body.subject import sample_subject
    lay = load_layout("cmu41")
    for name in ("cmu_131_01.bvh", "cmu_131_02.bvh", "cmu_131_03.bvh"):
        rng = np.random.default_rng(0)
        sub = sample_subject(lay, rng, height=1.75)
        m = retarget(load_bvh(os.path.join(SHARED_DATA, "bvh", name)), sub.skeleton, rng=rng, max_frames=300)
        tk = generate_take(lay, m.n_frames, seed=0, noise="clean", motion=m, subject=sub, rate=m.rate)
        mk = tk.truth["markers"]
        names = list(lay.names)
        head = mk[:, names.index("LFHD"), 2]
        feet = mk[:, [names.index("LHEE"), names.index("RHEE")], 2].min(1)
        assert np.isfinite(mk).all()
        assert np.percentile(feet, 10) < 0.12 and feet.min() > -0.05  # on the floor
        assert np.percentile(head, 90) > 1.3
        speed = np.linalg.norm(np.diff(mk, axis=0), axis=2) * m.rate
        assert np.percentile(speed, 99) < 8.0  # no teleporting markers
        d = np.linalg.norm(mk[:, names.index("LFHD")] - mk[:, names.index("RFHD")], axis=1)
        assert d.std() < 1e-6  # rigid pairs stay rigid


@pytest.mark.shared
@needs_shared
def test_eval_synth_runs(tmp_path):
    from argparse import Namespace
    from romo_blender.dev.evaluation import realism as ev
    args = Namespace(c3d=os.path.join(SHARED_DATA, "c3d", "real", "cmu_85_02.c3d"), layout="cmu41", takes=2,
                     frames=600, seed=0, bvh=[], plots="")
    m = ev.run(args)
    assert 0.4 < m["HI_mean"] <= 1.0 and 0 < m["HI_speed"] <= 1


def test_unknown_noise_preset():
    with pytest.raises(RomoError, match="unknown noise preset"):
        noise_config("loud")


def test_acrobatics_turn_the_body_over_and_stay_on_the_floor():
    from romo_blender.synth.motion import DEFAULT_WEIGHTS, acro_weights, procedural_motion
    from romo_blender.body.rotations import rotvec_to_matrix
    from romo_blender.body.skeleton import forward_kinematics, make_skeleton
    sk = make_skeleton()
    inverted = 0
    for seed in range(3):
        m = procedural_motion(480, np.random.default_rng(seed), skeleton=sk, activities=["acro"])
        _, P = forward_kinematics(rotvec_to_matrix(m.rotvec), sk.offsets, m.root_pos)
        inverted += int((rotvec_to_matrix(m.rotvec[:, 0])[:, 2, 2] < -0.5).sum())  # pelvis upside down
        assert P[..., 2].min() > -0.05  # hands, head and back are floor contacts upside down
        assert np.isfinite(m.rotvec).all()
    assert inverted > 60
    # by default there are none: the procedural takes are what they were
    m = procedural_motion(2400, np.random.default_rng(7), skeleton=sk)
    assert (rotvec_to_matrix(m.rotvec[:, 0])[:, 2, 2] > 0).all()
    assert acro_weights(0) is None and acro_weights(0.5)["acro"] > 0
    with pytest.raises(RomoError, match="between 0 and 1"):
        acro_weights(1.0)
    with pytest.raises(RomoError, match="all zero"):
        procedural_motion(10, np.random.default_rng(0), weights=dict.fromkeys(DEFAULT_WEIGHTS, 0))


def test_fingers_move_in_their_anatomical_axes_only():
    from romo_blender.synth.motion import ACTIVITIES, procedural_motion
    from romo_blender.body.skeleton import JOINT_DOF
    for seed in range(3):  # every activity, the random one included, leaves the hinges hinges
        m = procedural_motion(600, np.random.default_rng(seed), activities=ACTIVITIES[:-1])
        assert np.abs(m.rotvec[:, ~JOINT_DOF]).max() == 0.0
        assert np.abs(m.rotvec[:, JOINT_DOF.all(1)]).max() > 0.1


def test_hard_poses_kick_cross_lie_and_hold():
    """The opt-in pose families do what they say: a kicking foot rises above the hips, a crossed
    leg's ankle passes the other, lying puts the trunk near horizontal and the pelvis low, a
    static calibration pose holds the arms raised."""
    from romo_blender.body.rotations import rotvec_to_matrix
    from romo_blender.body.skeleton import JOINT_INDEX as J, forward_kinematics, make_skeleton
    from romo_blender.synth.motion import opt_in_weights, procedural_motion
    sk = make_skeleton()

    def joints(activity, seed=3):
        m = procedural_motion(600, np.random.default_rng(seed), activities=[activity])
        return forward_kinematics(rotvec_to_matrix(m.rotvec), sk.offsets, m.root_pos)

    G, P = joints("kick")
    assert max(P[:, J["left_ankle"], 2].max(), P[:, J["right_ankle"], 2].max()) > P[:, J["pelvis"], 2].max()
    G, P = joints("crossturn")
    across = np.einsum("tji,tj->ti", G[:, 0], P[:, J["left_ankle"]] - P[:, J["right_ankle"]])[:, 0]
    assert across.min() < 0  # the left ankle to the right of the right one (template: left = +x)
    G, P = joints("lying")
    up = P[:, J["head"]] - P[:, J["pelvis"]]
    tilt = np.degrees(np.arccos(up[:, 2] / np.linalg.norm(up, axis=1)))
    assert tilt.max() > 70 and P[:, J["pelvis"], 2].min() < 0.3
    def arms(activity):  # how far the elbows hang below the shoulders, and the wrists' speed
        G, P = joints(activity)
        drop = [P[:, J[f"{s}_shoulder"], 2] - P[:, J[f"{s}_elbow"], 2] for s in ("left", "right")]
        speed = np.linalg.norm(np.diff(P[:, [J["left_wrist"], J["right_wrist"]]], axis=0), axis=-1) * 120
        return np.median(drop), np.median(speed)
    (held, still), (hang, _) = arms("static"), arms("idle")  # a calibration pose: arms raised, held
    assert held < hang - 0.05 and still < 0.5
    w = opt_in_weights(0.1, 0.3)
    assert set(w) == {"acro", "kick", "crossturn", "lying", "static"} and np.isclose(w["kick"], w["static"])


@pytest.mark.parametrize("frames", [2, 3, 7])
def test_very_short_takes_are_made(frames):
    """A take shorter than the root path's smoothing kernel (7 frames) keeps its length."""
    from romo_blender.synth.takes import generate_take
    take = generate_take("cmu41", n_frames=frames, seed=1)
    assert take.capture.n_frames == frames and take.truth["joint_positions"].shape[0] == frames
