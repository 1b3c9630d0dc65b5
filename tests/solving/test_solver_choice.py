"""The solver a take gets: a placement variant's where the labelling's probe gives the take to the
variant (another lab's placement), the shipped one for every other take, bit for bit as before."""

import os
from dataclasses import replace

import numpy as np
import pytest

from conftest import studio_placed
from romo_blender.body.layouts import load_layout
from romo_blender.body.skeleton import N_BODY
from romo_blender.dev.evaluation.solve import EVAL_SOLVE, pose_errors
from romo_blender.dev.evaluation.subject import truth_capture
from romo_blender.solving.solve import model_path, solve_capture
from romo_blender.solving.solver_choice import solver_variants
from romo_blender.synth.takes import generate_take

PROD = load_layout("production")
needs_solver_variant = pytest.mark.skipif(not solver_variants(PROD), reason="no placement variant holds a solver")


def test_model_path_takes_the_first_folder_holding_the_solver(tmp_path):
    a, b = tmp_path / "variant", tmp_path / "shipped"
    a.mkdir(), b.mkdir()
    (b / "solve_production.onnx").write_bytes(b"x")
    assert model_path("production", [str(a), str(b)])[0] == str(b / "solve_production.onnx")
    (a / "solve_production.onnx").write_bytes(b"x")
    assert model_path("production", [str(a), str(b)]) == (str(a / "solve_production.onnx"),
                                                          str(a / "solve_production.json"))
    assert model_path("production", str(b))[0] == str(b / "solve_production.onnx")
    assert model_path("cmu41", [str(a), str(b)])[0] == os.path.join(str(b), "solve_cmu41.onnx")  # the last's


@needs_solver_variant
def test_another_labs_placement_is_solved_by_its_variants_solver_and_better():
    lab = replace(PROD, placement={**PROD.placement, "probability": 1.0})
    take = generate_take(lab, n_frames=240, seed=8300, noise="production")
    cap = truth_capture(take, PROD)
    auto = solve_capture(cap, PROD, EVAL_SOLVE)
    shipped = solve_capture(cap, PROD, EVAL_SOLVE, placement="shipped")
    assert auto.metrics["solver"] == "wide" and shipped.metrics["solver"] == "shipped"
    e_auto = pose_errors(auto.local_rot, auto.joint_positions, take.truth)[0][:, :N_BODY].mean()
    e_shipped = pose_errors(shipped.local_rot, shipped.joint_positions, take.truth)[0][:, :N_BODY].mean()
    assert e_auto < 0.8 * e_shipped, (e_auto, e_shipped)


@needs_solver_variant
def test_a_studio_placed_take_keeps_the_shipped_solve_bit_for_bit():
    take = generate_take(studio_placed(PROD), n_frames=120, seed=8302, noise="production")
    cap = truth_capture(take, PROD)
    auto = solve_capture(cap, PROD, EVAL_SOLVE)
    shipped = solve_capture(cap, PROD, EVAL_SOLVE, placement="shipped")
    assert auto.metrics["solver"] == "shipped"
    np.testing.assert_array_equal(auto.rotations, shipped.rotations)
    np.testing.assert_array_equal(auto.root_translation, shipped.root_translation)


@needs_solver_variant
def test_a_subject_solve_of_another_labs_take_uses_the_variants_solver():
    from romo_blender.io.subject_file import SubjectFile
    from romo_blender.solving.hybrid_ik import truth_skeleton
    lab = replace(PROD, placement={**PROD.placement, "probability": 1.0})
    take = generate_take(lab, n_frames=60, seed=8300, noise="production")
    sub = SubjectFile("truth", PROD.name, truth_skeleton(take.truth), take.truth["marker_offsets"])
    res = solve_capture(truth_capture(take, PROD), PROD, EVAL_SOLVE, subject=sub)
    assert res.metrics["solver"] == "wide"
    forced = solve_capture(truth_capture(take, PROD), PROD, EVAL_SOLVE, subject=sub, placement="shipped")
    assert forced.metrics["solver"] == "shipped"
