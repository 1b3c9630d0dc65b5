"""Label, swap fix and re-label through the operators, with the shipped networks."""

import os

import numpy as np
import pytest

from conftest import addon_module, import_synthetic_take, studio_placed

pytestmark = pytest.mark.blender


@pytest.fixture
def synthetic_take(scene, tmp_path):
    return import_synthetic_take(tmp_path, "synthetic", 360, 1003)


class RecordingLayout:
    """Stands in for the UILayout background Blender never draws: every call is accepted and
    the texts it was given (and each drawn property, as "prop:NAME") are recorded, so the
    panels' own code runs to the end."""

    def __init__(self, texts):
        self.texts = texts

    def __getattr__(self, name):
        def call(*args, **kw):
            if "text" in kw:
                self.texts.append(kw["text"])
            if name == "prop" and len(args) >= 2:
                self.texts.append(f"prop:{args[1]}")
            return RecordingLayout(self.texts)
        return call


def drawn_texts(bpy):
    """The texts every RoMo sidebar panel draws in the current context."""
    from types import SimpleNamespace
    texts = []
    for name in [n for n in dir(bpy.types) if n.startswith("ROMO_PT_")]:
        getattr(bpy.types, name).draw(SimpleNamespace(layout=RecordingLayout(texts)), bpy.context)
    return texts


def accuracy(labels, truth, visible):
    real = visible & (truth >= 0)
    return float((labels[real] == truth[real]).mean())


def test_label_swap_and_relabel(label_models, synthetic_take):
    import bpy
    coll, truth = synthetic_take
    scene = bpy.context.scene
    scene.romo.layout = "production"
    # the layout menu names each shipped layout with its marker count, its source in the tooltip
    assert bpy.types.UILayout.enum_item_name(scene.romo, "layout", "production") == "production (77 markers)"
    assert "57 body" in bpy.types.UILayout.enum_item_description(scene.romo, "layout", "production")
    raw_before = {o.name: o.animation_data.action.name for o in bpy.data.collections["synthetic raw"].objects}
    assert bpy.ops.romo.label() == {"FINISHED"}
    assert len(bpy.data.collections["synthetic labelled"].objects) == 77
    LabelState = addon_module("label_state").LabelState
    state = LabelState.load(coll)
    vis = state.raw.visible
    acc = accuracy(state.labels, truth, vis)
    # the raw points are untouched
    assert {o.name: o.animation_data.action.name for o in bpy.data.collections["synthetic raw"].objects} == raw_before
    # inject a swap of two labels from frame 200, as a tracker's mistake
    a, b = state.layout.names.index("LKNE"), state.layout.names.index("RKNE")
    before = state.labels.copy()
    wrong = state.labels.copy()
    wrong[200:][state.labels[200:] == a] = b
    wrong[200:][state.labels[200:] == b] = a
    state.labels = wrong
    state.rebuild(bpy.context)
    scene.frame_set(int(state.frames()[200]))
    for o in bpy.context.view_layer.objects:
        o.select_set(o.get("romo_label") in ("LKNE", "RKNE") and o.name in
                     bpy.data.collections["synthetic labelled"].objects)
    bpy.context.view_layer.objects.active = bpy.data.collections["synthetic labelled"].objects["LKNE"]
    assert bpy.ops.romo.swap_labels() == {"FINISHED"}
    assert bpy.ops.romo.relabel() == {"FINISHED"}
    fixed = LabelState.load(coll)
    agree = lambda labels, m: np.mean((labels[vis] == m) == (truth[vis] == m))
    for m in (a, b):  # the two swapped markers match the truth again, at least as well as the
        # networks' own labels did before the swap (a sample or two they miss on their own)
        assert agree(fixed.labels, m) >= agree(before, m) >= 0.999
        assert agree(wrong, m) < 0.99  # (the injected swap was far from that)
    # and nothing else got worse: the take is as right as before the injected swap
    assert accuracy(fixed.labels, truth, vis) >= acc


def test_process_file_operator_writes_everything(label_models, scene, tmp_path):
    import bpy
    from romo_blender.io.c3d_io import read_c3d, write_c3d
    from romo_blender.synth.takes import generate_take
    src = tmp_path / "take.c3d"
    write_c3d(generate_take("production", n_frames=120, seed=7).capture, src)
    out = tmp_path / "out"
    scene.romo.layout = "production"
    assert bpy.ops.romo.process_file(filepath=str(src), output_dir=str(out), export_fbx=True) == {"FINISHED"}
    for name in ("take.labelled.c3d", "take.bvh", "take.fbx", "take.blend"):
        assert (out / name).is_file(), name
    labelled = read_c3d(out / "take.labelled.c3d")
    assert labelled.labels[:3] == ["ARIEL", "LFHD", "LBHD"]
    assert b"HIERARCHY" in (out / "take.bvh").read_bytes()[:20]
    with pytest.raises(RuntimeError, match="missing.c3d"):
        bpy.ops.romo.process_file(filepath=str(tmp_path / "missing.c3d"), output_dir=str(out))


def test_a_body_only_take_is_labelled_by_the_body_network(label_models, scene, tmp_path):
    """A production take without finger markers: Label finds none and labels every point with
    the body network; the take keeps romo_hands = 0, which the report's warning reads."""
    import bpy
    from dataclasses import replace
    from romo_blender.body.layouts import load_layout
    from romo_blender.synth.takes import generate_take
    layout = load_layout("production")
    take = generate_take(studio_placed(layout), n_frames=120, seed=1011, noise="production")
    fingers = [i for i, part in enumerate(layout.parts) if part != "body"]
    on_finger = np.isin(take.truth["point_marker"], fingers)
    take.capture = replace(take.capture, positions=np.where(on_finger[..., None], np.nan, take.capture.positions))
    take.truth["point_marker"] = np.where(on_finger, -2, take.truth["point_marker"])
    coll, truth = import_synthetic_take(tmp_path, "bodyonly", 0, 0, take=take)
    scene.romo.layout = "production"
    assert bpy.ops.romo.label() == {"FINISHED"}
    assert coll["romo_hands"] == 0
    state = addon_module("label_state").LabelState.load(coll)
    assert not np.isin(state.labels, fingers).any()
    assert accuracy(state.labels, truth, state.raw.visible) > 0.98


def test_another_labs_placement_is_labelled_by_its_variant(label_models, scene, tmp_path):
    """A production take placed as another lab places the set: Label chooses the installed
    extension's placement variant, says so, and keeps the note for the report."""
    import bpy
    from dataclasses import replace
    from romo_blender.body.layouts import load_layout
    from romo_blender.synth.takes import generate_take
    layout = load_layout("production")
    assert not any("Placement variant" in t for t in drawn_texts(bpy))  # no take yet: the panels still draw
    variants = os.path.join(os.path.dirname(addon_module("label_state").__file__), "..", "models", "variants")
    if not os.path.isdir(variants):
        pytest.skip("models/variants/ is not shipped")
    lab = replace(layout, placement={**layout.placement, "probability": 1.0})
    coll, truth = import_synthetic_take(tmp_path, "otherlab", 0, 0,
                                        take=generate_take(lab, n_frames=90, seed=71, noise="production"))
    scene.romo.layout = "production"
    items = addon_module("settings")._placement_items(scene.romo, bpy.context)
    assert [i[0] for i in items] == ["auto", "shipped", "wide"]
    scene.romo.placement = "shipped"  # the artist's choice: the shipped networks on every take
    assert bpy.ops.romo.label() == {"FINISHED"}
    assert coll["romo_placement"] == ""
    before = addon_module("label_state").LabelState.load(coll)
    shipped = accuracy(before.labels, truth, before.raw.visible)
    scene.romo.placement = "auto"
    assert bpy.ops.romo.label() == {"FINISHED"}
    assert "'wide' placement networks" in coll["romo_placement"]
    assert "Placement variant networks labelled this take (see the report)" in drawn_texts(bpy)
    state = addon_module("label_state").LabelState.load(coll)
    assert accuracy(state.labels, truth, state.raw.visible) > max(0.9, shipped + 0.01)
    assert "tick ROM Take" in coll["romo_rom_hint"]  # Calibrate from this take would say so
    assert "prop:rom_take" in drawn_texts(bpy)
    scene.romo.rom_take = True  # a ROM: the variant's ROM networks label it, undoable as any Label
    assert bpy.ops.romo.label() == {"FINISHED"}
    assert "'wide' placement range-of-motion networks" in coll["romo_placement"] and coll["romo_rom_hint"] == ""
    rom = addon_module("label_state").LabelState.load(coll)
    assert not np.array_equal(rom.confidence, state.confidence)
