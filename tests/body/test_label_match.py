"""A labelled file's names against the layouts: aliases, what differs, the closest layout."""

import numpy as np
import pytest

from romo_blender.body.label_match import closest_layout, match_labels, mismatch_message, studio_names
from romo_blender.body.layouts import load_layout, parse_layout
from romo_blender.errors import RomoError

PIG = ["LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "RBAK", "LSHO", "LELB", "LWRA", "LWRB",
       "LFIN", "RSHO", "RELB", "RWRA", "RWRB", "RFIN", "LASI", "RASI", "LPSI", "RPSI", "LTHI", "LKNE", "LTIB",
       "LANK", "LHEE", "LTOE", "RTHI", "RKNE", "RTIB", "RANK", "RHEE", "RTOE", "*12", ""]


def test_what_differs_is_named_and_unlabelled_points_are_not_foreign():
    m = match_labels(PIG, "cmu41")
    assert {"LASI", "RBAK", "LTIB"} <= set(m.foreign) and "*12" not in m.foreign and "" not in m.foreign
    assert {"LFWT", "LSHN", "LMT5", "LUPA"} <= set(m.missing) and "LKNE" in m.found
    text = mismatch_message(PIG, "cmu41")
    assert text.startswith("the file's labels hold 28 of the 41 markers of layout cmu41")
    assert "missing LFWT" in text and "not in the layout: " in text and "RBAK" in text
    assert mismatch_message(load_layout("cmu41").names, "cmu41") is None


def test_closest_layout_is_named_when_another_fits_better():
    production = load_layout("production").names
    some = production[:45] + ["LWRE", "RWRE"]  # a Vicon set near production's body
    assert closest_layout(some).layout.name == "production"
    assert "closest shipped layout: production (45 of its 77 markers)" in mismatch_message(some, "cmu41")


def _layout_with_aliases(aliases: str):
    import tomllib

    from romo_blender.body.layouts import LAYOUT_DIR
    with open(f"{LAYOUT_DIR}/cmu41.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["aliases"] = tomllib.loads(aliases)
    return parse_layout(data, "cmu41_aliases.toml")


def test_layout_aliases_map_names_and_are_checked():
    layout = _layout_with_aliases('L_Knee = "LKNE"\nHead_Front_L = "LFHD"')
    m = match_labels(["L_Knee", "Head_Front_L", "RKNE"], layout)
    assert m.found == ["LKNE", "LFHD", "RKNE"] and not m.foreign
    assert studio_names(layout, {"L_Knee": "LKNE"})[layout.names.index("LKNE")] == "L_Knee"
    with pytest.raises(RomoError, match="aliases name no marker of layout 'cmu41': X = 'NOPE'"):
        _layout_with_aliases('X = "NOPE"')
    with pytest.raises(RomoError, match="aliases rename markers of the layout itself: LKNE"):
        _layout_with_aliases('LKNE = "RKNE"')


def test_solve_reads_a_capture_in_alias_names():
    from romo_blender.io.capture import Capture
    from romo_blender.solving.gap_fill import capture_markers
    layout = _layout_with_aliases('L_Knee = "LKNE"')
    labels = ["L_Knee" if n == "LKNE" else n for n in layout.names]
    pos = np.random.default_rng(0).normal(size=(5, len(labels), 3))
    X, _ = capture_markers(Capture(positions=pos, labels=labels, frame_rate=120.0), layout)
    assert np.allclose(X[:, layout.names.index("LKNE")], pos[:, labels.index("L_Knee")])
    with pytest.raises(RomoError, match="closest to layout cmu41"):
        capture_markers(Capture(positions=pos[:, :3], labels=["LHEE", "RBAC", "LFIN"], frame_rate=120.0),
                        "production")


def test_labels_in_other_letter_case_are_the_layouts_markers():
    m = match_labels([n.lower() for n in PIG], "pig")
    assert len(m.found) == 35 and m.foreign == [] and "LKNE" in m.found
    assert match_labels(["Lkne", "*3"], "pig").found == ["LKNE"]
