"""Review & Fix tools on a synthetic take with known truth labels."""

import os

import numpy as np
import pytest

from conftest import addon_module as module

pytestmark = pytest.mark.blender

def select(names, coll):
    import bpy
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    objs = [o for o in coll.all_objects if o.get("romo_label") in names]
    for o in objs:
        o.select_set(True)
    bpy.context.view_layer.objects.active = objs[0]
    return objs


def test_rebuild_makes_one_marker_per_label_and_the_list(labelled_take):
    import bpy
    coll, truth, _ = labelled_take
    labelled = bpy.data.collections["truth labelled"]
    assert len(labelled.objects) == 77
    assert labelled.objects["LFHD"]["romo_part"] == "body"
    assert labelled.objects["LIDX6"]["romo_part"] == "left_hand"
    items = bpy.context.scene.romo.label_items
    assert len(items) == 77 and items[0].present > 90


def test_injected_swap_is_fixed_by_one_swap(labelled_take):
    import bpy
    coll, truth, LabelState = labelled_take
    state = LabelState.load(coll)
    a, b = state.layout.names.index("LFHD"), state.layout.names.index("RFHD")
    wrong = truth.copy()
    wrong[120:][truth[120:] == a] = b
    wrong[120:][truth[120:] == b] = a
    state.labels = wrong
    state.rebuild(bpy.context)
    bpy.context.scene.frame_set(int(state.frames()[120]))
    select(["LFHD", "RFHD"], coll)
    with bpy.context.temp_override(screen=bpy.data.screens[0]):
        bpy.ops.ed.undo_push(message="before swap")
        assert bpy.ops.romo.swap_labels() == {"FINISHED"}
        bpy.ops.ed.undo_push(message="swap")
        np.testing.assert_array_equal(LabelState.load(bpy.data.collections["truth"]).labels, truth)
        fixes = LabelState.load(bpy.data.collections["truth"]).fixes
        assert (fixes[120:] >= -1).any()  # the decision is recorded for re-labelling
        bpy.ops.ed.undo()
        np.testing.assert_array_equal(LabelState.load(bpy.data.collections["truth"]).labels, wrong)


def test_assign_and_unlabel(labelled_take):
    import bpy
    coll, truth, LabelState = labelled_take
    state = LabelState.load(coll)
    t = 100
    bpy.context.scene.frame_set(int(state.frames()[t]))
    select(["LELB"], coll)
    assert bpy.ops.romo.unlabel(mode="FORWARD") == {"FINISHED"}
    after = LabelState.load(coll)
    m = state.layout.names.index("LELB")
    assert not (after.labels[t:] == m).any() or (after.labels[t:] == m).sum() < (truth[t:] == m).sum()
    assert (after.labels[:t] == m).sum() == (truth[:t] == m).sum()
    loose = [o for o in bpy.data.collections["truth unlabelled"].objects
             if after.raw.visible[t, o["romo_raw_column"]] and after.labels[t, o["romo_raw_column"]] == -1
             and truth[t, o["romo_raw_column"]] == m]
    assert loose, "the unlabelled stretch shows up as a grey marker"
    bpy.context.view_layer.objects.active = loose[0]
    assert bpy.ops.romo.assign_label(label="LELB", mode="FORWARD") == {"FINISHED"}
    again = LabelState.load(coll)
    assert (again.labels[t] == m).sum() == 1


def test_bad_review_actions_say_why(labelled_take):
    import bpy
    coll, _, _ = labelled_take
    select(["LFHD"], coll)
    with pytest.raises(RuntimeError, match="exactly two"):
        bpy.ops.romo.swap_labels()
    with pytest.raises(RuntimeError, match="not a label"):
        bpy.ops.romo.assign_label(label="NOPE")
    assert bpy.ops.romo.next_problem() in ({"FINISHED"}, {"CANCELLED"})


def test_unsure_spans_are_coloured(labelled_take):
    import bpy
    coll, truth, LabelState = labelled_take
    state = LabelState.load(coll)
    m = state.layout.names.index("LKNE")
    conf = state.confidence.copy()
    conf[50:60][state.labels[50:60] == m] = 0.1
    state.confidence = conf
    state.rebuild(bpy.context)
    obj = bpy.data.collections["truth labelled"].objects["LKNE"]
    scene = bpy.context.scene
    scene.frame_set(int(state.frames()[55]))
    assert obj.color[0] > 0.8 and obj.color[1] < 0.2  # unsure: red
    scene.frame_set(int(state.frames()[100]))
    assert tuple(round(c, 2) for c in obj.color) == (0.95, 0.55, 0.1, 1.0)  # body orange


def test_quality_report_from_the_panel(labelled_take):
    import json
    import re

    import bpy
    assert bpy.ops.romo.show_report() == {"FINISHED"}
    image = bpy.data.images["RoMo quality truth"]
    png = bpy.path.abspath(image.filepath)
    # the stripes (77 x 10 px, 800+ columns) with names, ticks, a title and a legend around them
    assert image.size[0] > 800 + 40 and image.size[1] > 77 * 10 + 60
    base = png[:-len("_quality.png")]
    # an unsaved session writes into the shared temp folder under its own name: two of them
    # with a take of the same name once read each other's reports
    assert bpy.data.filepath or base.endswith(f"_{os.getpid()}")
    numbers = json.load(open(base + "_quality.json"))
    assert numbers["frames"] == 240 and len(numbers["quality"]["markers"]) == 77
    assert "marker_residual_mm" not in numbers  # not solved
    page = open(base + "_report.html", encoding="utf-8").read()
    layout = labelled_take[2].load(labelled_take[0]).layout
    assert re.findall(r'<tr[^>]*data-marker="([^"]+)"', page) == layout.names
    assert "<svg" in page and "not solved" in page  # this take has no solve yet


def test_next_problem_shows_the_take_checks_swaps_first(labelled_take):
    import json

    import bpy
    coll, _, _ = labelled_take
    coll["romo_take_swaps"] = json.dumps([{"a": "LTHI", "b": "LKNE", "agreement": -0.9, "votes": 30},
                                          {"a": "RKNE", "b": "RTHI", "agreement": 0.08, "votes": 1,
                                           "kind": "absent"},  # the absent-label check's move
                                          {"a": "RIHAND", "b": "", "agreement": -0.004, "votes": 1,
                                           "kind": "filled", "frames": 240},  # an empty label filled
                                          {"a": "RIWR", "b": "", "agreement": 0.8, "votes": 0,
                                           "kind": "contested", "frames": 120}])  # a holder off its segment
    coll["romo_take_swaps_shown"] = 0
    settings = bpy.context.scene.romo
    settings.label_index = 0
    assert bpy.ops.romo.next_problem() == {"FINISHED"}
    assert settings.label_items[settings.label_index].name == "LTHI"
    assert coll["romo_take_swaps_shown"] == 1
    assert bpy.ops.romo.next_problem() == {"FINISHED"}
    assert settings.label_items[settings.label_index].name == "RKNE"
    assert coll["romo_take_swaps_shown"] == 2
    assert bpy.ops.romo.next_problem() == {"FINISHED"}
    assert settings.label_items[settings.label_index].name == "RIHAND"
    assert coll["romo_take_swaps_shown"] == 3
    assert bpy.ops.romo.next_problem() == {"FINISHED"}
    assert settings.label_items[settings.label_index].name == "RIWR"
    assert coll["romo_take_swaps_shown"] == 4
    # shown once: the next press is the chosen label's own next problem, as before
    assert bpy.ops.romo.next_problem() in ({"FINISHED"}, {"CANCELLED"})
    assert coll["romo_take_swaps_shown"] == 4
