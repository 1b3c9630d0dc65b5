"""Subject calibration in Blender: calibrate from a ROM take, pick the subject, solve another
take of the performer on it; a broken subject file or one of another layout is one report."""

import json
import os

import numpy as np
import pytest

from conftest import import_synthetic_take, studio_placed, truth_label

pytestmark = pytest.mark.blender


def activate(bpy, coll):
    bpy.context.view_layer.active_layer_collection = bpy.context.view_layer.layer_collection.children[coll.name]


def bone_length(arm, child, parent):
    bones = arm.data.bones
    return (bones[child].head_local - bones[parent].head_local).length


def test_calibrate_pick_the_subject_and_solve(scene, tmp_path, solver_model):
    import bpy
    from romo_blender.io.subject_file import load_subject
    from romo_blender.synth.rom import rom_take
    from romo_blender.synth.takes import generate_take, seed_subject
    rom = rom_take("production", seed=31, seconds=10.0)
    rom_coll, rom_truth = import_synthetic_take(tmp_path, "rom", 0, 0, take=rom)
    truth_label(rom_coll, rom_truth)
    activate(bpy, rom_coll)
    path = str(tmp_path / "performer.json")
    assert bpy.ops.romo.calibrate_subject(filepath=path) == {"FINISHED"}
    assert bpy.path.abspath(scene.romo.subject_file) == path  # the Subject field now points at it
    sub = load_subject(path, "production")  # what the operator wrote reads back
    take = generate_take("production", 240, seed=32, noise="production", subject=seed_subject("production", 31))
    coll, truth = import_synthetic_take(tmp_path, "perf", 0, 0, take=take)
    truth_label(coll, truth)
    activate(bpy, coll)
    assert bpy.ops.romo.solve() == {"FINISHED"}
    arm = next(o for o in bpy.data.collections["perf solved"].objects if o.type == "ARMATURE")
    shank = np.linalg.norm(sub.offsets[sub.skeleton.index("left_ankle")])
    thigh = np.linalg.norm(sub.offsets[sub.skeleton.index("left_knee")])
    assert bone_length(arm, "left_ankle", "left_knee") == pytest.approx(shank, abs=1e-4)
    assert bone_length(arm, "left_knee", "left_hip") == pytest.approx(thigh, abs=1e-4)
    scene.romo.subject_file = ""  # without a subject the take measures its own skeleton
    assert bpy.ops.romo.solve() == {"FINISHED"}
    assert abs(bone_length(arm, "left_ankle", "left_knee") - shank) > 1e-4


def test_broken_or_foreign_subject_file_is_one_report(labelled_take, tmp_path, solver_model):
    import bpy
    scene = bpy.context.scene
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "romo-subject", "version": 1, "layout": "production", ')
    scene.romo.subject_file = str(broken)
    with pytest.raises(RuntimeError, match="not a subject file"):
        bpy.ops.romo.solve()
    labelled = {c.name: len(c.objects) for c in bpy.data.collections}
    with pytest.raises(RuntimeError, match="not a subject file"):  # Label reads the subject too
        bpy.ops.romo.label()
    assert {c.name: len(c.objects) for c in bpy.data.collections} == labelled  # nothing relabelled
    foreign = tmp_path / "cmu.json"
    foreign.write_text(json.dumps({"format": "romo-subject", "version": 1, "layout": "cmu41"}))
    scene.romo.subject_file = str(foreign)
    with pytest.raises(RuntimeError, match="calibrated with layout 'cmu41', not 'production'"):
        bpy.ops.romo.solve()
    assert not [c for c in bpy.data.collections if c.name.endswith("solved")]  # nothing was made


def test_process_file_with_a_subject_in_background_mode(label_models, scene, tmp_path, solver_model):
    import bpy
    from romo_blender.body.layouts import load_layout
    from romo_blender.body.skeleton import JOINT_NAMES
    from romo_blender.io.c3d_io import write_c3d
    from romo_blender.io.subject_file import SubjectFile, save_subject
    from romo_blender.solving.hybrid_ik import truth_skeleton
    from romo_blender.synth.takes import generate_take
    layout = load_layout("production")
    scene.romo.layout = "production"
    take = generate_take("production", 240, seed=33, noise="production")
    src = tmp_path / "t.c3d"
    write_c3d(take.capture, src)
    out = tmp_path / "out"
    bad = tmp_path / "bad.json"
    bad.write_text("not json")
    with pytest.raises(RuntimeError, match="not a subject file"):
        bpy.ops.romo.process_file(filepath=str(src), output_dir=str(out), subject_file=str(bad))
    assert not os.path.exists(out / "t.bvh")
    skel = truth_skeleton(take.truth)  # the performer's true measurements, as a subject file
    good = save_subject(tmp_path / "true.json", SubjectFile(
        "true", "production", skel, take.truth["marker_offsets"], list(layout.names),
        [JOINT_NAMES[j] for j in layout.joints]))
    assert bpy.ops.romo.process_file(filepath=str(src), output_dir=str(out), subject_file=good,
                                     save_blend=False) == {"FINISHED"}
    assert os.path.isfile(out / "t.bvh")
    arm = next(o for o in bpy.data.collections["t solved"].objects if o.type == "ARMATURE")
    shank = np.linalg.norm(skel.offsets[skel.index("left_ankle")])
    assert bone_length(arm, "left_ankle", "left_knee") == pytest.approx(shank, abs=1e-4)


def test_label_with_a_subject_checks_the_labels_against_it(scene, tmp_path, label_models, solver_model):
    """With the Subject field set, Label holds the networks' labels to the performer's
    calibration (pipeline.final_labels): on this take it mends a few dozen samples the
    networks got wrong; without the subject the same take keeps them."""
    import bpy
    from conftest import addon_module
    from romo_blender.body.layouts import load_layout
    from romo_blender.body.skeleton import JOINT_NAMES
    from romo_blender.io.subject_file import SubjectFile, save_subject
    from romo_blender.solving.hybrid_ik import truth_skeleton
    from romo_blender.synth.takes import generate_take
    layout = load_layout("production")
    scene.romo.layout = "production"
    take = generate_take(studio_placed(layout), 240, seed=34, noise="production")
    coll, truth = import_synthetic_take(tmp_path, "t", 0, 0, take=take)
    activate(bpy, coll)
    LabelState = addon_module("label_state").LabelState
    vis = addon_module("take_store").capture_for_collection(coll).visible

    def accuracy():
        return float((LabelState.load(coll).labels == truth)[vis].mean())

    assert bpy.ops.romo.label() == {"FINISHED"}
    plain = accuracy()
    good = save_subject(tmp_path / "true.json", SubjectFile(
        "true", "production", truth_skeleton(take.truth), take.truth["marker_offsets"], list(layout.names),
        [JOINT_NAMES[j] for j in layout.joints]))
    scene.romo.subject_file = good
    assert bpy.ops.romo.label() == {"FINISHED"}
    checked = accuracy()
    assert checked > plain + 0.002  # 99.46 -> 99.86 % of the samples when written
