"""The absent-label check: a reduced set's marker put under a missing neighbour's label for the
whole take goes back to its own, empty label; takes with every label present are left alone."""

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.synth.takes import generate_take
from romo_blender.tracking.absent_labels import find_absent_moves, ranges_for
from romo_blender.tracking.take_check import TakeSwap, apply_permutation, template_for


@pytest.fixture(scope="module")
def pig():
    layout = load_layout("pig")
    return layout, template_for(layout, generated=False), ranges_for(layout)


def truth_take(layout, seed):
    t = generate_take(layout, n_frames=300, seed=seed, noise="production")
    truth = t.truth["point_marker"].astype(np.int64)
    return t.capture.positions, truth, np.where(truth >= 0, truth, -1)


def reduced(layout, pos, truth, labels, gone, taken_by):
    """``gone`` absent for the whole take and ``taken_by``'s points labelled ``gone``."""
    g, m = layout.index(gone), layout.index(taken_by)
    pos = np.where((truth == g)[..., None], np.nan, pos)
    labels = np.where(truth == g, -1, labels)
    return pos, np.where(labels == m, g, labels)


def test_knee_marker_under_the_absent_shank_label_goes_back(pig):
    # The shared running take's failure: RTIB not placed, the RKNE point labelled RTIB throughout.
    # A short subject's knee sits where a tall one's shank marker may (2 of 20 seeds): those stay.
    layout, template, ranges = pig
    restored = 0
    for seed in range(2000, 2010):
        pos, truth, labels = truth_take(layout, seed)
        pos, bad = reduced(layout, pos, truth, labels, "RTIB", "RKNE")
        perm, moves = find_absent_moves(pos, bad, template, ranges)
        if not moves:
            continue
        assert [(m.a, m.b, m.kind) for m in moves] == [("RKNE", "RTIB", "absent")]
        assert moves[0].message() == "RTIB's points fit RKNE, which no point carried: relabelled RKNE"
        seen = np.isfinite(pos).all(2)
        want = np.where(truth == layout.index("RTIB"), -1, labels)
        np.testing.assert_array_equal(apply_permutation(bad, perm)[seen], want[seen])
        restored += 1
    assert restored >= 8


@pytest.mark.parametrize("seed", [2001, 2004])
def test_full_and_correct_reduced_takes_are_left_alone(pig, seed):
    layout, template, ranges = pig
    pos, truth, labels = truth_take(layout, seed)
    assert find_absent_moves(pos, labels, template, ranges)[1] == []
    for gone in ("RTIB", "LTHI", "CLAV", "RFIN"):  # a correctly labelled reduced set
        g = layout.index(gone)
        drop_pos = np.where((truth == g)[..., None], np.nan, pos)
        assert find_absent_moves(drop_pos, np.where(truth == g, -1, labels), template, ranges)[1] == []


def test_labels_the_artist_fixed_are_never_moved(pig):
    layout, template, ranges = pig
    pos, truth, labels = truth_take(layout, 2001)
    pos, bad = reduced(layout, pos, truth, labels, "RTIB", "RKNE")
    locked = np.zeros(layout.n_markers, bool)
    locked[layout.index("RTIB")] = True
    assert find_absent_moves(pos, bad, template, ranges, locked=locked)[1] == []


def test_moves_round_trip_through_the_report_json():
    move = TakeSwap("RKNE", "RTIB", 0.23, 1, "absent")
    assert TakeSwap(**vars(move)) == move and TakeSwap(**vars(move)).message() == move.message()
    assert TakeSwap("LTHI", "LKNE", -0.6, 9).message() == "LTHI and LKNE look swapped for the whole take: swapped"


def test_empty_and_tiny_takes(pig):
    layout, template, ranges = pig
    pos, truth, labels = truth_take(layout, 2001)
    assert find_absent_moves(pos[:0], labels[:0], template, ranges)[1] == []
    assert find_absent_moves(pos[:2], np.full_like(labels[:2], -1), template, ranges)[1] == []
