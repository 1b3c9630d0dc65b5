"""The take-level anatomy check: whole-take swaps found from the layout, not the take's labels."""

import numpy as np
import pytest

from romo_blender.body.layouts import load_layout
from romo_blender.synth.takes import generate_take
from romo_blender.tracking.take_check import (SAMPLE_FRAMES, apply_permutation, bar_side, find_take_swaps,
                                              take_template)


@pytest.fixture(scope="module")
def take():
    layout = load_layout("cmu41")
    t = generate_take(layout, n_frames=300, seed=4, noise="production")
    truth = t.truth["point_marker"].astype(np.int64)
    return layout, take_template(layout), t.capture.positions, np.where(truth >= 0, truth, -1)


def swapped(labels, layout, a, b):
    i, j = layout.index(a), layout.index(b)
    out = labels.copy()
    out[labels == i], out[labels == j] = j, i
    return out


def test_clean_take_is_left_alone(take):
    layout, template, pos, labels = take
    perm, swaps = find_take_swaps(pos, labels, template)
    assert swaps == [] and (perm == np.arange(layout.n_markers)).all()


@pytest.mark.parametrize("a, b", [("LTHI", "LKNE"), ("RSHN", "RANK"), ("LELB", "RELB"), ("LFWT", "LBWT"),
                                  ("RFWT", "RBWT"), ("LWRA", "LWRB"), ("RWRA", "RWRB")])
def test_injected_whole_take_swap_is_restored(take, a, b):
    layout, template, pos, labels = take
    bad = swapped(labels, layout, a, b)
    perm, swaps = find_take_swaps(pos, bad, template)
    assert [(s.a, s.b) for s in swaps] == [(a, b)] or [(s.b, s.a) for s in swaps] == [(a, b)]
    assert swaps[0].agreement < -0.4 and f"{swaps[0].a} and {swaps[0].b} look swapped" in swaps[0].message()
    np.testing.assert_array_equal(apply_permutation(bad, perm), labels)


def test_labels_the_artist_fixed_are_never_swapped(take):
    layout, template, pos, labels = take
    bad = swapped(labels, layout, "LTHI", "LKNE")
    locked = np.zeros(layout.n_markers, bool)
    locked[layout.index("LKNE")] = True
    _, swaps = find_take_swaps(pos, bad, template, locked=locked)
    assert all("LKNE" not in (s.a, s.b) for s in swaps)


def test_empty_and_tiny_takes(take):
    layout, template, pos, labels = take
    _, swaps = find_take_swaps(pos[:0], labels[:0], template)
    assert swaps == []
    _, swaps = find_take_swaps(pos[:2], np.full_like(labels[:2], -1), template)
    assert swaps == []


def test_wrist_bar_side_tells_its_two_ends_apart(take):
    # the thumb end lies inside the elbow's bend; named the other way round, outside
    layout, template, pos, labels = take
    rows = np.arange(min(len(labels), SAMPLE_FRAMES))
    for bar in template.bars:
        side, bent = bar_side(pos, labels, bar, rows)
        thumb, little = bar[:2]
        flipped, _ = bar_side(pos, swapped(labels, layout, layout.names[thumb], layout.names[little]), bar, rows)
        assert bent >= 10 and side > 0.5 and flipped == pytest.approx(-side)


def test_wrist_bar_ends_are_not_a_distance_pair(take):
    layout, template, _, _ = take
    ends = {frozenset(bar[:2]) for bar in template.bars}
    assert len(ends) == 2 and not ends & {frozenset(p) for p in template.swap_pairs}


def test_a_bar_end_on_the_other_arm_is_left_to_the_distances(take):
    # LWRA labelled on the right wrist: the left "bar" is 40+ cm wide, no bar at all, so its
    # side says nothing; the L/R pair is what the distance orderings restore
    layout, template, pos, labels = take
    bad = swapped(labels, layout, "LWRA", "RWRA")
    perm, swaps = find_take_swaps(pos, bad, template)
    assert [(s.a, s.b) for s in swaps] == [("LWRA", "RWRA")]
    np.testing.assert_array_equal(apply_permutation(bad, perm), labels)


def test_a_bent_arm_take_keeps_its_forearm_labels():
    # seed 2015 holds its elbows bent: the chest is nearer the wrist bar than the forearm
    # marker there, the standing template's ordering the other way round (it swapped
    # LFRM/LWRA before the orderings were checked over generated poses)
    layout = load_layout("cmu41")
    t = generate_take(layout, n_frames=600, seed=2015, noise="production")
    truth = t.truth["point_marker"].astype(np.int64)
    _, swaps = find_take_swaps(t.capture.positions, np.where(truth >= 0, truth, -1), take_template(layout))
    assert swaps == []


def test_a_bar_whose_elbow_never_bends_is_not_judged(take):
    # seed 3's left elbow never bends 30 deg in 300 frames: nothing says which end is which
    layout = load_layout("cmu41")
    t = generate_take(layout, n_frames=300, seed=3, noise="production")
    truth = t.truth["point_marker"].astype(np.int64)
    labels = swapped(np.where(truth >= 0, truth, -1), layout, "LWRA", "LWRB")
    template = take_template(layout)
    side, bent = bar_side(t.capture.positions, labels, template.bars[0], np.arange(300))
    assert np.isnan(side) and bent < 10
    _, swaps = find_take_swaps(t.capture.positions, labels, template)
    assert all({s.a, s.b} != {"LWRA", "LWRB"} for s in swaps)
