"""The report's layout hint: a labelled file of another shipped layout says which to choose."""

from romo_blender.body.layouts import load_layout
from romo_blender.solving.take_summary import layout_hint


def test_a_plug_in_gait_file_labelled_as_production_names_pig():
    pig = load_layout("pig")
    labels = list(pig.names[:35]) + ["LHJC", "Club1"]  # a lab's file: most of the set, extras
    hint = layout_hint(labels, load_layout("production"))
    assert hint is not None and "layout pig's (35 of its 39 markers)" in hint and "--layout pig" in hint
    assert layout_hint(labels, pig) is None


def test_raw_and_matching_files_say_nothing():
    assert layout_hint(["*1", "*2", "*3", ""], load_layout("production")) is None
    assert layout_hint(list(load_layout("cmu41").names), load_layout("cmu41")) is None
    assert layout_hint([], load_layout("pig")) is None
