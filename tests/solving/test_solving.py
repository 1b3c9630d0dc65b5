"""Solving pipeline: normalisation frames, the core path with a truth-fed stand-in for the
networks (exact), and the shipped ONNX models end to end (skipped when absent)."""

import os

import numpy as np
import pytest

from conftest import studio_placed
from romo_blender.body.layouts import load_layout
from romo_blender.body.rotations import Y_UP_TO_Z_UP
from romo_blender.body.rotations import quaternion_to_matrix, rotation_error_deg
from romo_blender.body.rotations import rotvec_to_matrix, yaw_matrix
from romo_blender.body.skeleton import JOINT_INDEX, end_site_positions, forward_kinematics
from romo_blender.errors import RomoError
from romo_blender.io.bvh_write import write_result_bvh
from romo_blender.io.capture import Capture
from romo_blender.solving.hybrid_ik import truth_skeleton
from romo_blender.solving.params import SolveParams
from romo_blender.solving.solve import (END_NAMES, body_frame, flip_frames, hand_frame, marker_residuals, model_path,
                                        part_specs, solve_capture, solve_markers)
from romo_blender.synth.bvh_motion import bvh_global, load_bvh
from romo_blender.synth.takes import generate_take


@pytest.fixture
def take(posed_truth):
    return posed_truth(21)


@pytest.mark.parametrize("body", ["yaw", "rigid"])
def test_frames_recover_yaw_and_wrist_rotation(body):
    L = load_layout("production")
    specs = part_specs(L, body)
    for name, spec in specs.items():
        yaw = np.linspace(-3, 3, 7)
        Rt = yaw_matrix(yaw) if spec.frame == "yaw" else rotvec_to_matrix(np.random.default_rng(0).normal(0, 1, (7, 3)))
        x = np.einsum("nij,kj->nki", Rt, spec.rest) + np.array([0.3, -1.0, 0.2])
        vis = np.ones(x.shape[:2], bool)
        vis[:, -1] = False
        R, t = (body_frame if spec.frame == "yaw" else hand_frame)(x, vis, spec)
        assert np.abs(R - Rt).max() < 1e-9
        assert np.abs(t - np.array([0.3, -1.0, 0.2])).max() < 1e-9


class TruthModel:
    """Stands in for SolverModel: 'predicts' the ground truth of a take."""

    def __init__(self, layout, tr, skel, G, P):
        self.layout, self.specs = layout, part_specs(layout)
        self.parts = list(self.specs)
        E = end_site_positions(skel, G, P)
        self.tw, self.off = tr["twist_angles"].astype(np.float64), skel.offsets
        self.pts = {n: np.stack([P[:, JOINT_INDEX[p]] if p in JOINT_INDEX else E[:, END_NAMES.index(p)]
                                 for p in s.points], 1) for n, s in self.specs.items()}

    def predict(self, markers, visible):
        T = len(markers)
        return {n: {"points": self.pts[n], "twist": self.tw[:, s.twist_joints],
                    "offsets": np.broadcast_to(self.off[s.offset_joints], (T, len(s.offset_joints), 3))}
                for n, s in self.specs.items()}


def test_core_pipeline_is_exact_with_true_estimates(take, tmp_path):
    tr, skel, R, G, P = take
    L = load_layout("production")
    model = TruthModel(L, tr, skel, G, P)
    X = tr["markers"].astype(np.float64)
    # no finger coupling: a prior toward the population's DIP/PIP ratio, not this take's
    res = solve_markers(X, np.ones(X.shape[:2], bool), L, model=model, distal_sd_deg=None)
    err = rotation_error_deg(res.local_rot, R)
    assert err[:, 1:].max() < 1e-3 and err[:, 0].max() < 1e-3
    assert np.abs(res.joint_positions - P).max() < 1e-6
    # quaternions (w, x, y, z) are the same rotations, sign-continuous
    assert np.abs(quaternion_to_matrix(res.rotations) - res.local_rot).max() < 1e-9
    assert (np.sum(res.rotations[1:] * res.rotations[:-1], -1) >= 0).all()
    # BVH round trip (Y up, cm)
    res.markers, res.measured = X, np.ones(X.shape[:2], bool)
    path = tmp_path / "take.bvh"
    write_result_bvh(path, res)
    b = load_bvh(path)
    _, Pb = bvh_global(b)
    idx = [b.names.index(n) for n in res.skeleton.names]
    assert np.abs(Pb[:, idx] @ Y_UP_TO_Z_UP.T / 100.0 - P).max() < 1e-4
    assert np.nanmean(marker_residuals(res, L)) < 1e-6
    assert flip_frames(res) == 0


needs_model = pytest.mark.skipif(not os.path.isfile(model_path("production")[0]),
                                 reason="models/solve_production.onnx is absent (python -m romo_blender train solve)")


@needs_model
def test_onnx_solve_of_a_noisy_labelled_take():
    L = load_layout("production")
    tk = generate_take("production", n_frames=360, seed=77, noise="production")
    tr = tk.truth
    X = tr["markers"].copy()
    X[tr["occluded"]] = np.nan
    cap = Capture(positions=X, labels=list(L.names), frame_rate=120.0)
    calls = []
    res = solve_capture(cap, L, progress=lambda done, total: calls.append(done / total))
    assert calls == sorted(calls) and len(calls) >= 3 and calls[-1] == 1.0  # stage by stage: Esc stops between
    T = cap.n_frames
    assert res.rotations.shape == (T, 52, 4) and res.root_translation.shape == (T, 3)
    assert res.offsets.shape == (52, 3)
    assert res.filled.sum() > 0 and not (res.filled & res.measured).any()
    _, P = forward_kinematics(quaternion_to_matrix(res.rotations), res.offsets, res.root_translation)
    assert np.abs(P - res.joint_positions).max() < 1e-6  # constant bone lengths by construction
    e = np.linalg.norm(res.joint_positions - tr["joint_positions"], axis=-1) * 100
    assert e[:, :22].mean() < 3.0 and e[:, 22:].mean() < 3.0
    assert np.nanmean(marker_residuals(res, L)) < 0.02
    assert flip_frames(res) < T * 0.02
    from romo_blender.body.skeleton import project_dof
    assert np.abs(project_dof(res.local_rot) - res.local_rot).max() > 1e-3  # free fingers by default
    hinged = solve_capture(cap, L, SolveParams(finger_hinges=True))
    assert np.abs(project_dof(hinged.local_rot) - hinged.local_rot).max() < 1e-6


def test_mislabelled_markers_are_left_out_of_the_solve():
    L = load_layout("production")
    tk = generate_take("production", n_frames=240, seed=78, noise="clean")
    tr = tk.truth
    X = tr["markers"].copy()
    a, b = L.names.index("LELB"), L.names.index("LFHD")  # labels swapped for half a second
    X[100:160, [a, b]] = X[100:160, [b, a]]
    cap = Capture(positions=X, labels=list(L.names), frame_rate=120.0)
    kept = solve_capture(cap, L, SolveParams(outlier_distance=0))
    cleaned = solve_capture(cap, L)
    assert kept.outliers.sum() == 0 and kept.metrics["outlier_samples"] == 0
    assert cleaned.outliers[100:160, [a, b]].mean() > 0.9
    assert not cleaned.outliers[:90].any() and not cleaned.outliers[170:].any()  # sound frames keep every marker
    assert not cleaned.measured[cleaned.outliers].any()  # left out, filled like gaps
    err = [np.linalg.norm(r.joint_positions[100:160, :22] - tr["joint_positions"][100:160, :22], axis=-1).mean()
           for r in (kept, cleaned)]
    assert err[1] < 0.5 * err[0]
    with pytest.raises(RomoError, match="outlier distance"):
        solve_capture(cap, L, SolveParams(outlier_distance=-1))

    class Stop(Exception):
        pass

    calls = []

    def progress(done, total):  # what a cancelled job's progress does: raise in the worker
        calls.append(done)
        if calls.count(4) > 1:  # past the first solve, inside the outlier passes
            raise Stop

    with pytest.raises(Stop):
        solve_capture(cap, L, progress=progress)


def test_pose_errors_wrist_relative_hand_error():
    """Moving the left wrist and its fingers together costs hand MPJPE but no wrist-relative
    hand error; bending one finger costs both."""
    from romo_blender.dev.evaluation.solve import pose_errors, pose_summary
    from romo_blender.body.rotations import rotvec_to_matrix
    from romo_blender.body.skeleton import JOINT_NAMES
    tk = generate_take("production", n_frames=60, seed=5, noise="clean")
    tr = tk.truth
    R = rotvec_to_matrix(tr["local_rotvecs"].astype(np.float64))
    P = tr["joint_positions"].astype(np.float64).copy()
    left = [j for j, n in enumerate(JOINT_NAMES) if n.startswith("left_") and j >= 22] + [JOINT_NAMES.index("left_wrist")]
    P[:, left] += 0.01
    s = pose_summary(*pose_errors(R, P, tr))
    assert s["hand_mpjpe_cm"] > 0.4 and s["hand_wrist_relative_mpjpe_cm"] < 1e-4
    P[:, JOINT_NAMES.index("left_index3")] += 0.02
    assert pose_summary(*pose_errors(R, P, tr))["hand_wrist_relative_mpjpe_cm"] > 0.05


def test_baseline_fits_markers_on_the_true_skeleton():
    from romo_blender.solving.baseline import fit_take
    L = load_layout("cmu41")
    tr = generate_take("cmu41", n_frames=60, seed=4, noise="clean").truth
    skel = truth_skeleton(tr)
    X = tr["markers"].astype(np.float64)
    root, Lr, mo = fit_take(X, np.ones(X.shape[:2], bool), L, skel, chunk=30)
    _, P = forward_kinematics(Lr, skel.offsets, root)
    e = np.linalg.norm(P - tr["joint_positions"], axis=-1)[:, :22]
    assert e.mean() < 0.02
    assert np.linalg.norm(mo - tr["marker_offsets"], axis=-1).mean() < 0.02


@needs_model
def test_frames_without_markers_hold_the_nearest_pose():
    L = load_layout("production")
    tr = generate_take(studio_placed(L), n_frames=60, seed=8, noise="clean").truth
    X = tr["markers"].astype(np.float64)
    vis = np.ones(X.shape[:2], bool)
    vis[:10] = False
    vis[40:45] = False
    res = solve_markers(np.where(vis[..., None], X, np.nan), vis, L, refine_iters=0)
    assert res.metrics["held_frames"] == 15
    assert np.allclose(res.joint_positions[:10], res.joint_positions[10])
    refined = solve_markers(np.where(vis[..., None], X, np.nan), vis, L)
    assert np.isfinite(refined.rotations).all()
    assert np.abs(refined.joint_positions[:10] - res.joint_positions[:10]).max() < 0.01  # the prior holds them


def test_refinement_keeps_finger_hinges_and_fits_the_markers(take):
    from romo_blender.solving.baseline import refine
    from romo_blender.body.skeleton import JOINT_DOF, N_BODY, attach, project_dof
    tr, skel, R, G, P = take
    L = load_layout("production")
    X, n = tr["markers"][:40].astype(np.float64), 40
    rng = np.random.default_rng(0)
    start = R[:n].copy()  # fingers (and wrists) knocked off by a few degrees, inside their axes
    start[:, N_BODY:] = start[:, N_BODY:] @ rotvec_to_matrix(rng.normal(0, 0.05, (n, 30, 3)) * JOINT_DOF[N_BODY:])
    start[:, 20:22] = start[:, 20:22] @ rotvec_to_matrix(rng.normal(0, 0.03, (n, 2, 3)))
    root = tr["joint_positions"][:n, 0].astype(np.float64)

    def residual(Lr):
        Gr, Pr = forward_kinematics(Lr, skel.offsets, root)
        return np.linalg.norm(attach(Gr, Pr, np.asarray(L.joints), tr["marker_offsets"]) - X, axis=-1).mean()

    _, out = refine(X, np.ones(X.shape[:2], bool), L, skel, root, start, tr["marker_offsets"], iters=8, dof=JOINT_DOF)
    assert np.abs(project_dof(out) - out).max() < 1e-6  # still hinges
    assert residual(out) < 0.2 * residual(start)
    assert rotation_error_deg(out[:, 20:22], R[:n, 20:22]).mean() < rotation_error_deg(start[:, 20:22], R[:n, 20:22]).mean()


def test_ik_projects_fingers_onto_their_axes(take):
    from romo_blender.solving.hybrid_ik import solve_ik
    from romo_blender.body.skeleton import JOINT_DOF, project_dof
    tr, skel, R, G, P = take
    noisy = P + np.random.default_rng(1).normal(0, 0.002, P.shape)  # off-hinge joint estimates
    free = solve_ik(noisy, skel, tr["twist_angles"].astype(np.float64), end_site_positions(skel, G, P))
    hinged = solve_ik(noisy, skel, tr["twist_angles"].astype(np.float64), end_site_positions(skel, G, P), dof=JOINT_DOF)
    assert np.abs(project_dof(free.local_rot) - free.local_rot).max() > 1e-3
    assert np.abs(project_dof(hinged.local_rot) - hinged.local_rot).max() < 1e-6
    assert rotation_error_deg(hinged.local_rot[:, 22:], R[:, 22:]).mean() < \
        rotation_error_deg(free.local_rot[:, 22:], R[:, 22:]).mean()


@needs_model
def test_solve_cli_writes_bvh_and_npz_with_finger_hinges_when_asked(tmp_path, capsys):
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.cli import main
    from romo_blender.body.skeleton import project_dof
    L = load_layout("production")
    tr = generate_take("production", n_frames=120, seed=79, noise="production").truth
    src = tmp_path / "labelled.c3d"
    write_c3d(Capture(positions=tr["markers"], labels=list(L.names), frame_rate=120.0), str(src))
    off_hinge = {}
    for flags in ([], ["--finger-hinges"]):
        out, npz = tmp_path / f"take{len(flags)}.bvh", tmp_path / f"take{len(flags)}.npz"
        assert main(["solve", str(src), "-o", str(out), "--npz", str(npz)] + flags) == 0
        assert out.is_file() and "flip frames" in capsys.readouterr().out
        R = quaternion_to_matrix(np.load(npz)["rotations_wxyz"].astype(np.float64))
        off_hinge[bool(flags)] = np.abs(project_dof(R) - R).max()
    assert off_hinge[True] < 1e-4 < off_hinge[False]


@needs_model
def test_eval_solve_reports_acrobatic_takes_and_rejects_a_bad_share(capsys):
    import json
    from romo_blender.cli import main
    args = ["eval", "solve", "--takes", "1", "--frames", "240", "--no-jitter", "--no-baseline", "--real", "none",
            "--json", "--acro"]
    assert main(args + ["0.5"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert 0 < out["acro_body_mpjpe_cm"] < 5 and out["acro_flip_frames_per_take"] >= 0
    assert main(args + ["1.5"]) == 2
    assert "--acro must be between 0 and 1" in capsys.readouterr().err


def test_refinement_keeps_fingers_in_their_boxes(take):
    """A start with the right hand's fingers bent backwards and sideways (as the free fit found
    on takes whose two finger markers allow it) ends inside the limit boxes with limited
    joints, and nearer the truth than the free fit gets from there."""
    from romo_blender.solving.baseline import refine
    from romo_blender.body.skeleton import FINGER_JOINTS, LIMIT_HI, LIMIT_LO, attach, within_limits
    from romo_blender.body.rotations import matrix_to_rotvec
    tr, skel, R, G, P = take
    L = load_layout("production")
    X, n = tr["markers"][:40].astype(np.float64), 40
    root = tr["joint_positions"][:n, 0].astype(np.float64)
    right = [JOINT_INDEX[f"right_{f}{k}"] for f in ("index", "middle", "ring", "pinky") for k in (2, 3)]
    start = R[:n].copy()
    start[:, right] = start[:, right] @ rotvec_to_matrix(np.array([0.0, 1.2, 0.8]))  # backwards (+Y right) and sideways
    args = (X, np.ones(X.shape[:2], bool), L, skel, root, start, tr["marker_offsets"])
    _, free = refine(*args, iters=8)
    _, boxed = refine(*args, iters=8, limited=FINGER_JOINTS)
    rv = matrix_to_rotvec(boxed)
    assert within_limits(rv[:, FINGER_JOINTS], LIMIT_LO[FINGER_JOINTS], LIMIT_HI[FINGER_JOINTS], tol=1e-6).all()
    assert not within_limits(matrix_to_rotvec(free)[:, right], LIMIT_LO[right], LIMIT_HI[right]).all()
    err = lambda out: rotation_error_deg(out[:, right], R[:n, right]).mean()  # noqa: E731
    assert err(boxed) < 0.5 * err(free)

    def residual(Lr):
        Gr, Pr = forward_kinematics(Lr, skel.offsets, root)
        return np.linalg.norm(attach(Gr, Pr, np.asarray(L.joints), tr["marker_offsets"]) - X, axis=-1).mean()
    assert residual(boxed) < 0.5 * residual(start)


def test_a_take_without_finger_markers_gets_its_hands_from_the_body_network():
    # a body-only capture of a layout with hands: the hand networks would frame their clouds on
    # two wrist markers (a free roll) and turn the wrists at random (111 deg off on this take)
    from romo_blender.solving.solve import markerless_hands
    L = load_layout("production")
    tr = generate_take(studio_placed(L), n_frames=120, seed=8302, noise="clean").truth
    fingers = np.array([p != "body" for p in L.parts])
    X = tr["markers"].astype(np.float64)
    vis = np.ones(X.shape[:2], bool)
    assert markerless_hands(vis, L, ["body", "left_hand", "right_hand"]) == []
    vis[:, fingers] = False
    assert markerless_hands(vis, L, ["body", "left_hand", "right_hand"]) == ["left_hand", "right_hand"]
    res = solve_markers(np.where(vis[..., None], X, np.nan), vis, L)
    wrists = [JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]]
    err = rotation_error_deg(res.local_rot[:, wrists], rotvec_to_matrix(tr["local_rotvecs"][:, wrists].astype(np.float64)))
    assert err.mean() < 20.0, err.mean(0)
    assert flip_frames(res, joints=slice(0, 22)) == 0
    assert np.isfinite(res.rotations).all()


def test_the_report_names_hands_solved_without_finger_markers(tmp_path, capsys):
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.solving.solve import hands_note
    from romo_blender.solving.take_summary import solve_summary
    from romo_blender import cli
    L = load_layout("production")
    tr = generate_take(studio_placed(L), n_frames=60, seed=8302, noise="clean").truth
    X = tr["markers"].astype(np.float64)
    X[:, [i for i, p in enumerate(L.parts) if p == "left_hand"]] = np.nan  # the left hand's markers fell off
    cap = Capture(positions=X.astype(np.float32), labels=list(L.names), frame_rate=120.0)
    res = solve_capture(cap, L)
    assert res.metrics["hands_from_body"] == ["left_hand"]
    assert solve_summary(res, L)["hands_from_body"] == ["left_hand"]
    assert hands_note(res).startswith("no finger markers on the left hand:")
    path = str(tmp_path / "no_left_fingers.c3d")
    write_c3d(cap, path)
    assert cli.main(["solve", path, "-o", str(tmp_path / "out.bvh")]) == 0
    assert "no finger markers on the left hand" in capsys.readouterr().out
    full = solve_capture(Capture(positions=tr["markers"], labels=list(L.names), frame_rate=120.0), L)
    assert full.metrics["hands_from_body"] == [] and hands_note(full) == ""


def test_a_y_up_file_that_declares_z_up_is_solved_upright_with_up_axis_y(tmp_path, capsys):
    # a Y-up lab's file declaring Z up (../shared's vicon53 takes): --up-axis Y reads it upright
    from romo_blender import cli
    from romo_blender.io.c3d_io import write_c3d
    L = load_layout("production")
    tr = generate_take(studio_placed(L), n_frames=60, seed=8302, noise="clean").truth
    X = tr["markers"].astype(np.float64)
    file_xyz = np.stack([X[..., 0], X[..., 2], -X[..., 1]], -1)  # Y up in the file
    path = str(tmp_path / "y_up.c3d")
    write_c3d(Capture(positions=file_xyz.astype(np.float32), labels=list(L.names), frame_rate=120.0), path)
    for axis, upright in (("Y", True), ("auto", False)):
        npz = str(tmp_path / f"{axis}.npz")
        assert cli.main(["solve", path, "-o", str(tmp_path / f"{axis}.bvh"), "--npz", npz, "--up-axis", axis]) == 0
        head_above_root = np.load(npz)["joint_positions"][:, JOINT_INDEX["head"], 2] - tr["joint_positions"][:, 0, 2]
        assert (head_above_root.mean() > 0.4) == upright
    with pytest.raises(SystemExit):
        cli.main(["solve", path, "-o", str(tmp_path / "x.bvh"), "--up-axis", "X"])
    assert "invalid choice: 'X'" in capsys.readouterr().err
