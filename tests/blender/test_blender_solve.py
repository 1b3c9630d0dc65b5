"""Solve on a truth-labelled take: an armature with baked keys, re-solved in place."""

import numpy as np
import pytest

pytestmark = pytest.mark.blender


def test_solve_bakes_an_armature_and_resolves_in_place(labelled_take, solver_model):
    import bpy
    coll, _, _ = labelled_take
    assert bpy.ops.romo.solve() == {"FINISHED"}
    solved = bpy.data.collections["truth solved"]
    arm = next(o for o in solved.objects if o.type == "ARMATURE")
    assert len(arm.data.bones) == 52
    assert arm.animation_data.action is not None
    name = arm.name
    bpy.context.scene.frame_set(100)
    head = arm.matrix_world @ arm.pose.bones["head"].head
    lfhd = bpy.data.collections["truth labelled"].objects["LFHD"].matrix_world.translation
    assert (head - lfhd).length < 0.2  # the skeleton sits inside the markers
    assert bpy.ops.romo.solve() == {"FINISHED"}
    assert [o.name for o in solved.objects if o.type == "ARMATURE"] == [name]
    # the report shows the solve's numbers (residual, fills, flips, what it left out)
    import json
    assert bpy.ops.romo.show_report() == {"FINISHED"}
    png = bpy.path.abspath(bpy.data.images["RoMo quality truth"].filepath)
    numbers = json.load(open(png[:-len(".png")] + ".json"))
    assert 0 < numbers["marker_residual_mm"] < 20 and numbers["flip_frames"] >= 0
    assert isinstance(numbers["outlier_markers"], dict) and numbers["filled_samples"] >= 0
    page = open(png[:-len("_quality.png")] + "_report.html", encoding="utf-8").read()
    assert f"{numbers['marker_residual_mm']:g} mm" in page and "not solved" not in page


def test_solve_before_label_says_why(scene, tmp_path):
    import bpy
    from conftest import write_raw_c3d
    pts = np.random.default_rng(0).uniform(0, 1000, (20, 3, 3))
    bpy.ops.romo.import_c3d(filepath=str(write_raw_c3d(tmp_path / "raw.c3d", pts, ["A", "B", "C"])))
    with pytest.raises(RuntimeError, match="not labelled"):
        bpy.ops.romo.solve()


@pytest.mark.parametrize("name", ["finger_limits", "finger_coupling"])
def test_finger_settings_reach_the_solve(scene, name):
    import bpy
    settings = bpy.context.scene.romo
    assert getattr(settings, name) and getattr(settings.solve_params(), name)  # on by default
    setattr(settings, name, False)
    assert getattr(settings.solve_params(), name) is False


def test_another_labs_take_is_solved_by_its_placement_variants_solver(scene, tmp_path, solver_model):
    import json
    from dataclasses import replace
    import bpy
    from conftest import import_synthetic_take, truth_label
    from romo_blender.body.layouts import load_layout
    from romo_blender.solving.solver_choice import solver_variants
    from romo_blender.synth.takes import generate_take
    prod = load_layout("production")
    if not solver_variants(prod):
        pytest.skip("no placement variant holds a solver")
    lab = replace(prod, placement={**prod.placement, "probability": 1.0})
    coll, truth = import_synthetic_take(tmp_path, "lab", 0, 0, take=generate_take(lab, 120, seed=8300, noise="production"))
    truth_label(coll, truth)
    assert bpy.ops.romo.solve() == {"FINISHED"}
    assert json.loads(coll["romo_solve_summary"])["solver"] == "wide"
    scene.romo.placement = "shipped"  # the sidebar's Placement forces the shipped networks, the solver's too
    assert bpy.ops.romo.solve() == {"FINISHED"}
    assert json.loads(coll["romo_solve_summary"])["solver"] == "shipped"
